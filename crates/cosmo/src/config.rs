//! The model configuration: every size and every architectural switch
//! (COSMO vs DUET, the ablations, stage orderings), with presets and TOML
//! loading (`preset = "cosmo"` plus any overrides).

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use vln::batch::PanoOrder;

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
    /// The order of the panorama's view tokens (`views` unless set).
    #[serde(default, skip_serializing_if = "PanoOrder::is_views")]
    pub pano_order: PanoOrder,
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
            pano_order: PanoOrder::Views,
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
    /// field of [`NavModelConfig`] overriding it; either all at top level or
    /// all in a `[model]` table. Every key is range-checked ([`Self::check`]);
    /// errors name the key as `model.<field>`.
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
        let mut root: toml::Table = toml::from_str(text).map_err(|e| err("", e.to_string()))?;
        let table = match root.remove("model") {
            None => root,
            Some(toml::Value::Table(t)) => {
                if let Some(k) = root.keys().next() {
                    return Err(err(
                        k,
                        "unknown key: this file keeps its model keys in [model], so nothing may stand beside it".into(),
                    ));
                }
                t
            }
            Some(_) => return Err(err("model", "expected a table".into())),
        };
        Self::from_table(table, file)
    }

    /// The model of a `[model]` table (a model file's or a run config's):
    /// `preset` plus overrides, range-checked.
    pub fn from_table(mut table: toml::Table, file: &str) -> Result<Self, CosmoError> {
        let err = |key: &str, detail: String| CosmoError::Config {
            file: file.to_string(),
            key: if key.is_empty() {
                "model".to_string()
            } else {
                format!("model.{key}")
            },
            detail,
        };
        let preset = match table.remove("preset") {
            None => "cosmo".to_string(),
            Some(toml::Value::String(s)) => s,
            Some(v) => return Err(err("preset", format!("{v}: expected a string"))),
        };
        let base = Self::preset(&preset).ok_or_else(|| {
            err(
                "preset",
                format!("unknown preset `{preset}` (expected cosmo, duet or tiny)"),
            )
        })?;
        let base = toml::Table::try_from(&base).map_err(|e| err("", e.to_string()))?;
        let cfg: Self = parse_table(&base, &table).map_err(|(k, d)| err(&k, d))?;
        cfg.check().map_err(|(k, d)| err(k, d))?;
        Ok(cfg)
    }

    /// Every key against its allowed range: Err((field, "`value` is outside
    /// `range`" or what else was expected)). The upper bounds sit far above
    /// any published model; they catch typos before anything is allocated.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let d = self.hidden;
        for (key, v, lo, hi) in [
            ("hidden", d, 1, 16_384),
            ("heads", self.heads, 1, d.max(1)),
            ("ffn", self.ffn, 1, 65_536),
            ("vocab", self.vocab, 1, 1 << 20),
            ("max_positions", self.max_positions, 1, 65_536),
            ("type_vocab", self.type_vocab, 1, 64),
            ("text_layers", self.text_layers, 1, 128),
            ("feat_dim", self.feat_dim, 1, 65_536),
            ("node_layers", self.node_layers, 1, 128),
            ("ssm_expand", self.ssm_expand, 1, 64),
            ("ssm_state", self.ssm_state, 1, 4_096),
            ("dt_rank", self.dt_rank, 0, d),
            ("conv_width", self.conv_width, 1, 256),
            ("max_steps", self.max_steps, 1, 1 << 20),
            ("global_stages", self.global_stages.len(), 1, 64),
            ("local_stages", self.local_stages.len(), 1, 64),
        ] {
            let unit = if key.ends_with("_stages") {
                " stages"
            } else {
                ""
            };
            int_in(v as u64, lo as u64, hi as u64, unit).map_err(|e| (key, e))?;
        }
        if d % self.heads != 0 {
            return Err((
                "heads",
                format!("{}: expected a divisor of hidden = {d}", self.heads),
            ));
        }
        float_in(self.dropout, Bound::Closed(0.0), Bound::Open(1.0)).map_err(|e| ("dropout", e))?;
        float_in(self.ln_eps, Bound::Open(0.0), Bound::Closed(1.0)).map_err(|e| ("ln_eps", e))?;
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

/// Deserializes `base` overridden by `user` (a TOML table's keys); on failure
/// names the `user` key at fault (unknown, or of the wrong type) with serde's
/// message, or "" when no single key is.
pub(crate) fn parse_table<T: DeserializeOwned>(
    base: &toml::Table,
    user: &toml::Table,
) -> Result<T, (String, String)> {
    fn merged<'a, T: DeserializeOwned>(
        base: &toml::Table,
        keys: impl Iterator<Item = (&'a String, &'a toml::Value)>,
    ) -> Result<T, toml::de::Error> {
        let mut t = base.clone();
        t.extend(keys.map(|(k, v)| (k.clone(), v.clone())));
        toml::Value::Table(t).try_into()
    }
    merged(base, user.iter()).map_err(|e| {
        let key = user
            .iter()
            .find(|kv| merged::<T>(base, std::iter::once(*kv)).is_err())
            .map_or(String::new(), |(k, _)| k.clone());
        (key, e.message().to_string())
    })
}

/// `v` in `[lo, hi]`, else "`v`[unit] is outside [lo, hi]".
pub(crate) fn int_in(v: u64, lo: u64, hi: u64, unit: &str) -> Result<(), String> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(format!("{v}{unit} is outside [{lo}, {hi}]"))
    }
}

/// One end of an allowed interval of floats (`Open(f64::INFINITY)`: unbounded).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Bound {
    Closed(f64),
    Open(f64),
}

/// `v` within `lo`..`hi`, else "`v` is outside [0, 1)" (NaN is never within).
pub(crate) fn float_in(v: f64, lo: Bound, hi: Bound) -> Result<(), String> {
    let above = match lo {
        Bound::Closed(l) => v >= l,
        Bound::Open(l) => v > l,
    };
    let below = match hi {
        Bound::Closed(h) => v <= h,
        Bound::Open(h) => v < h,
    };
    if above && below {
        return Ok(());
    }
    let (l, lb) = match lo {
        Bound::Closed(l) => (l, '['),
        Bound::Open(l) => (l, '('),
    };
    let (h, hb) = match hi {
        Bound::Closed(h) => (h, ']'),
        Bound::Open(h) => (h, ')'),
    };
    Err(format!(
        "{} is outside {lb}{}, {}{hb}",
        num(v),
        num(l),
        num(h)
    ))
}

/// A float as a person writes it: `1.5`, `2`, `1e-12`, `inf`, `NaN`.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}
