//! Run presets in TOML: where the data comes from, the model (a preset plus
//! overrides, see [`NavModelConfig`]), and the pretraining and fine-tuning
//! schedules. Unknown keys are errors naming the file and the key.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use vln::features::FEAT_DIM;
use vln::synth::Split;

use crate::config::{float_in, int_in, parse_table, Bound, NavModelConfig};
use crate::device::DeviceSpec;
use crate::error::CosmoError;
use crate::model::PARTS;
use crate::precision::Precision;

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
    /// Where training and validation compute: `cpu` (the default), `vulkan`,
    /// `vulkan:N`, `vulkan:cpu`, `wgpu`... (see [`crate::device`]);
    /// `--device` overrides it. Data stays on the host and checkpoints load
    /// on any device, so a run may resume elsewhere.
    #[serde(skip_serializing_if = "is_cpu")]
    pub device: DeviceSpec,
    /// Data-parallel training (see [`super::parallel`]): each step's batch
    /// is split over these devices, run side by side, and their gradients
    /// averaged on the first, which holds the optimizer and evaluates. Its
    /// first entry is the run's device (`run.device` may be left out);
    /// `--devices` sets it. Empty: `run.device` alone.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub devices: Vec<DeviceSpec>,
    /// What the matrix products compute in: `f32` (the default), or `f16`
    /// or `bf16` with f32 weights and the rest in f32 (see
    /// [`crate::precision`]); `--precision` overrides it. A device without
    /// the type's arithmetic is an error when the run opens it.
    #[serde(skip_serializing_if = "is_f32")]
    pub precision: Precision,
}

fn is_cpu(d: &DeviceSpec) -> bool {
    *d == DeviceSpec::Cpu
}

fn is_f32(p: &Precision) -> bool {
    *p == Precision::F32
}

/// Most devices one run trains on.
pub const MAX_DEVICES: usize = 64;

impl RunSection {
    /// The devices a step computes on, opened: `run.devices`, or
    /// `run.device` alone, each checked to compute in `run.precision`. The
    /// first holds the model and evaluates.
    pub fn open_devices(&self) -> Result<Vec<burn::prelude::Device>, CosmoError> {
        let specs = if self.devices.is_empty() {
            std::slice::from_ref(&self.device)
        } else {
            &self.devices[..]
        };
        specs.iter().map(|d| d.open_for(self.precision)).collect()
    }

    /// `run.device` alone, opened and checked as [`Self::open_devices`]
    /// does (evaluation's).
    pub fn open_device(&self) -> Result<burn::prelude::Device, CosmoError> {
        self.device.open_for(self.precision)
    }
}

impl Default for RunSection {
    fn default() -> Self {
        RunSection {
            name: "run".into(),
            out_dir: PathBuf::from("runs/run"),
            seed: 0,
            task: Task::R2r,
            device: DeviceSpec::Cpu,
            devices: Vec::new(),
            precision: Precision::F32,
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
    /// Augmented data (the `train_aug` split, see `vln::synth`), drawn on
    /// only by a phase whose `splits` name it: houses of its own and paths
    /// per house. Left out of config files when 0, as in runs written
    /// before the keys existed.
    #[serde(skip_serializing_if = "is_zero")]
    pub aug_houses: usize,
    #[serde(skip_serializing_if = "is_zero")]
    pub aug_paths: usize,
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
            aug_houses: d.aug_houses,
            aug_paths: d.aug_paths,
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
            aug_houses: self.aug_houses,
            aug_paths: self.aug_paths,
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
    /// Longest instruction in tokens, `[CLS]` and `[SEP]` included.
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
    /// The splits batches are drawn from, as one pool (e.g. `["train",
    /// "train_aug"]`: DUET pretrains on R2R and PREVALENT's augmented data).
    #[serde(skip_serializing_if = "is_train_only")]
    pub splits: Vec<String>,
    pub optim: OptimSection,
    /// Mix ratios: one task per step, drawn with these weights.
    pub mlm: f64,
    pub mrc: f64,
    pub sap: f64,
    pub og: f64,
    /// Share of SAP's items whose teacher first walks off the path, to a
    /// random viewpoint of the house, and back (DUET's off-path SAP draws;
    /// see [`super::pretrain::with_detour`]). Left out of config files when
    /// 0, the share of runs written before the key existed.
    #[serde(skip_serializing_if = "is_zero")]
    pub detours: f64,
    pub log_every: u64,
    pub checkpoint_every: u64,
}

fn is_zero<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
}

/// The phases' default `splits`, left out of config files (as in runs
/// written before the key existed).
fn is_train_only(s: &[String]) -> bool {
    s == ["train"]
}

fn train_only() -> Vec<String> {
    vec!["train".into()]
}

fn all_parts() -> Vec<String> {
    PARTS.iter().map(|p| p.to_string()).collect()
}

fn is_all_parts(s: &[String]) -> bool {
    s == PARTS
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
            splits: train_only(),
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
            detours: 0.0,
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
    /// The splits batches are drawn from, as one pool.
    #[serde(skip_serializing_if = "is_train_only")]
    pub splits: Vec<String>,
    /// The parts of the pretrained model fine-tuning starts from (of
    /// [`crate::model::PARTS`]); the others start from the weights
    /// fine-tuning alone starts from. Default: all (DUET's). Left out of
    /// config files when all.
    #[serde(skip_serializing_if = "is_all_parts")]
    pub from_pretrain: Vec<String>,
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
            splits: train_only(),
            from_pretrain: all_parts(),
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

/// A phase's `splits`: at least one, each once, each a name that reads as
/// an annotation file's (`R2R_<split>[_enc].json`), never `test` (no paths).
fn check_train_splits(splits: &[String]) -> Result<(), String> {
    if splits.is_empty() {
        return Err(
            "[]: expected at least one split to draw batches from, e.g. [\"train\"]".into(),
        );
    }
    for (k, split) in splits.iter().enumerate() {
        let name_like = !split.is_empty()
            && split
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !name_like {
            return Err(format!(
                "`{split}`: expected a split name (letters, digits, `_`, `-`), as in R2R_<split>.json"
            ));
        }
        if split == "test" {
            return Err("`test` has no ground-truth paths to train on".into());
        }
        if splits[..k].contains(split) {
            return Err(format!("`{split}` is listed twice"));
        }
    }
    Ok(())
}

/// `finetune.from_pretrain`: at least one part, each once, each of [`PARTS`].
fn check_parts(parts: &[String]) -> Result<(), String> {
    if parts.is_empty() {
        return Err(format!(
            "[]: expected at least one of {PARTS:?} (pretrain.steps = 0 fine-tunes from fresh weights)"
        ));
    }
    for (k, part) in parts.iter().enumerate() {
        if !PARTS.contains(&part.as_str()) {
            return Err(format!(
                "unknown part `{part}` (expected some of {PARTS:?})"
            ));
        }
        if parts[..k].contains(part) {
            return Err(format!("`{part}` is listed twice"));
        }
    }
    Ok(())
}

/// The splits `finetune.eval_splits` may name: those with ground-truth paths.
pub const EVAL_SPLITS: [&str; 3] = ["val_seen", "val_unseen", "train"];

impl RunConfig {
    pub fn from_toml_file(path: &Path) -> Result<Self, CosmoError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CosmoError::Load {
            file: file.clone(),
            detail: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Parses a run config and range-checks every key ([`Self::check`]):
    /// an unknown section or key, a value of the wrong type or outside its
    /// range is an error naming the file and the key.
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
        let table = |name: &str| match root.get(name) {
            None => Ok(toml::Table::new()),
            Some(toml::Value::Table(t)) => Ok(t.clone()),
            Some(v) => Err(err(name, format!("{v}: expected a table"))),
        };
        fn section<T: DeserializeOwned + Serialize + Default>(
            user: toml::Table,
            name: &str,
            file: &str,
        ) -> Result<T, CosmoError> {
            let err = |key: String, detail: String| CosmoError::Config {
                file: file.to_string(),
                key,
                detail,
            };
            let base = toml::Table::try_from(T::default())
                .map_err(|e| err(name.to_string(), e.to_string()))?;
            parse_table(&base, &user).map_err(|(k, d)| {
                err(
                    if k.is_empty() {
                        name.to_string()
                    } else {
                        format!("{name}.{k}")
                    },
                    d,
                )
            })
        }
        let run_table = table("run")?;
        let device_given = run_table.contains_key("device");
        let mut cfg = RunConfig {
            run: section(run_table, "run", file)?,
            data: section(table("data")?, "data", file)?,
            model: NavModelConfig::from_table(table("model")?, file)?,
            pretrain: section(table("pretrain")?, "pretrain", file)?,
            finetune: section(table("finetune")?, "finetune", file)?,
        };
        // `run.devices` names the run's device first; `run.device` may be left out.
        if let (false, Some(first)) = (device_given, cfg.run.devices.first()) {
            cfg.run.device = *first;
        }
        cfg.check().map_err(|(k, d)| err(&k, d))?;
        Ok(cfg)
    }

    /// Every key against its allowed range, and the keys against each other:
    /// Err((key, "`value` is outside `range`" or what else was expected)).
    /// Upper bounds catch typos; they sit far above any real run.
    pub fn check(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, detail: String| Err((key.to_string(), detail));
        let int = |key: &str, v: u64, lo: u64, hi: u64| {
            int_in(v, lo, hi, "").map_err(|d| (key.to_string(), d))
        };
        let float = |key: &str, v: f64, lo: Bound, hi: Bound| {
            float_in(v, lo, hi).map_err(|d| (key.to_string(), d))
        };
        let at_least_0 = (Bound::Closed(0.0), Bound::Open(f64::INFINITY));
        self.model
            .check()
            .map_err(|(k, d)| (format!("model.{k}"), d))?;
        if self.run.out_dir.as_os_str().is_empty() {
            return bad("run.out_dir", "\"\": expected a folder path".into());
        }
        let devices = self.run.devices.len();
        int_in(devices as u64, 0, MAX_DEVICES as u64, " devices")
            .map_err(|d| ("run.devices".to_string(), d))?;
        if let Some(first) = self.run.devices.first() {
            if *first != self.run.device {
                return bad(
                    "run.device",
                    format!(
                        "\"{}\" but run.devices starts with \"{first}\": the run's device is the \
                         first of run.devices (leave run.device out)",
                        self.run.device
                    ),
                );
            }
            for (key, batch, used) in [
                (
                    "finetune.batch",
                    self.finetune.batch,
                    self.finetune.steps > 0,
                ),
                (
                    "pretrain.batch",
                    self.pretrain.batch,
                    self.pretrain.steps > 0,
                ),
            ] {
                if used && batch < devices {
                    return bad(
                        key,
                        format!(
                            "{batch}: expected at least one row per device of run.devices ({devices})"
                        ),
                    );
                }
            }
        }
        let d = &self.data;
        if !["synthetic", "files"].contains(&d.source.as_str()) {
            return bad(
                "data.source",
                format!("expected \"synthetic\" or \"files\", got \"{}\"", d.source),
            );
        }
        let synthetic = d.source == "synthetic";
        if !synthetic && d.dir.is_none() {
            return bad(
                "data.dir",
                "a dataset folder is required when data.source = \"files\"".into(),
            );
        }
        if let Some(f) = d.feature_dim {
            int("data.feature_dim", f as u64, 1, FEAT_DIM as u64)?;
            if !synthetic && f != self.model.feat_dim {
                return bad(
                    "model.feat_dim",
                    format!(
                        "{} but data.feature_dim = {f}: expected them equal",
                        self.model.feat_dim
                    ),
                );
            }
        }
        let s = &d.synth;
        for (key, v, lo, hi) in [
            ("data.synth.houses", s.houses, 1, 100_000),
            ("data.synth.feature_dim", s.feature_dim, 1, 65_536),
            ("data.synth.logit_dim", s.logit_dim, 0, 65_536),
            ("data.synth.train_paths", s.train_paths, 1, 100_000),
            ("data.synth.val_seen_paths", s.val_seen_paths, 0, 100_000),
            ("data.synth.unseen_paths", s.unseen_paths, 0, 100_000),
            ("data.synth.aug_houses", s.aug_houses, 0, 100_000),
            ("data.synth.aug_paths", s.aug_paths, 0, 100_000),
            (
                "data.synth.instructions_per_path",
                s.instructions_per_path,
                1,
                100,
            ),
        ] {
            int(key, v as u64, lo, hi)?;
        }
        float(
            "data.synth.unseen_fraction",
            s.unseen_fraction,
            Bound::Closed(0.0),
            Bound::Open(1.0),
        )?;
        if synthetic {
            if s.feature_dim != self.model.feat_dim {
                return bad(
                    "model.feat_dim",
                    format!(
                        "{}: expected data.synth.feature_dim = {}",
                        self.model.feat_dim, s.feature_dim
                    ),
                );
            }
            let houses = vln::synth::house_splits(&s.to_synth());
            let count = |sp: vln::synth::Split| houses.iter().filter(|h| **h == sp).count();
            let (train, unseen) = (count(Split::Train), count(Split::ValUnseen));
            if train == 0 {
                return bad(
                    "data.synth.unseen_fraction",
                    format!(
                        "{} holds out {unseen} + {} of the {} houses for val_unseen and test, leaving none for training",
                        s.unseen_fraction,
                        count(Split::Test),
                        s.houses
                    ),
                );
            }
            for split in &self.finetune.eval_splits {
                let empty = match split.as_str() {
                    "val_seen" if s.val_seen_paths == 0 => Some("data.synth.val_seen_paths = 0"),
                    "val_unseen" if unseen == 0 => {
                        Some("no house is held out for it (data.synth.houses < 3)")
                    }
                    "val_unseen" if s.unseen_paths == 0 => Some("data.synth.unseen_paths = 0"),
                    _ => None,
                };
                if let Some(why) = empty {
                    return bad(
                        "finetune.eval_splits",
                        format!("the synthetic world's {split} split would be empty: {why}"),
                    );
                }
            }
        }
        int(
            "data.max_instr_len",
            d.max_instr_len as u64,
            3,
            self.model.max_positions as u64,
        )
        .map_err(|(k, e)| {
            (
                k,
                format!("{e} (at least [CLS] word [SEP], at most model.max_positions)"),
            )
        })?;
        let p = &self.pretrain;
        let f = &self.finetune;
        for (phase, batch, o) in [
            ("pretrain", p.batch, &p.optim),
            ("finetune", f.batch, &f.optim),
        ] {
            int(&format!("{phase}.batch"), batch as u64, 1, 65_536)?;
            let key = |k: &str| format!("{phase}.optim.{k}");
            float(&key("lr"), o.lr, Bound::Open(0.0), Bound::Closed(1.0))?;
            float(
                &key("weight_decay"),
                o.weight_decay,
                Bound::Closed(0.0),
                Bound::Closed(1.0),
            )?;
            float(&key("grad_clip"), o.grad_clip, at_least_0.0, at_least_0.1)?;
        }
        for (key, w) in [
            ("pretrain.mlm", p.mlm),
            ("pretrain.mrc", p.mrc),
            ("pretrain.sap", p.sap),
            ("pretrain.og", p.og),
            ("finetune.teacher_weight", f.teacher_weight),
            ("finetune.sample_weight", f.sample_weight),
            ("finetune.og_weight", f.og_weight),
        ] {
            float(key, w, at_least_0.0, at_least_0.1)?;
        }
        float(
            "pretrain.detours",
            p.detours,
            Bound::Closed(0.0),
            Bound::Closed(1.0),
        )?;
        if p.steps > 0 && p.mix().iter().all(|w| *w == 0.0) {
            return bad(
                "pretrain",
                "at least one of mlm, mrc, sap, og needs a positive ratio".into(),
            );
        }
        if p.og > 0.0 && !self.model.og_head {
            return bad(
                "pretrain.og",
                "the OG task needs model.og_head = true".into(),
            );
        }
        if p.og > 0.0 && self.run.task != Task::Reverie {
            return bad(
                "pretrain.og",
                "the OG task needs REVERIE data: set run.task = \"reverie\"".into(),
            );
        }
        if self.run.task == Task::Reverie && !self.model.og_head {
            return bad(
                "model.og_head",
                "REVERIE runs ground objects: expected model.og_head = true".into(),
            );
        }
        if f.steps > 0 && f.teacher_weight == 0.0 && f.sample_weight == 0.0 {
            return bad(
                "finetune",
                "at least one of teacher_weight, sample_weight needs to be positive".into(),
            );
        }
        int("finetune.max_actions", f.max_actions as u64, 1, 1_000)?;
        if f.eval_splits.is_empty() {
            return bad(
                "finetune.eval_splits",
                format!("[]: expected at least one of {EVAL_SPLITS:?} (the first selects best.*)"),
            );
        }
        for (k, split) in f.eval_splits.iter().enumerate() {
            if !EVAL_SPLITS.contains(&split.as_str()) {
                return bad(
                    "finetune.eval_splits",
                    format!("unknown split `{split}` (expected one of {EVAL_SPLITS:?}: splits with ground truth)"),
                );
            }
            if f.eval_splits[..k].contains(split) {
                return bad("finetune.eval_splits", format!("`{split}` is listed twice"));
            }
        }
        for (key, splits) in [
            ("pretrain.splits", &p.splits),
            ("finetune.splits", &f.splits),
        ] {
            check_train_splits(splits).map_err(|e| (key.to_string(), e))?;
        }
        check_parts(&f.from_pretrain).map_err(|e| ("finetune.from_pretrain".to_string(), e))?;
        for (key, splits) in self.phase_splits() {
            if synthetic && s.aug_paths == 0 && splits.iter().any(|x| x == "train_aug") {
                return bad(
                    key,
                    "`train_aug` is empty in this world: set data.synth.aug_paths > 0 (and data.synth.aug_houses for houses of its own)".into(),
                );
            }
        }
        if synthetic && s.aug_houses > 0 && s.aug_paths == 0 {
            return bad(
                "data.synth.aug_houses",
                format!(
                    "{}: its houses would hold no paths with data.synth.aug_paths = 0",
                    s.aug_houses
                ),
            );
        }
        Ok(())
    }

    /// The `splits` of the phases that run (steps > 0), with their keys.
    pub fn phase_splits(&self) -> Vec<(&'static str, &[String])> {
        let (p, f) = (&self.pretrain, &self.finetune);
        [
            ("pretrain.splits", p.steps, &p.splits),
            ("finetune.splits", f.steps, &f.splits),
        ]
        .into_iter()
        .filter(|(_, steps, _)| *steps > 0)
        .map(|(key, _, splits)| (key, splits.as_slice()))
        .collect()
    }

    /// The splits the phases that run train on beyond `data::RUN_SPLITS`
    /// (which a run always reads when present).
    pub fn training_splits(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for (_, splits) in self.phase_splits() {
            for s in splits {
                if !super::data::RUN_SPLITS.contains(&s.as_str()) && !out.contains(s) {
                    out.push(s.clone());
                }
            }
        }
        out
    }

    /// The config as TOML (stored next to checkpoints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("run config serialises")
    }
}
