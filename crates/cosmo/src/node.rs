//! Node encoder (paper eq. 5): transformer layers over a node's observation
//! tokens, an optional final LN, then a masked mean. COSMO uses two pre-LN
//! layers and the final LN; DUET's panorama encoder is post-LN without it.

use burn::config::Config;
use burn::module::Module;
use burn::nn::LayerNorm;
use burn::prelude::*;

use crate::blocks::attention::{
    additive_mask, layer_norm, TransformerLayer, TransformerLayerConfig,
};
use crate::ops;

#[derive(Config, Debug)]
pub struct NodeEncoderConfig {
    pub d_model: usize,
    pub heads: usize,
    pub d_ffn: usize,
    #[config(default = 2)]
    pub layers: usize,
    #[config(default = true)]
    pub pre_ln: bool,
    #[config(default = true)]
    pub final_ln: bool,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

#[derive(Module, Debug)]
pub struct NodeEncoder {
    pub layers: Vec<TransformerLayer>,
    pub final_norm: Option<LayerNorm>,
}

impl NodeEncoderConfig {
    pub fn init(&self, device: &Device) -> NodeEncoder {
        NodeEncoder {
            layers: (0..self.layers)
                .map(|_| {
                    TransformerLayerConfig::new(self.d_model, self.heads, self.d_ffn)
                        .with_pre_ln(self.pre_ln)
                        .with_ln_eps(self.ln_eps)
                        .with_dropout(self.dropout)
                        .init(device)
                })
                .collect(),
            final_norm: self
                .final_ln
                .then(|| layer_norm(self.d_model, self.ln_eps, device)),
        }
    }
}

impl NodeEncoder {
    /// tokens `[B,V,D]` with prefix mask `[B,V]` -> (encoded tokens `[B,V,D]`, pooled `[B,D]`).
    pub fn forward(&self, tokens: Tensor<3>, mask: &Tensor<2, Bool>) -> (Tensor<3>, Tensor<2>) {
        let mask_add = additive_mask(mask);
        let mut x = tokens;
        for layer in &self.layers {
            x = layer.forward(x, mask_add.clone(), None);
        }
        if let Some(norm) = &self.final_norm {
            x = ops::layer_norm(norm, x);
        }
        let pooled = ops::masked_mean(x.clone(), mask.clone());
        (x, pooled)
    }
}
