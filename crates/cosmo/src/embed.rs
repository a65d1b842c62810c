//! View / object embedding (DUET's image embedding):
//! LN(Linear F->D)(feature) + LN(Linear 7->D)(location) + nav-type embedding,
//! then LN and dropout. Objects share it with nav type 2.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{
    Dropout, DropoutConfig, Embedding, EmbeddingConfig, LayerNorm, Linear, LinearConfig,
};
use burn::prelude::*;

use crate::blocks::attention::layer_norm;
use crate::ops;

#[derive(Config, Debug)]
pub struct ViewEmbeddingConfig {
    pub feat_dim: usize,
    pub d_model: usize,
    #[config(default = 7)]
    pub loc_dim: usize,
    #[config(default = 3)]
    pub nav_types: usize,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

#[derive(Module, Debug)]
pub struct ViewEmbedding {
    pub img: Linear,
    pub img_norm: LayerNorm,
    pub loc: Linear,
    pub loc_norm: LayerNorm,
    pub nav_type: Embedding,
    pub norm: LayerNorm,
    pub dropout: Dropout,
}

impl ViewEmbeddingConfig {
    pub fn init(&self, device: &Device) -> ViewEmbedding {
        let ln = || layer_norm(self.d_model, self.ln_eps, device);
        ViewEmbedding {
            img: LinearConfig::new(self.feat_dim, self.d_model).init(device),
            img_norm: ln(),
            loc: LinearConfig::new(self.loc_dim, self.d_model).init(device),
            loc_norm: ln(),
            nav_type: EmbeddingConfig::new(self.nav_types, self.d_model).init(device),
            norm: ln(),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }
}

impl ViewEmbedding {
    /// feats `[B,V,F]`, loc `[B,V,7]`, nav_types `[B,V]` -> `[B,V,D]`.
    pub fn forward(
        &self,
        feats: Tensor<3>,
        loc: Tensor<3>,
        nav_types: Tensor<2, Int>,
    ) -> Tensor<3> {
        let _scope = crate::cost::scope("view_embedding");
        let x = ops::layer_norm(&self.img_norm, ops::linear(&self.img, feats))
            + ops::layer_norm(&self.loc_norm, ops::linear(&self.loc, loc))
            + self.nav_type.forward(nav_types);
        self.dropout.forward(ops::layer_norm(&self.norm, x))
    }
}
