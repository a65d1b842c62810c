//! An encoder branch as a configurable list of stages, so that COSMO, DUET,
//! the ablations and the Table 5 orderings are all config switches.
//! In the global branch every self-attention gets the graph bias (GASA).

use burn::module::Module;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::blocks::attention::{
    additive_mask, CrossAttentionLayer, CrossAttentionLayerConfig, CrossModalLayer,
    CrossModalLayerConfig, KeyValues, TransformerLayer, TransformerLayerConfig,
};
use crate::blocks::ssm::{Cs3, Cs3Text, MambaBlock, Rss, SsmConfig};

/// One stage of a branch.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Self-attention + FFN (GASA in the global branch).
    SelfAttn,
    /// Cross-modal selective state space (CS3) against the text.
    Cs3,
    /// Round selective scan over the branch's tokens.
    Rss,
    /// DUET cross-modal layer: cross-attention, (graph-aware) self-attention, FFN.
    CrossModal,
    /// Ablation: Mamba over the tokens (RSS replacement).
    Mamba,
    /// Ablation: Bi-Mamba over the tokens (RSS replacement).
    BiMamba,
    /// Ablation: Bi-Mamba over [tokens | text] (CS3 replacement).
    ConcatBiMamba,
    /// Ablation: cross-attention sublayer to the text (CS3 replacement).
    CrossAttn,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::SelfAttn => "self_attn",
            Stage::Cs3 => "cs3",
            Stage::Rss => "rss",
            Stage::CrossModal => "cross_modal",
            Stage::Mamba => "mamba",
            Stage::BiMamba => "bi_mamba",
            Stage::ConcatBiMamba => "concat_bi_mamba",
            Stage::CrossAttn => "cross_attn",
        }
    }
}

/// Sizes every stage of a branch needs.
#[derive(Clone, Debug)]
pub struct BranchConfig {
    pub d_model: usize,
    pub heads: usize,
    pub d_ffn: usize,
    pub ssm: SsmConfig,
    pub ln_eps: f64,
    pub dropout: f64,
    pub stages: Vec<Stage>,
}

#[derive(Module, Debug)]
pub enum StageBlock {
    SelfAttn(TransformerLayer),
    Cs3(Cs3),
    Rss(Rss),
    CrossModal(CrossModalLayer),
    Mamba(MambaBlock),
    ConcatBiMamba(MambaBlock),
    CrossAttn(CrossAttentionLayer),
}

#[derive(Module, Debug)]
pub struct Branch {
    pub stages: Vec<StageBlock>,
}

impl BranchConfig {
    pub fn init(&self, device: &Device) -> Branch {
        let (d, h, f) = (self.d_model, self.heads, self.d_ffn);
        let stages = self
            .stages
            .iter()
            .map(|s| match s {
                Stage::SelfAttn => StageBlock::SelfAttn(
                    TransformerLayerConfig::new(d, h, f)
                        .with_ln_eps(self.ln_eps)
                        .with_dropout(self.dropout)
                        .init(device),
                ),
                Stage::Cs3 => StageBlock::Cs3(self.ssm.init_cs3(device)),
                Stage::Rss => StageBlock::Rss(self.ssm.init_rss(device)),
                Stage::CrossModal => StageBlock::CrossModal(
                    CrossModalLayerConfig::new(d, h, f)
                        .with_ln_eps(self.ln_eps)
                        .with_dropout(self.dropout)
                        .init(device),
                ),
                Stage::Mamba => StageBlock::Mamba(self.ssm.init_mamba(false, device)),
                Stage::BiMamba => StageBlock::Mamba(self.ssm.init_mamba(true, device)),
                Stage::ConcatBiMamba => {
                    StageBlock::ConcatBiMamba(self.ssm.init_mamba(true, device))
                }
                Stage::CrossAttn => StageBlock::CrossAttn(
                    CrossAttentionLayerConfig::new(d, h)
                        .with_ln_eps(self.ln_eps)
                        .with_dropout(self.dropout)
                        .init(device),
                ),
            })
            .collect();
        Branch { stages }
    }
}

/// What a stage computes from the text once per episode.
#[derive(Clone, Debug)]
pub enum StageText {
    /// Stages that read the raw text, or none.
    Nothing,
    Cs3(Cs3Text),
    /// Cross-attention keys and values (CrossModal, CrossAttn).
    KeyValues(KeyValues),
}

impl StageText {
    /// Per-stage parts of two row blocks of one batch, stacked (first rows first).
    pub fn cat_rows(first: Vec<StageText>, second: Vec<StageText>) -> Vec<StageText> {
        assert_eq!(first.len(), second.len(), "one StageText per stage");
        first
            .into_iter()
            .zip(second)
            .map(|pair| match pair {
                (StageText::Nothing, StageText::Nothing) => StageText::Nothing,
                (StageText::Cs3(a), StageText::Cs3(b)) => StageText::Cs3(Cs3Text {
                    h: Tensor::cat(vec![a.h, b.h], 0),
                    u_last: Tensor::cat(vec![a.u_last, b.u_last], 0),
                }),
                (StageText::KeyValues(a), StageText::KeyValues(b)) => {
                    StageText::KeyValues(KeyValues {
                        keys_t: Tensor::cat(vec![a.keys_t, b.keys_t], 0),
                        values: Tensor::cat(vec![a.values, b.values], 0),
                    })
                }
                _ => panic!("text parts of different stages"),
            })
            .collect()
    }
}

/// The text as a branch sees it during one step.
pub struct TextContext<'a> {
    pub text: Tensor<3>,
    pub mask: &'a Tensor<2, Bool>,
    pub mask_add: Tensor<4>,
    /// One entry per stage of the branch ([`Branch::encode_text`]).
    pub stages: &'a [StageText],
}

fn stage_name(block: &StageBlock) -> &'static str {
    match block {
        StageBlock::SelfAttn(_) => "self_attn",
        StageBlock::Cs3(_) => "cs3",
        StageBlock::Rss(_) => "rss",
        StageBlock::CrossModal(_) => "cross_modal",
        StageBlock::Mamba(m) if m.bwd.is_some() => "bi_mamba",
        StageBlock::Mamba(_) => "mamba",
        StageBlock::ConcatBiMamba(_) => "concat_bi_mamba",
        StageBlock::CrossAttn(_) => "cross_attn",
    }
}

impl Branch {
    /// The once-per-episode text parts of every stage.
    pub fn encode_text(&self, text: Tensor<3>, mask: &Tensor<2, Bool>) -> Vec<StageText> {
        self.stages
            .iter()
            .map(|s| match s {
                StageBlock::Cs3(cs3) => {
                    let _scope = crate::cost::scope("cs3_text");
                    StageText::Cs3(cs3.encode_text(text.clone(), mask))
                }
                StageBlock::CrossModal(l) => {
                    let _scope = crate::cost::scope("cross_modal_text");
                    StageText::KeyValues(l.cross.encode_text(text.clone()))
                }
                StageBlock::CrossAttn(l) => {
                    let _scope = crate::cost::scope("cross_attn_text");
                    StageText::KeyValues(l.encode_text(text.clone()))
                }
                _ => StageText::Nothing,
            })
            .collect()
    }

    /// x `[B,S,D]` with prefix mask `[B,S]`; bias `[B,S,S]` added to self-attention logits.
    pub fn forward(
        &self,
        x: Tensor<3>,
        mask: &Tensor<2, Bool>,
        bias: Option<Tensor<3>>,
        text: &TextContext,
    ) -> Tensor<3> {
        let mask_add = additive_mask(mask);
        assert_eq!(
            text.stages.len(),
            self.stages.len(),
            "one StageText per stage (Branch::encode_text)"
        );
        let mut x = x;
        for (block, part) in self.stages.iter().zip(text.stages) {
            let _scope = crate::cost::scope(stage_name(block));
            x = match (block, part) {
                (StageBlock::SelfAttn(l), _) => l.forward(x, mask_add.clone(), bias.clone()),
                (StageBlock::Cs3(c), StageText::Cs3(t)) => c.forward(x, t),
                (StageBlock::Rss(r), _) => r.forward(x, mask),
                (StageBlock::CrossModal(l), StageText::KeyValues(kv)) => {
                    l.forward(x, mask_add.clone(), bias.clone(), kv, text.mask_add.clone())
                }
                (StageBlock::Mamba(m), _) => m.forward(x, mask),
                (StageBlock::ConcatBiMamba(m), _) => {
                    m.forward_concat(x, mask, text.text.clone(), text.mask)
                }
                (StageBlock::CrossAttn(l), StageText::KeyValues(kv)) => {
                    l.forward(x, kv, text.mask_add.clone())
                }
                (b, _) => panic!(
                    "stage {} got the text parts of another stage (Branch::encode_text)",
                    stage_name(b)
                ),
            };
        }
        x
    }
}
