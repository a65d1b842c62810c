//! Multi-head attention with an additive key mask and an optional additive
//! logit bias (GASA's w * dist_ij + b), and the transformer layers built on it.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;

use crate::ops::{self, MASKED};

#[derive(Config, Debug)]
pub struct AttentionConfig {
    pub d_model: usize,
    pub heads: usize,
}

/// Attention with BERT's parameter layout: query, key, value, out (dense).
#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub out: Linear,
    pub heads: usize,
}

impl AttentionConfig {
    pub fn init(&self, device: &Device) -> MultiHeadAttention {
        assert!(
            self.d_model % self.heads == 0,
            "d_model {} not divisible by heads {}",
            self.d_model,
            self.heads
        );
        let lin = || LinearConfig::new(self.d_model, self.d_model).init(device);
        MultiHeadAttention {
            query: lin(),
            key: lin(),
            value: lin(),
            out: lin(),
            heads: self.heads,
        }
    }
}

/// Additive key mask `[B,1,1,Sk]` from a validity mask `[B,Sk]`: 0 valid, MASKED padded.
pub fn additive_mask(mask: &Tensor<2, Bool>) -> Tensor<4> {
    let [b, s] = mask.dims();
    mask.clone()
        .bool_not()
        .float()
        .mul_scalar(MASKED)
        .reshape([b, 1, 1, s])
}

/// Keys and values projected and split into heads: what attention to a fixed
/// sequence (the instruction, for a whole episode) can compute once.
#[derive(Clone, Debug)]
pub struct KeyValues {
    /// Keys transposed for the logits matmul `[B,H,hd,Sk]`.
    pub keys_t: Tensor<4>,
    /// `[B,H,Sk,hd]`.
    pub values: Tensor<4>,
}

impl MultiHeadAttention {
    /// q_in `[B,Sq,D]` attends to kv `[B,Sk,D]`; mask_add `[B,1,1,Sk]` (see
    /// [`additive_mask`]); bias `[B,Sq,Sk]` added to every head's logits.
    pub fn forward(
        &self,
        q_in: Tensor<3>,
        kv: Tensor<3>,
        mask_add: Tensor<4>,
        bias: Option<Tensor<3>>,
    ) -> Tensor<3> {
        let kv = self.key_values(kv);
        self.attend(q_in, &kv, mask_add, bias)
    }

    /// The key and value projections of kv `[B,Sk,D]`.
    pub fn key_values(&self, kv: Tensor<3>) -> KeyValues {
        let [b, sk, d] = kv.dims();
        let (h, hd) = (self.heads, d / self.heads);
        let split = |t: Tensor<3>| t.reshape([b, sk, h, hd]).swap_dims(1, 2);
        KeyValues {
            keys_t: split(ops::linear(&self.key, kv.clone())).swap_dims(2, 3),
            values: split(ops::linear(&self.value, kv)),
        }
    }

    /// [`Self::forward`] on projected keys and values.
    pub fn attend(
        &self,
        q_in: Tensor<3>,
        kv: &KeyValues,
        mask_add: Tensor<4>,
        bias: Option<Tensor<3>>,
    ) -> Tensor<3> {
        let [b, sq, d] = q_in.dims();
        let (h, hd) = (self.heads, d / self.heads);
        let q = ops::linear(&self.query, q_in)
            .reshape([b, sq, h, hd])
            .swap_dims(1, 2);
        // The bias joins the [B,1,1,Sk] mask as one [B,1,Sq,Sk] additive
        // term (H times smaller than the logits).
        let add = match bias {
            Some(bias) => mask_add + bias.unsqueeze_dim::<4>(1),
            None => mask_add,
        };
        let logits = ops::matmul(q, kv.keys_t.clone());
        let p = ops::masked_softmax(logits, 1.0 / (hd as f64).sqrt(), add);
        let ctx = ops::matmul(p, kv.values.clone())
            .swap_dims(1, 2)
            .reshape([b, sq, d]);
        ops::linear(&self.out, ctx)
    }
}

#[derive(Config, Debug)]
pub struct FfnConfig {
    pub d_model: usize,
    pub d_ffn: usize,
}

/// Position-wise FFN: fc2(GELU(fc1(x))).
#[derive(Module, Debug)]
pub struct Ffn {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl FfnConfig {
    pub fn init(&self, device: &Device) -> Ffn {
        Ffn {
            fc1: LinearConfig::new(self.d_model, self.d_ffn).init(device),
            fc2: LinearConfig::new(self.d_ffn, self.d_model).init(device),
        }
    }
}

impl Ffn {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        ops::linear(&self.fc2, ops::gelu(ops::linear(&self.fc1, x)))
    }
}

pub fn layer_norm(d: usize, eps: f64, device: &Device) -> LayerNorm {
    LayerNormConfig::new(d).with_epsilon(eps).init(device)
}

#[derive(Config, Debug)]
pub struct TransformerLayerConfig {
    pub d_model: usize,
    pub heads: usize,
    pub d_ffn: usize,
    /// Pre-LN (x + f(LN x)) instead of BERT's post-LN (LN(x + f(x))).
    #[config(default = false)]
    pub pre_ln: bool,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// Self-attention sublayer + FFN sublayer (BERT layer when post-LN; with a
/// logit bias it is DUET's graph-aware self-attention layer, GASA).
#[derive(Module, Debug)]
pub struct TransformerLayer {
    pub attn: MultiHeadAttention,
    pub attn_norm: LayerNorm,
    pub ffn: Ffn,
    pub ffn_norm: LayerNorm,
    pub dropout: Dropout,
    pub pre_ln: bool,
}

impl TransformerLayerConfig {
    pub fn init(&self, device: &Device) -> TransformerLayer {
        TransformerLayer {
            attn: AttentionConfig::new(self.d_model, self.heads).init(device),
            attn_norm: layer_norm(self.d_model, self.ln_eps, device),
            ffn: FfnConfig::new(self.d_model, self.d_ffn).init(device),
            ffn_norm: layer_norm(self.d_model, self.ln_eps, device),
            dropout: DropoutConfig::new(self.dropout).init(),
            pre_ln: self.pre_ln,
        }
    }
}

impl TransformerLayer {
    pub fn forward(&self, x: Tensor<3>, mask_add: Tensor<4>, bias: Option<Tensor<3>>) -> Tensor<3> {
        if self.pre_ln {
            let h = ops::layer_norm(&self.attn_norm, x.clone());
            let x = x + self
                .dropout
                .forward(self.attn.forward(h.clone(), h, mask_add, bias));
            let h = ops::layer_norm(&self.ffn_norm, x.clone());
            x + self.dropout.forward(self.ffn.forward(h))
        } else {
            let a = self.attn.forward(x.clone(), x.clone(), mask_add, bias);
            let x = ops::layer_norm(&self.attn_norm, x + self.dropout.forward(a));
            let f = self.ffn.forward(x.clone());
            ops::layer_norm(&self.ffn_norm, x + self.dropout.forward(f))
        }
    }
}

#[derive(Config, Debug)]
pub struct CrossAttentionLayerConfig {
    pub d_model: usize,
    pub heads: usize,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// LN(x + CrossAttn(x, text)): a cross-attention sublayer without FFN.
#[derive(Module, Debug)]
pub struct CrossAttentionLayer {
    pub attn: MultiHeadAttention,
    pub norm: LayerNorm,
    pub dropout: Dropout,
}

impl CrossAttentionLayerConfig {
    pub fn init(&self, device: &Device) -> CrossAttentionLayer {
        CrossAttentionLayer {
            attn: AttentionConfig::new(self.d_model, self.heads).init(device),
            norm: layer_norm(self.d_model, self.ln_eps, device),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }
}

impl CrossAttentionLayer {
    /// The text's keys and values (once per episode).
    pub fn encode_text(&self, text: Tensor<3>) -> KeyValues {
        self.attn.key_values(text)
    }

    pub fn forward(&self, x: Tensor<3>, text: &KeyValues, text_mask_add: Tensor<4>) -> Tensor<3> {
        let a = self.attn.attend(x.clone(), text, text_mask_add, None);
        ops::layer_norm(&self.norm, x + self.dropout.forward(a))
    }
}

#[derive(Config, Debug)]
pub struct CrossModalLayerConfig {
    pub d_model: usize,
    pub heads: usize,
    pub d_ffn: usize,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// DUET's cross-modal layer: cross-attention to text, then (graph-aware)
/// self-attention and FFN, all post-LN.
#[derive(Module, Debug)]
pub struct CrossModalLayer {
    pub cross: CrossAttentionLayer,
    pub layer: TransformerLayer,
}

impl CrossModalLayerConfig {
    pub fn init(&self, device: &Device) -> CrossModalLayer {
        CrossModalLayer {
            cross: CrossAttentionLayerConfig::new(self.d_model, self.heads)
                .with_ln_eps(self.ln_eps)
                .with_dropout(self.dropout)
                .init(device),
            layer: TransformerLayerConfig::new(self.d_model, self.heads, self.d_ffn)
                .with_ln_eps(self.ln_eps)
                .with_dropout(self.dropout)
                .init(device),
        }
    }
}

impl CrossModalLayer {
    pub fn forward(
        &self,
        x: Tensor<3>,
        mask_add: Tensor<4>,
        bias: Option<Tensor<3>>,
        text: &KeyValues,
        text_mask_add: Tensor<4>,
    ) -> Tensor<3> {
        let x = self.cross.forward(x, text, text_mask_add);
        self.layer.forward(x, mask_add, bias)
    }
}
