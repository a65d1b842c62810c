//! The model configuration: every size and every architectural switch
//! (COSMO vs DUET, the ablations, stage orderings), with presets and TOML
//! loading (`preset = "cosmo"` plus any overrides).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::blocks::ssm::SsmConfig;
use crate::branch::{BranchConfig, Stage};
use crate::error::CosmoError;

/// How a ghost node's vector is made from its observations.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum GhostMode {
    /// COSMO: the node encoder over the view-embedding outputs of the
    /// candidate views pointing at it, then the masked mean.
    Encode,
    /// DUET: the mean of the panorama-encoder outputs of those views.
    MeanEncoded,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NavModelConfig {
    /// Hidden width D.
    pub hidden: usize,
    pub heads: usize,
    /// FFN width of every transformer layer.
    pub ffn: usize,
    pub vocab: usize,
    pub max_positions: usize,
    pub type_vocab: usize,
    pub text_layers: usize,
    /// View / object feature width.
    pub feat_dim: usize,
    pub node_layers: usize,
    pub node_pre_ln: bool,
    pub node_final_ln: bool,
    pub ghost: GhostMode,
    pub global_stages: Vec<Stage>,
    pub local_stages: Vec<Stage>,
    pub ssm_expand: usize,
    pub ssm_state: usize,
    /// 0 = ceil(hidden / 16).
    pub dt_rank: usize,
    pub conv_width: usize,
    /// Size of the map step embedding (DUET: 100).
    pub max_steps: usize,
    pub dropout: f64,
    pub ln_eps: f64,
    /// REVERIE object-grounding head.
    pub og_head: bool,
}

impl NavModelConfig {
    /// COSMO at the paper's sizes (DESIGN §5).
    pub fn cosmo() -> Self {
        Self {
            hidden: 312,
            heads: 12,
            ffn: 1200,
            vocab: 30522,
            max_positions: 512,
            type_vocab: 2,
            text_layers: 4,
            feat_dim: 768,
            node_layers: 2,
            node_pre_ln: true,
            node_final_ln: true,
            ghost: GhostMode::Encode,
            global_stages: vec![
                Stage::SelfAttn,
                Stage::Cs3,
                Stage::SelfAttn,
                Stage::CrossModal,
            ],
            local_stages: vec![Stage::Cs3, Stage::Rss, Stage::CrossModal],
            ssm_expand: 2,
            ssm_state: 16,
            dt_rank: 0,
            conv_width: 4,
            max_steps: 100,
            dropout: 0.1,
            ln_eps: 1e-12,
            og_head: false,
        }
    }

    /// DUET at D = 768: 9 text layers, 2 panorama layers, 4 cross-modal layers per branch.
    pub fn duet() -> Self {
        Self {
            hidden: 768,
            ffn: 3072,
            text_layers: 9,
            node_pre_ln: false,
            node_final_ln: false,
            ghost: GhostMode::MeanEncoded,
            global_stages: vec![Stage::CrossModal; 4],
            local_stages: vec![Stage::CrossModal; 4],
            ..Self::cosmo()
        }
    }

    /// A CPU-test-sized COSMO (same structure, tiny widths, no dropout).
    pub fn tiny() -> Self {
        Self {
            hidden: 16,
            heads: 2,
            ffn: 24,
            vocab: 40,
            max_positions: 32,
            text_layers: 1,
            feat_dim: 8,
            node_layers: 1,
            ssm_state: 4,
            max_steps: 16,
            dropout: 0.0,
            ..Self::cosmo()
        }
    }

    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "cosmo" => Some(Self::cosmo()),
            "duet" => Some(Self::duet()),
            "tiny" => Some(Self::tiny()),
            _ => None,
        }
    }

    /// The same model with every `from` stage (both branches) replaced by `to`.
    pub fn replace_stage(mut self, from: Stage, to: Stage) -> Self {
        for s in self
            .global_stages
            .iter_mut()
            .chain(self.local_stages.iter_mut())
        {
            if *s == from {
                *s = to;
            }
        }
        self
    }

    /// Reads a TOML model config: optional `preset` (default "cosmo") and any
    /// field of [`NavModelConfig`] overriding it; either at top level or in a
    /// `[model]` table.
    pub fn from_toml_file(path: &Path) -> Result<Self, CosmoError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CosmoError::Load {
            file: file.clone(),
            detail: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, CosmoError> {
        let err = |key: &str, detail: String| CosmoError::Config {
            file: file.to_string(),
            key: key.to_string(),
            detail,
        };
        let root: toml::Table = toml::from_str(text).map_err(|e| err("", e.to_string()))?;
        let mut table = match root.get("model") {
            Some(toml::Value::Table(t)) => t.clone(),
            Some(_) => return Err(err("model", "expected a table".into())),
            None => root,
        };
        let preset = match table.remove("preset") {
            None => "cosmo".to_string(),
            Some(toml::Value::String(s)) => s,
            Some(_) => return Err(err("preset", "expected a string".into())),
        };
        let base = Self::preset(&preset).ok_or_else(|| {
            err(
                "preset",
                format!("unknown preset `{preset}` (expected cosmo, duet or tiny)"),
            )
        })?;
        let mut merged = toml::Table::try_from(&base).map_err(|e| err("", e.to_string()))?;
        for (k, v) in table {
            if !merged.contains_key(&k) {
                return Err(err(&k, "unknown model key".into()));
            }
            merged.insert(k, v);
        }
        let cfg: Self = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| err("", e.to_string()))?;
        cfg.check().map_err(|(k, d)| err(k, d))?;
        Ok(cfg)
    }

    /// Structural checks: (key, what was expected).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.hidden == 0 || self.heads == 0 || self.hidden % self.heads != 0 {
            return Err((
                "heads",
                format!(
                    "hidden {} must be a positive multiple of heads {}",
                    self.hidden, self.heads
                ),
            ));
        }
        if self.conv_width == 0 {
            return Err(("conv_width", "expected at least 1".into()));
        }
        if self.global_stages.is_empty() || self.local_stages.is_empty() {
            return Err((
                "global_stages",
                "each branch needs at least one stage".into(),
            ));
        }
        Ok(())
    }

    pub fn ssm(&self) -> SsmConfig {
        SsmConfig::new(self.hidden)
            .with_expand(self.ssm_expand)
            .with_d_state(self.ssm_state)
            .with_dt_rank(self.dt_rank)
            .with_conv_width(self.conv_width)
            .with_ln_eps(self.ln_eps)
            .with_dropout(self.dropout)
    }

    pub fn branch(&self, stages: &[Stage]) -> BranchConfig {
        BranchConfig {
            d_model: self.hidden,
            heads: self.heads,
            d_ffn: self.ffn,
            ssm: self.ssm(),
            ln_eps: self.ln_eps,
            dropout: self.dropout,
            stages: stages.to_vec(),
        }
    }
}
