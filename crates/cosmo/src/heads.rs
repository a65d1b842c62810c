//! Action heads as DUET: a score head per branch, the dynamic fusion weight
//! and the backtracking rule; the REVERIE object-grounding head.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{LayerNorm, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation;

use crate::blocks::attention::layer_norm;
use crate::ops;

#[derive(Config, Debug)]
pub struct ScoreHeadConfig {
    pub d_input: usize,
    pub d_model: usize,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
}

/// Linear(in -> D), ReLU, LN, Linear(D -> 1).
#[derive(Module, Debug)]
pub struct ScoreHead {
    pub fc1: Linear,
    pub norm: LayerNorm,
    pub fc2: Linear,
}

impl ScoreHeadConfig {
    pub fn init(&self, device: &Device) -> ScoreHead {
        ScoreHead {
            fc1: LinearConfig::new(self.d_input, self.d_model).init(device),
            norm: layer_norm(self.d_model, self.ln_eps, device),
            fc2: LinearConfig::new(self.d_model, 1).init(device),
        }
    }
}

impl ScoreHead {
    /// x `[B,S,in]` -> scores `[B,S]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [b, s, _] = x.dims();
        let h = ops::layer_norm(&self.norm, activation::relu(ops::linear(&self.fc1, x)));
        ops::linear(&self.fc2, h).reshape([b, s])
    }
}

/// DUET's fusion: fused = w * global + ((1 - w) * local) routed by `routing`
/// [B, 1+V, G] (stop -> stop, candidate view -> its unvisited node, and a
/// visited candidate's score onto every unvisited non-candidate node).
/// Masked entries (`valid` false) are set to [`ops::MASKED`].
pub fn fuse(
    global: Tensor<2>,
    local: Tensor<2>,
    weight: Tensor<2>,
    routing: Tensor<3>,
    valid: Tensor<2, Bool>,
) -> Tensor<2> {
    let [b, g] = global.dims();
    let l = local.dims()[1];
    let local_w = (local * (weight.clone().neg() + 1.0)).reshape([b, 1, l]);
    let routed = ops::matmul(local_w, routing).reshape([b, g]);
    (global * weight + routed).mask_fill(valid.bool_not(), ops::MASKED)
}
