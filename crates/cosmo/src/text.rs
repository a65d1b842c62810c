//! BERT-shaped text encoder (TinyBERT 4L-312 for COSMO, 9 layers of
//! BERT-base for DUET), loadable from HF BERT-format safetensors by name.

use std::path::Path;

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Embedding, EmbeddingConfig, LayerNorm};
use burn::prelude::*;
use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};

use crate::blocks::attention::{
    additive_mask, layer_norm, TransformerLayer, TransformerLayerConfig,
};
use crate::error::CosmoError;
use crate::ops;

#[derive(Config, Debug)]
pub struct TextEncoderConfig {
    #[config(default = 30522)]
    pub vocab: usize,
    #[config(default = 312)]
    pub d_model: usize,
    #[config(default = 4)]
    pub layers: usize,
    #[config(default = 12)]
    pub heads: usize,
    #[config(default = 1200)]
    pub d_ffn: usize,
    #[config(default = 512)]
    pub max_positions: usize,
    #[config(default = 2)]
    pub type_vocab: usize,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// Field names follow HF BERT so that checkpoints load by name.
#[derive(Module, Debug)]
pub struct TextEmbeddings {
    pub word_embeddings: Embedding,
    pub position_embeddings: Embedding,
    pub token_type_embeddings: Embedding,
    pub layer_norm: LayerNorm,
    pub dropout: Dropout,
}

#[derive(Module, Debug)]
pub struct TextEncoder {
    pub embeddings: TextEmbeddings,
    pub layers: Vec<TransformerLayer>,
}

impl TextEncoderConfig {
    pub fn init(&self, device: &Device) -> TextEncoder {
        let emb = |n| EmbeddingConfig::new(n, self.d_model).init(device);
        TextEncoder {
            embeddings: TextEmbeddings {
                word_embeddings: emb(self.vocab),
                position_embeddings: emb(self.max_positions),
                token_type_embeddings: emb(self.type_vocab),
                layer_norm: layer_norm(self.d_model, self.ln_eps, device),
                dropout: DropoutConfig::new(self.dropout).init(),
            },
            layers: (0..self.layers)
                .map(|_| {
                    TransformerLayerConfig::new(self.d_model, self.heads, self.d_ffn)
                        .with_ln_eps(self.ln_eps)
                        .with_dropout(self.dropout)
                        .init(device)
                })
                .collect(),
        }
    }
}

impl TextEncoder {
    /// ids `[B,L]` (token type 0 everywhere), prefix mask `[B,L]` -> `[B,L,D]`.
    pub fn forward(&self, ids: Tensor<2, Int>, mask: &Tensor<2, Bool>) -> Tensor<3> {
        let _scope = crate::cost::scope("text");
        let [b, l] = ids.dims();
        let device = ids.device();
        let pos = Tensor::<1, Int>::arange(0..l as i64, &device)
            .reshape([1, l])
            .expand([b, l]);
        let types = Tensor::<2, Int>::zeros([b, l], &device);
        let e = &self.embeddings;
        let x = e.word_embeddings.forward(ids)
            + e.position_embeddings.forward(pos)
            + e.token_type_embeddings.forward(types);
        let mut x = e.dropout.forward(ops::layer_norm(&e.layer_norm, x));
        let mask_add = additive_mask(mask);
        for layer in &self.layers {
            x = layer.forward(x, mask_add.clone(), None);
        }
        x
    }

    /// Loads HF BERT-format safetensors (keys `[bert.]embeddings.*`,
    /// `[bert.]encoder.layer.N.*`, PyTorch [out, in] linear layout); every
    /// parameter of this encoder must be present in the file.
    pub fn load_bert_safetensors(&mut self, path: &Path) -> Result<(), CosmoError> {
        let file = path.display().to_string();
        if !path.is_file() {
            return Err(CosmoError::Load {
                file,
                detail: "no such file".into(),
            });
        }
        let l = r"encoder\.layer\.(\d+)\.";
        let mut store = SafetensorsStore::from_file(path)
            .with_from_adapter(PyTorchToBurnAdapter)
            .with_key_remapping(r"^bert\.", "")
            .with_key_remapping(r"\.LayerNorm\.", ".layer_norm.")
            .with_key_remapping(
                format!(r"{l}attention\.self\.(query|key|value)\."),
                "layers.$1.attn.$2.",
            )
            .with_key_remapping(
                format!(r"{l}attention\.output\.dense\."),
                "layers.$1.attn.out.",
            )
            .with_key_remapping(
                format!(r"{l}attention\.output\.layer_norm\."),
                "layers.$1.attn_norm.",
            )
            .with_key_remapping(format!(r"{l}intermediate\.dense\."), "layers.$1.ffn.fc1.")
            .with_key_remapping(format!(r"{l}output\.dense\."), "layers.$1.ffn.fc2.")
            .with_key_remapping(format!(r"{l}output\.layer_norm\."), "layers.$1.ffn_norm.")
            .allow_partial(true);
        let result = self.load_from(&mut store).map_err(|e| CosmoError::Load {
            file: file.clone(),
            detail: format!("{e:?}"),
        })?;
        if !result.errors.is_empty() {
            return Err(CosmoError::Load {
                file,
                detail: format!("tensors that do not fit: {:?}", result.errors),
            });
        }
        if !result.missing.is_empty() {
            let missing: Vec<&str> = result.missing.iter().map(|(k, _)| k.as_str()).collect();
            return Err(CosmoError::Load {
                file,
                detail: format!(
                    "missing keys (expected HF BERT names, e.g. encoder.layer.0.attention.self.query.weight): {missing:?}"
                ),
            });
        }
        Ok(())
    }
}
