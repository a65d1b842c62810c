//! Run presets in TOML: where the data comes from, the model (a preset plus
//! overrides, see [`NavModelConfig`]), and the pretraining and fine-tuning
//! schedules. Unknown keys are errors naming the file and the key.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::NavModelConfig;
use crate::error::CosmoError;

#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    R2r,
    Reverie,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunSection {
    pub name: String,
    /// Checkpoints, logs and pictures go here.
    pub out_dir: PathBuf,
    pub seed: u64,
    pub task: Task,
}

impl Default for RunSection {
    fn default() -> Self {
        RunSection {
            name: "run".into(),
            out_dir: PathBuf::from("runs/run"),
            seed: 0,
            task: Task::R2r,
        }
    }
}

/// A synthetic world generated in-process (see `vln::synth`).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SynthSection {
    pub seed: u64,
    pub houses: usize,
    pub feature_dim: usize,
    pub logit_dim: usize,
    pub train_paths: usize,
    pub val_seen_paths: usize,
    pub unseen_paths: usize,
    pub instructions_per_path: usize,
    pub unseen_fraction: f64,
}

impl Default for SynthSection {
    fn default() -> Self {
        let d = vln::synth::SynthConfig::default();
        SynthSection {
            seed: d.seed,
            houses: d.houses,
            feature_dim: d.feature_dim,
            logit_dim: d.logit_dim,
            train_paths: d.train_paths,
            val_seen_paths: d.val_seen_paths,
            unseen_paths: d.unseen_paths,
            instructions_per_path: d.instructions_per_path,
            unseen_fraction: d.unseen_fraction,
        }
    }
}

impl SynthSection {
    pub fn to_synth(&self) -> vln::synth::SynthConfig {
        vln::synth::SynthConfig {
            seed: self.seed,
            houses: self.houses,
            feature_dim: self.feature_dim,
            logit_dim: self.logit_dim,
            train_paths: self.train_paths,
            val_seen_paths: self.val_seen_paths,
            unseen_paths: self.unseen_paths,
            instructions_per_path: self.instructions_per_path,
            unseen_fraction: self.unseen_fraction,
        }
    }
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DataSection {
    /// "synthetic" (generated in-process from `[data.synth]`) or "files"
    /// (a dataset folder: connectivity, annotations, HDF5 features).
    pub source: String,
    /// The dataset folder (DUET layout) when `source = "files"`.
    pub dir: Option<PathBuf>,
    /// Longest instruction in tokens, [CLS] and [SEP] included.
    pub max_instr_len: usize,
    /// Files: BERT `vocab.txt` or `tokenizer.json`, to tokenise annotations
    /// without DUET's `instr_encodings` (and to size the embedding table).
    pub vocab: Option<PathBuf>,
    /// Files: the view-feature HDF5, relative to `dir` (default `features/views.hdf5`).
    pub view_features: Option<PathBuf>,
    /// Files: feature columns used, the first ones of the file's 768
    /// (ImageNet logits after them are never features); default 768.
    pub feature_dim: Option<usize>,
    /// Files: viewpoints kept decoded in memory per feature file (an LRU);
    /// 0 decodes on every read. Real R2R has about 10.5k viewpoints, ~1.1 GB
    /// at 768 columns: setting it above that reads each one once.
    pub feature_cache: usize,
    pub synth: SynthSection,
}

/// Viewpoints cached by default: 1024 x 36 x 1768 f32 is ~260 MB at most.
pub const DEFAULT_FEATURE_CACHE: usize = 1024;

impl Default for DataSection {
    fn default() -> Self {
        DataSection {
            source: "synthetic".into(),
            dir: None,
            max_instr_len: 80,
            vocab: None,
            view_features: None,
            feature_dim: None,
            feature_cache: DEFAULT_FEATURE_CACHE,
            synth: SynthSection::default(),
        }
    }
}

/// Optimiser and schedule shared by both phases.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OptimSection {
    pub lr: f64,
    /// Linear warmup steps, then linear decay to 0 at `steps`.
    pub warmup: u64,
    pub weight_decay: f64,
    /// Global gradient-norm clip (0 = none).
    pub grad_clip: f64,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PretrainSection {
    pub steps: u64,
    pub batch: usize,
    pub optim: OptimSection,
    /// Mix ratios: one task per step, drawn with these weights.
    pub mlm: f64,
    pub mrc: f64,
    pub sap: f64,
    pub og: f64,
    pub log_every: u64,
    pub checkpoint_every: u64,
}

impl PretrainSection {
    /// The mix ratios in draw order: MLM, SAP, OG, MRC.
    pub fn mix(&self) -> [f64; 4] {
        [self.mlm, self.sap, self.og, self.mrc]
    }
}

impl Default for PretrainSection {
    fn default() -> Self {
        PretrainSection {
            steps: 0,
            batch: 8,
            optim: OptimSection {
                lr: 5e-5,
                warmup: 100,
                weight_decay: 0.01,
                grad_clip: 40.0,
            },
            mlm: 1.0,
            mrc: 1.0,
            sap: 1.0,
            og: 0.0,
            log_every: 10,
            checkpoint_every: 0,
        }
    }
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FinetuneSection {
    pub steps: u64,
    pub batch: usize,
    pub optim: OptimSection,
    /// Weight of the teacher-forced rollout loss (DUET: 0.2).
    pub teacher_weight: f64,
    /// Weight of the sampled rollout loss with expert labels (DUET: 1).
    pub sample_weight: f64,
    /// Episode length limit in actions (R2R: 15).
    pub max_actions: usize,
    /// Weight of the REVERIE object-grounding loss.
    pub og_weight: f64,
    /// Validate (and keep the best checkpoint by SR + SPL) every N steps; 0 = at the end only.
    pub eval_every: u64,
    /// Splits validated; the first one selects the best checkpoint.
    pub eval_splits: Vec<String>,
    /// Cap on validation episodes per split (0 = all).
    pub eval_limit: usize,
    pub log_every: u64,
    pub checkpoint_every: u64,
}

impl Default for FinetuneSection {
    fn default() -> Self {
        FinetuneSection {
            steps: 0,
            batch: 8,
            optim: OptimSection {
                lr: 1e-5,
                warmup: 0,
                weight_decay: 0.01,
                grad_clip: 40.0,
            },
            teacher_weight: 0.2,
            sample_weight: 1.0,
            max_actions: 15,
            og_weight: 1.0,
            eval_every: 0,
            eval_splits: vec!["val_unseen".into(), "val_seen".into()],
            eval_limit: 0,
            log_every: 10,
            checkpoint_every: 0,
        }
    }
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct RunConfig {
    pub run: RunSection,
    pub data: DataSection,
    pub model: NavModelConfig,
    pub pretrain: PretrainSection,
    pub finetune: FinetuneSection,
}

const SECTIONS: [&str; 5] = ["run", "data", "model", "pretrain", "finetune"];

impl RunConfig {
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
        if let Some(k) = root.keys().find(|k| !SECTIONS.contains(&k.as_str())) {
            return Err(err(
                k,
                format!("unknown section (expected one of {SECTIONS:?})"),
            ));
        }
        fn section<T: for<'de> Deserialize<'de> + Default>(
            root: &toml::Table,
            name: &str,
            file: &str,
        ) -> Result<T, CosmoError> {
            match root.get(name) {
                None => Ok(T::default()),
                Some(v) => v
                    .clone()
                    .try_into()
                    .map_err(|e: toml::de::Error| CosmoError::Config {
                        file: file.to_string(),
                        key: name.to_string(),
                        detail: e.message().to_string(),
                    }),
            }
        }
        let model = match root.get("model") {
            None => NavModelConfig::cosmo(),
            Some(toml::Value::Table(t)) => NavModelConfig::from_toml_str(
                &toml::to_string(t).map_err(|e| err("model", e.to_string()))?,
                file,
            )?,
            Some(_) => return Err(err("model", "expected a table".into())),
        };
        let cfg = RunConfig {
            run: section(&root, "run", file)?,
            data: section(&root, "data", file)?,
            model,
            pretrain: section(&root, "pretrain", file)?,
            finetune: section(&root, "finetune", file)?,
        };
        cfg.check().map_err(|(k, d)| err(k, d))?;
        Ok(cfg)
    }

    /// Cross-field checks: (key, what was expected).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !["synthetic", "files"].contains(&self.data.source.as_str()) {
            return Err((
                "data.source",
                format!(
                    "expected \"synthetic\" or \"files\", got \"{}\"",
                    self.data.source
                ),
            ));
        }
        if self.data.source == "files" && self.data.dir.is_none() {
            return Err((
                "data.dir",
                "a dataset folder is required when data.source = \"files\"".into(),
            ));
        }
        if let Some(d) = self.data.feature_dim {
            if self.data.source == "files" && d != self.model.feat_dim {
                return Err((
                    "model.feat_dim",
                    format!(
                        "{} but data.feature_dim = {d}: expected them equal",
                        self.model.feat_dim
                    ),
                ));
            }
        }
        if self.data.source == "synthetic" && self.data.synth.feature_dim != self.model.feat_dim {
            return Err((
                "model.feat_dim",
                format!(
                    "expected data.synth.feature_dim = {}",
                    self.data.synth.feature_dim
                ),
            ));
        }
        if self.data.max_instr_len < 3 || self.data.max_instr_len > self.model.max_positions {
            return Err((
                "data.max_instr_len",
                format!(
                    "expected 3..={} (the model's max_positions)",
                    self.model.max_positions
                ),
            ));
        }
        for (k, b) in [
            ("pretrain.batch", self.pretrain.batch),
            ("finetune.batch", self.finetune.batch),
        ] {
            if b == 0 {
                return Err((k, "expected at least 1".into()));
            }
        }
        let p = &self.pretrain;
        if p.steps > 0 && p.mix().iter().all(|w| *w <= 0.0) {
            return Err((
                "pretrain",
                "at least one of mlm, mrc, sap, og needs a positive ratio".into(),
            ));
        }
        if p.mix().iter().any(|w| *w < 0.0 || !w.is_finite()) {
            return Err(("pretrain", "mix ratios must be finite and >= 0".into()));
        }
        if p.og > 0.0 && !self.model.og_head {
            return Err((
                "pretrain.og",
                "the OG task needs model.og_head = true".into(),
            ));
        }
        if p.og > 0.0 && self.run.task != Task::Reverie {
            return Err((
                "pretrain.og",
                "the OG task needs REVERIE data: set run.task = \"reverie\"".into(),
            ));
        }
        if self.run.task == Task::Reverie && !self.model.og_head {
            return Err((
                "model.og_head",
                "REVERIE runs ground objects: expected model.og_head = true".into(),
            ));
        }
        let f = &self.finetune;
        for (key, w) in [
            ("finetune.teacher_weight", f.teacher_weight),
            ("finetune.sample_weight", f.sample_weight),
            ("finetune.og_weight", f.og_weight),
        ] {
            if w < 0.0 || !w.is_finite() {
                return Err((key, "expected a finite value >= 0".into()));
            }
        }
        if f.steps > 0 && f.teacher_weight <= 0.0 && f.sample_weight <= 0.0 {
            return Err((
                "finetune",
                "at least one of teacher_weight, sample_weight needs to be positive".into(),
            ));
        }
        if f.max_actions == 0 {
            return Err(("finetune.max_actions", "expected at least 1".into()));
        }
        for s in &self.finetune.eval_splits {
            if !["val_seen", "val_unseen", "train", "test"].contains(&s.as_str()) {
                return Err((
                    "finetune.eval_splits",
                    format!("unknown split `{s}` (expected val_seen, val_unseen, train)"),
                ));
            }
        }
        Ok(())
    }

    /// The config as TOML (stored next to checkpoints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("run config serialises")
    }
}
