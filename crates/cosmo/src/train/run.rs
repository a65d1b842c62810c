//! A whole run from a [`RunConfig`]: data, optional pretraining, DAgger
//! fine-tuning with validation and best-checkpoint selection, and the
//! files it leaves in `run.out_dir`:
//!
//! - `world/`               synthetic data only: the dataset folder (connectivity, R2R or
//!                          REVERIE with BBoxes.json, synth.json)
//! - `log.jsonl`            one record per logged step and per validation
//! - `pretrain_last.*`      pretraining checkpoint (model + heads + optimizer)
//! - `last.*`, `best.*`     fine-tuning checkpoints (best by SR + SPL on the first eval split;
//!                          REVERIE: its SR + SPL by goal viewpoints)
//! - `config.toml`          the effective config
//!
//! A folder that holds a run is never replaced by surprise: commands claim
//! it first ([`claim_run_folder`]): a new run refuses it, `--resume`
//! continues it (after checking that its checkpoints load and its config
//! is the one asked for) and `--force` deletes it and starts over.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use burn::module::Module;
use burn::prelude::*;
use serde_json::{json, Map, Value};

use vln::synth;

use crate::error::{CosmoError, RUN_CONFIG};
use crate::model::{NavModel, PARTS};

use super::checkpoint::{self, atomic_write};
use super::data::{FilesOptions, NavData, NavItem};
use super::evaluate::{evaluate, EvalResult};
use super::log::JsonlLog;
use super::mrc::mrc_loss;
use super::pretrain::{
    check_tasks, draw_task, mlm_loss, og_loss, sap_loss, PretrainModel, PretrainTask,
};
use super::reverie::{along_path, finetune_draw};
use super::rng::{burn_rng_lock, purpose, DataOrder, Rng};
use super::rollout::{rollout_og, Feedback, OgLoss};
use super::runconfig::{RunConfig, Task};
use super::schedule::materialize;
use super::trainer::{
    load_phase, run_phase, save_state, NanPolicy, PhaseSpec, PhaseSummary, StepInfo, TrainerState,
};

/// Builds the run's data by `data.source`: a synthetic world generated
/// in-process (written to `run.out_dir/world/`), or the dataset folder
/// `data.dir`. Fixes the model's vocab to the data's vocabulary size (the
/// word vocabulary's, or BERT's for folders); the returned config is the
/// effective one.
pub fn prepare(cfg: &RunConfig) -> Result<(RunConfig, NavData), CosmoError> {
    let d = &cfg.data;
    let data = match d.source.as_str() {
        "synthetic" => {
            let dir = cfg.run.out_dir.join("world");
            let want = d.synth.to_synth();
            check_world(&dir, &want)?;
            let world = synth::generate(&want);
            NavData::from_synth_task(&world, &dir, d.max_instr_len, cfg.run.task)?
        }
        "files" => {
            let dir = d.dir.as_ref().ok_or_else(|| CosmoError::Config {
                file: RUN_CONFIG.into(),
                key: "data.dir".into(),
                detail: "a dataset folder is required when data.source = \"files\"".into(),
            })?;
            NavData::from_files_task(
                dir,
                &FilesOptions {
                    max_len: d.max_instr_len,
                    vocab: d.vocab.clone(),
                    view_features: d.view_features.clone(),
                    feature_dim: d.feature_dim,
                    feature_cache: Some(d.feature_cache),
                    model_feat_dim: Some(cfg.model.feat_dim),
                    extra_splits: cfg.training_splits(),
                },
                cfg.run.task,
            )?
        }
        other => {
            return Err(CosmoError::Config {
                file: RUN_CONFIG.into(),
                key: "data.source".into(),
                detail: format!("expected \"synthetic\" or \"files\", got \"{other}\""),
            })
        }
    };
    data.check_eval_splits(&cfg.finetune.eval_splits)?;
    for (key, splits) in cfg.phase_splits() {
        data.train_pool(splits, key)?;
    }
    let mut eff = cfg.clone();
    eff.model.vocab = data.vocab.len();
    Ok((eff, data))
}

/// Refuses to write a synthetic world over the one a run folder already
/// holds when `dir/synth.json` records other generator settings: a run (and
/// `cosmo eval` of it) always uses the world it was trained on.
fn check_world(dir: &Path, want: &synth::SynthConfig) -> Result<(), CosmoError> {
    let file = dir.join("synth.json");
    if !file.exists() {
        return Ok(());
    }
    // vln's errors begin with the file's name.
    let have = synth::write::read_config(dir).map_err(|e| CosmoError::Load {
        file: e.to_string(),
        detail: "cannot tell which world the run folder holds (delete its world/ to regenerate it)"
            .into(),
    })?;
    let (have, want) = (
        synth::write::config_json(&have),
        synth::write::config_json(want),
    );
    let differ: Vec<(&String, &Value)> = have
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(k, v)| want.get(k.as_str()) != Some(*v))
        .collect();
    let Some((key, _)) = differ.first() else {
        return Ok(());
    };
    let list: Vec<String> = differ
        .iter()
        .map(|(k, v)| format!("{k} = {v} (config: {})", want[k.as_str()]))
        .collect();
    Err(CosmoError::Config {
        file: file.display().to_string(),
        key: (*key).clone(),
        detail: format!(
            "the run folder's world was generated with other [data.synth] settings: {}; \
             a run keeps the world it was trained on: use the config it was trained with, \
             or another run.out_dir",
            list.join(", ")
        ),
    })
}

/// How a command treats a run folder that already holds a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Existing {
    /// A new run: refused where one is; the text says which flags allow it.
    Refuse(&'static str),
    /// Continue the run from its checkpoints.
    Resume,
    /// Delete the old run (its files and `world/`) and start over.
    Replace,
}

/// Checkpoints of a run, by base name (see [`checkpoint::paths`]).
const CHECKPOINTS: [&str; 3] = ["pretrain_last", "last", "best"];

/// The files a run leaves in its folder (besides `world/`) that exist.
pub fn run_files(out: &Path) -> Vec<PathBuf> {
    let mut all: Vec<PathBuf> = [
        "config.toml",
        "log.jsonl",
        "loss.png",
        "validation.png",
        "val_unseen_predictions.json",
    ]
    .iter()
    .map(|f| out.join(f))
    .collect();
    all.retain(|p| p.exists());
    for base in CHECKPOINTS {
        all.extend(checkpoint::files(&out.join(base)));
    }
    all
}

fn names(files: &[PathBuf]) -> String {
    let n: Vec<String> = files
        .iter()
        .filter_map(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .collect();
    n.join(", ")
}

/// The phases a run (`pretrain_only`: `cosmo pretrain`) goes through, with
/// the base name of each one's checkpoint.
fn phases(cfg: &RunConfig, pretrain_only: bool) -> Vec<(&'static str, &'static str)> {
    let mut v = Vec::new();
    if cfg.pretrain.steps > 0 {
        v.push(("pretrain", "pretrain_last"));
    }
    if !pretrain_only {
        v.push(("finetune", "last"));
    }
    v
}

/// The checkpoints a resumed run loads that exist (manifests read and
/// checked); none is an error naming the folder.
fn resumable(
    cfg: &RunConfig,
    pretrain_only: bool,
) -> Result<Vec<(&'static str, PathBuf)>, CosmoError> {
    let out = &cfg.run.out_dir;
    let phases = phases(cfg, pretrain_only);
    let mut found = Vec::new();
    for (phase, name) in &phases {
        let base = out.join(name);
        if checkpoint::manifest_path(&base).exists() {
            checkpoint::read_manifest(&base)?;
            found.push((*phase, base));
        }
    }
    if found.is_empty() {
        let wanted: Vec<String> = phases.iter().map(|p| format!("{}.json", p.1)).collect();
        let files = run_files(out);
        let next = if files.is_empty() {
            "start the run without --resume".to_string()
        } else {
            format!(
                "it holds a run stopped before its first checkpoint ({}): pass --force to start it over",
                names(&files)
            )
        };
        return Err(CosmoError::Load {
            file: out.display().to_string(),
            detail: format!(
                "nothing to resume: no checkpoint ({}); {next}",
                wanted.join(" or ")
            ),
        });
    }
    Ok(found)
}

/// Every `key = value` of a TOML table, nested keys dotted:
/// `{ model = { hidden = 64 } }` gives ("model.hidden", 64).
pub(crate) fn dotted_entries(t: &toml::Table) -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(inner) => walk(&key, inner, out),
                v => out.push((key, v.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk("", t, &mut out);
    out
}

/// Refuses to resume with a config other than the one in the run's
/// `config.toml` (its folder, its devices and precision, and the
/// data-derived vocab size aside: a run may resume on another machine).
fn same_config(cfg: &RunConfig) -> Result<(), CosmoError> {
    let path = cfg.run.out_dir.join("config.toml");
    if !path.exists() {
        return Ok(());
    }
    let mut old = RunConfig::from_toml_file(&path)?;
    old.run.out_dir = cfg.run.out_dir.clone();
    old.run.device = cfg.run.device;
    old.run.devices = cfg.run.devices.clone();
    old.run.precision = cfg.run.precision;
    old.model.vocab = cfg.model.vocab;
    if old == *cfg {
        return Ok(());
    }
    let table = |c: &RunConfig| -> std::collections::BTreeMap<String, String> {
        dotted_entries(&toml::from_str(&c.to_toml()).unwrap_or_default())
            .into_iter()
            .map(|(k, v)| (k, v.to_string()))
            .collect()
    };
    let (was, now) = (table(&old), table(cfg));
    let none = String::from("(unset)");
    let keys: Vec<&String> = was
        .keys()
        .chain(now.keys().filter(|k| !was.contains_key(*k)))
        .filter(|k| was.get(*k) != now.get(*k))
        .collect();
    let list: Vec<String> = keys
        .iter()
        .map(|k| {
            let (a, b) = (was.get(*k).unwrap_or(&none), now.get(*k).unwrap_or(&none));
            format!("{k} (run: {a}, config: {b})")
        })
        .collect();
    Err(CosmoError::Config {
        file: path.display().to_string(),
        key: keys.first().map_or_else(String::new, |k| k.to_string()),
        detail: format!(
            "the run was started with another config: {}; resume with the config it was \
             started with, or pass --force to start over",
            list.join(", ")
        ),
    })
}

/// `cosmo pretrain` needs a pretraining phase.
fn needs_pretraining(cfg: &RunConfig) -> Result<(), CosmoError> {
    if cfg.pretrain.steps == 0 {
        return Err(CosmoError::Config {
            file: RUN_CONFIG.into(),
            key: "pretrain.steps".into(),
            detail: "expected at least 1 for `cosmo pretrain` (the demo presets set 0)".into(),
        });
    }
    Ok(())
}

/// Gets the folder of run `cfg` ready by `mode`, before anything is
/// written: a new run refuses a folder that holds one; a resumed run needs a
/// checkpoint to resume from (`pretrain_only`: pretraining's) and the
/// config it was started with; a replaced run's files and world are deleted.
pub fn claim_run_folder(
    cfg: &RunConfig,
    mode: Existing,
    pretrain_only: bool,
) -> Result<(), CosmoError> {
    if pretrain_only {
        needs_pretraining(cfg)?;
    }
    let out = &cfg.run.out_dir;
    match mode {
        Existing::Refuse(flags) => {
            let files = run_files(out);
            if !files.is_empty() {
                return Err(CosmoError::Load {
                    file: out.display().to_string(),
                    detail: format!("holds a run ({}); {flags}", names(&files)),
                });
            }
            Ok(())
        }
        Existing::Resume => {
            resumable(cfg, pretrain_only)?;
            same_config(cfg)
        }
        Existing::Replace => {
            let err = |p: &Path, e: std::io::Error| CosmoError::Load {
                file: p.display().to_string(),
                detail: format!("cannot delete (--force): {e}"),
            };
            for f in run_files(out) {
                std::fs::remove_file(&f).map_err(|e| err(&f, e))?;
            }
            let world = out.join("world");
            if world.exists() {
                std::fs::remove_dir_all(&world).map_err(|e| err(&world, e))?;
            }
            Ok(())
        }
    }
}

/// Loads every checkpoint a resumed run will load, as it will load them,
/// so that a damaged or foreign one is refused before anything in the run
/// folder is written; a folder without any is an error (nothing to resume).
fn check_resume(cfg: &RunConfig, data: &NavData, pretrain_only: bool) -> Result<(), CosmoError> {
    // On the CPU whatever run.device is: files are device-neutral.
    let device = crate::device::cpu().autodiff();
    for (phase, base) in resumable(cfg, pretrain_only)? {
        if phase == "pretrain" {
            let m = pretrain_model(cfg, data, &device);
            load_phase(&base, phase, &cfg.model, &cfg.pretrain.optim, m)?;
        } else {
            let m = nav_model(cfg, &device);
            load_phase(&base, phase, &cfg.model, &cfg.finetune.optim, m)?;
        }
    }
    Ok(())
}

pub struct RunOptions {
    pub resume: bool,
    pub quiet: bool,
    /// Skip writing checkpoints (quick demo runs).
    pub no_checkpoints: bool,
    /// Stop fine-tuning after this many steps, as if killed (see [`PhaseSpec::stop_after`]).
    pub stop_after: Option<u64>,
    /// What a step with a NaN or infinite loss does (see [`NanPolicy`]).
    pub nan_policy: NanPolicy,
}

impl RunOptions {
    /// A quiet run from scratch that writes no checkpoints (timings, tests).
    pub fn scratch() -> Self {
        RunOptions {
            resume: false,
            quiet: true,
            no_checkpoints: true,
            stop_after: None,
            nan_policy: NanPolicy::Stop,
        }
    }
}

pub struct RunOutcome {
    pub model: NavModel,
    pub pretrain: Option<PhaseSummary>,
    pub finetune: PhaseSummary,
    /// Final validation results per split (of the model returned).
    pub evals: Vec<EvalResult>,
    pub log_path: PathBuf,
}

/// A fresh model, initialised on the CPU from `seed` (so that a seed gives
/// the same weights on every device) and then moved to the training
/// `device`, its parameters tracked there.
fn fresh<M: burn::module::Module>(
    seed: u64,
    device: &Device,
    init: impl FnOnce(&Device) -> M,
) -> M {
    let cpu = crate::device::cpu().autodiff();
    let m = {
        // Parameters are drawn lazily: materialised under the lock too.
        let _rng = burn_rng_lock();
        cpu.seed(seed);
        let m = init(&cpu);
        materialize(&m);
        m
    };
    if crate::device::is_cpu(device) {
        return m;
    }
    // Dropout draws from the device's own generator.
    device.seed(seed);
    m.fork(device)
}

/// A fresh pretraining model (navigation model and heads) of the run. Its
/// navigation model is the one the run would fine-tune without pretraining,
/// so that pretraining or not is compared from the same weights, seed for
/// seed; the heads are drawn from a seed of their own.
fn pretrain_model(cfg: &RunConfig, data: &NavData, device: &Device) -> PretrainModel {
    let nav = nav_model(cfg, device);
    let heads_seed = Rng::stream(cfg.run.seed, purpose::INIT, 0).next_u64();
    fresh(heads_seed, device, |d| {
        PretrainModel::new(
            nav,
            cfg.model.hidden,
            cfg.model.vocab,
            if cfg.pretrain.mrc > 0.0 {
                data.logit_dim()
            } else {
                0
            },
            d,
        )
    })
}

/// A fresh navigation model of the run (pretraining's or, without it,
/// fine-tuning's).
fn nav_model(cfg: &RunConfig, device: &Device) -> NavModel {
    let seed = Rng::stream(cfg.run.seed, purpose::INIT, 1).next_u64();
    fresh(seed, device, |d| cfg.model.init(d))
}

/// The devices, tracking gradients (training's).
fn autodiff(devices: Vec<Device>) -> Vec<Device> {
    devices.into_iter().map(|d| d.autodiff()).collect()
}

/// Step `step`'s rows of the training split, in the run's data order (the
/// shards of a data-parallel step each read it).
fn batch_of(order: &Mutex<DataOrder>, step: u64, size: usize) -> Vec<usize> {
    order
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .batch(step, size)
}

/// Pretraining; returns the navigation model (heads dropped).
pub fn pretrain(
    cfg: &RunConfig,
    data: &NavData,
    opts: &RunOptions,
    log: &mut JsonlLog,
) -> Result<(NavModel, PhaseSummary), CosmoError> {
    let p = &cfg.pretrain;
    check_tasks(p, RUN_CONFIG, data.logit_dim())?;
    if p.og > 0.0 && data.task != Task::Reverie {
        return Err(CosmoError::Config {
            file: RUN_CONFIG.into(),
            key: "pretrain.og".into(),
            detail: "the OG task needs REVERIE data (run.task = \"reverie\")".into(),
        });
    }
    let devices = autodiff(cfg.run.open_devices()?);
    let model = pretrain_model(cfg, data, &devices[0]);
    let train = data.train_pool(&p.splits, "pretrain.splits")?;
    let order = Mutex::new(DataOrder::new(cfg.run.seed, train.len()));
    let spec = PhaseSpec {
        run: &cfg.run.name,
        phase: "pretrain",
        steps: p.steps,
        optim: &p.optim,
        seed: cfg.run.seed,
        log_every: p.log_every,
        checkpoint_every: p.checkpoint_every,
        eval_every: 0,
        checkpoint: (!opts.no_checkpoints).then(|| cfg.run.out_dir.join("pretrain_last")),
        model_config: &cfg.model,
        quiet: opts.quiet,
        stop_after: None,
        nan_policy: opts.nan_policy,
        devices: &devices,
        precision: cfg.run.precision,
    };
    let vocab = cfg.model.vocab;
    let max_actions = cfg.finetune.max_actions;
    let (model, _, summary) = run_phase(
        &spec,
        model,
        opts.resume,
        log,
        |m: &PretrainModel, step, shard, rng| {
            let rows = shard.take(batch_of(&order, step, p.batch));
            let owned: Vec<NavItem> = rows.into_iter().map(|i| along_path(train[i])).collect();
            let device = shard.device;
            let items: Vec<&NavItem> = owned.iter().collect();
            let task = draw_task(p, &mut Rng::stream(cfg.run.seed, purpose::TASK, step));
            let mut info = StepInfo {
                samples: items.len(),
                fields: Map::new(),
            };
            info.fields.insert("task".into(), json!(task.name()));
            let loss = match task {
                PretrainTask::Mlm => mlm_loss(m, &items, vocab, data.specials, rng, device),
                PretrainTask::Sap => {
                    let (l, acc) = sap_loss(m, data, &items, max_actions, p.detours, rng, device)?;
                    info.fields.insert("sap_acc".into(), json!(acc));
                    l
                }
                PretrainTask::Og => {
                    let (l, acc) = og_loss(m, data, &items, max_actions, rng, device)?;
                    info.fields.insert("og_acc".into(), json!(acc));
                    l
                }
                PretrainTask::Mrc => {
                    let head = m.mrc.as_ref().expect("the MRC head exists when mrc > 0");
                    let (l, acc) = mrc_loss(&m.nav, head, data, &items, rng, device)?;
                    info.fields.insert("mrc_acc".into(), json!(acc));
                    l
                }
            };
            Ok((loss, info))
        },
        |_, _, _, _| Ok(Map::new()),
    )?;
    Ok((model.nav, summary))
}

fn eval_fields(r: &EvalResult) -> Value {
    match &r.reverie {
        Some(m) => {
            json!({"sr": m.sr, "spl": m.spl, "osr": m.osr, "rgs": m.rgs, "rgspl": m.rgspl, "ne": r.means.ne, "tl": m.tl, "episodes": r.episodes, "episodes_per_s": r.episodes_per_s()})
        }
        None => {
            json!({"sr": r.means.sr, "spl": r.means.spl, "osr": r.means.osr, "ne": r.means.ne, "tl": r.means.tl, "episodes": r.episodes, "episodes_per_s": r.episodes_per_s()})
        }
    }
}

/// DAgger fine-tuning from `init` (or a fresh model).
pub fn finetune(
    cfg: &RunConfig,
    data: &NavData,
    init: Option<NavModel>,
    opts: &RunOptions,
    log: &mut JsonlLog,
) -> Result<(NavModel, PhaseSummary, Vec<EvalResult>), CosmoError> {
    let f = &cfg.finetune;
    let opened = cfg.run.open_devices()?;
    let eval_device = opened[0].clone();
    let devices = autodiff(opened);
    let model = match init {
        Some(m) if f.from_pretrain.len() == PARTS.len() => m,
        // The parts not carried start as they would without pretraining.
        Some(m) => m.with_parts_of(nav_model(cfg, &devices[0]), &f.from_pretrain),
        None => nav_model(cfg, &devices[0]),
    };
    let train = data.train_pool(&f.splits, "finetune.splits")?;
    let order = Mutex::new(DataOrder::new(cfg.run.seed ^ 0xF1, train.len()));
    let best_base = cfg.run.out_dir.join("best");
    let reverie = data.task == Task::Reverie;
    let endpoint_seed = cfg.run.seed ^ 0xF1;
    let spec = PhaseSpec {
        run: &cfg.run.name,
        phase: "finetune",
        steps: f.steps,
        optim: &f.optim,
        seed: cfg.run.seed ^ 0xF1,
        log_every: f.log_every,
        checkpoint_every: f.checkpoint_every,
        eval_every: f.eval_every,
        checkpoint: (!opts.no_checkpoints).then(|| cfg.run.out_dir.join("last")),
        model_config: &cfg.model,
        quiet: opts.quiet,
        stop_after: opts.stop_after,
        nan_policy: opts.nan_policy,
        devices: &devices,
        precision: cfg.run.precision,
    };
    let mut last_evals: Vec<EvalResult> = Vec::new();
    let (model, _, summary) = run_phase(
        &spec,
        model,
        opts.resume,
        log,
        |m: &NavModel, step, shard, rng| {
            let picked: Vec<&NavItem> = batch_of(&order, step, f.batch)
                .into_iter()
                .map(|i| train[i])
                .collect();
            // REVERIE: a fresh endpoint per draw, drawn for the whole batch
            // (so the same on any number of devices); R2R items pass unchanged.
            let owned = shard.take(finetune_draw(data, &picked, endpoint_seed, step));
            let items: Vec<&NavItem> = owned.iter().collect();
            let device = shard.device;
            let og = if reverie && m.og_head.is_some() && f.og_weight > 0.0 {
                OgLoss::AtGoals
            } else {
                OgLoss::Off
            };
            // A rollout whose loss weight is zero would only cost time.
            let mut loss = Tensor::<1>::zeros([1], device);
            let mut info = StepInfo {
                samples: 0,
                fields: Map::new(),
            };
            let (mut og_targets, mut og_correct) = (0, 0);
            for (feedback, weight, prefix) in [
                (Feedback::Teacher, f.teacher_weight, "tf"),
                (Feedback::Sample, f.sample_weight, "sample"),
            ] {
                if weight <= 0.0 {
                    continue;
                }
                let r = rollout_og(m, data, &items, feedback, f.max_actions, og, rng, device)?;
                if let Some(l) = r.loss {
                    loss = loss + l * weight;
                }
                // DUET weights each rollout's OG loss as its navigation loss.
                if let Some(l) = r.og_loss {
                    loss = loss + l * (weight * f.og_weight);
                }
                info.samples += items.len();
                let per_decision = |n: f64| json!(n / r.decisions.max(1) as f64);
                // How sure the policy is, and how far its own rollouts leave
                // the expert: what DAgger's labels can correct.
                for (key, value) in [
                    ("acc", per_decision(r.agree as f64)),
                    ("entropy", per_decision(r.entropy)),
                    ("off_expert", per_decision(r.off_expert as f64)),
                ] {
                    info.fields.insert(format!("{prefix}_{key}"), value);
                }
                og_targets += r.og_targets;
                og_correct += r.og_correct;
            }
            if og != OgLoss::Off {
                info.fields.insert(
                    "og_acc".into(),
                    json!(og_correct as f64 / og_targets.max(1) as f64),
                );
                info.fields.insert("og_targets".into(), json!(og_targets));
            }
            Ok((loss, info))
        },
        |m: &NavModel, step, extra: &mut Value, progress| {
            let valid = m.valid();
            let mut fields = Map::new();
            let mut results = Vec::new();
            for split in &f.eval_splits {
                let r = evaluate(
                    &valid,
                    data,
                    split,
                    32,
                    f.eval_limit,
                    f.max_actions,
                    &eval_device,
                )?;
                if r.reverie.is_some() {
                    progress.println(&format!("  step {step} {}", r.summary()));
                } else {
                    progress.println(&format!(
                        "  step {step} {split}: SR {:.1} SPL {:.1} OSR {:.1} NE {:.2} ({:.1} episodes/s)",
                        r.means.sr,
                        r.means.spl,
                        r.means.osr,
                        r.means.ne,
                        r.episodes_per_s()
                    ));
                }
                fields.insert(split.clone(), eval_fields(&r));
                results.push(r);
            }
            if let Some(first) = results.first() {
                let best = extra
                    .get("best_score")
                    .and_then(Value::as_f64)
                    .unwrap_or(f64::NEG_INFINITY);
                if first.score() > best {
                    *extra = json!({"best_score": first.score(), "best_step": step, "split": first.split});
                    if !opts.no_checkpoints {
                        let st = TrainerState {
                            phase: "finetune".into(),
                            step,
                            extra: extra.clone(),
                            loss_scale: None,
                        };
                        save_state(&best_base, m, &cfg.model, None, &st)?;
                    }
                }
            }
            last_evals = results;
            Ok(fields)
        },
    )?;
    Ok((model, summary, last_evals))
}

/// Pretraining (when `pretrain.steps > 0`) then fine-tuning. A resumed run
/// first loads the checkpoints it resumes from (an error when there are
/// none or one is damaged), so that nothing is written before they are
/// known good; a new run replaces the folder's config and log (see
/// [`claim_run_folder`] for what the command line allows).
pub fn train(cfg: &RunConfig, data: &NavData, opts: &RunOptions) -> Result<RunOutcome, CosmoError> {
    let out = &cfg.run.out_dir;
    let resume = opts.resume && !opts.no_checkpoints;
    if resume {
        check_resume(cfg, data, false)?;
    }
    std::fs::create_dir_all(out).map_err(|e| CosmoError::Load {
        file: out.display().to_string(),
        detail: e.to_string(),
    })?;
    remove_stale_temps(out)?;
    atomic_write(&out.join("config.toml"), cfg.to_toml().as_bytes())?;
    let log_path = out.join("log.jsonl");
    let mut log = if opts.no_checkpoints {
        JsonlLog::open(&log_path, Some(("", 0)))?
    } else if resume {
        resume_log(&log_path, out)?
    } else {
        atomic_write(&log_path, b"")?;
        JsonlLog::open(&log_path, None)?
    };
    let (init, pre) = if cfg.pretrain.steps > 0 {
        let (m, s) = pretrain(cfg, data, opts, &mut log)?;
        (Some(m), Some(s))
    } else {
        (None, None)
    };
    let (model, ft, evals) = finetune(cfg, data, init, opts, &mut log)?;
    Ok(RunOutcome {
        model,
        pretrain: pre,
        finetune: ft,
        evals,
        log_path,
    })
}

/// Clears the temp files a killed run left in its folder.
fn remove_stale_temps(out: &Path) -> Result<(), CosmoError> {
    let removed = vln::atomic::remove_stale_temps(out).map_err(|e| CosmoError::Load {
        file: out.display().to_string(),
        detail: e.to_string(),
    })?;
    if !removed.is_empty() {
        super::log::note(&format!(
            "{}: removed {} temp file(s) a killed run left behind",
            out.display(),
            removed.len()
        ));
    }
    Ok(())
}

/// Opens the log of a resumed run, dropping records past each phase's checkpoint.
fn resume_log(path: &Path, out: &Path) -> Result<JsonlLog, CosmoError> {
    let step_of = |name: &str| -> u64 {
        super::checkpoint::read_manifest(&out.join(name))
            .ok()
            .and_then(|m| serde_json::from_value::<TrainerState>(m.state).ok())
            .map_or(0, |s| s.step)
    };
    JsonlLog::open(path, Some(("pretrain", step_of("pretrain_last"))))?;
    JsonlLog::open(path, Some(("finetune", step_of("last"))))
}

/// Pretraining alone (`cosmo pretrain`): writes `pretrain_last.*` and the
/// log; resumed, it first loads `pretrain_last` as [`train`] does.
pub fn pretrain_run(
    cfg: &RunConfig,
    data: &NavData,
    opts: &RunOptions,
) -> Result<(NavModel, PhaseSummary, PathBuf), CosmoError> {
    needs_pretraining(cfg)?;
    if opts.resume {
        check_resume(cfg, data, true)?;
    }
    let out = &cfg.run.out_dir;
    remove_stale_temps(out)?;
    atomic_write(&out.join("config.toml"), cfg.to_toml().as_bytes())?;
    let log_path = out.join("log.jsonl");
    let mut log = if opts.resume {
        resume_log(&log_path, out)?
    } else {
        atomic_write(&log_path, b"")?;
        JsonlLog::open(&log_path, None)?
    };
    let (m, s) = pretrain(cfg, data, opts, &mut log)?;
    Ok((m, s, log_path))
}

/// Loads a fine-tuning (or pretraining) checkpoint and evaluates it
/// greedily on `split`.
pub fn eval_checkpoint(
    cfg: &RunConfig,
    data: &NavData,
    checkpoint: &Path,
    split: &str,
) -> Result<EvalResult, CosmoError> {
    let device = cfg.run.open_device()?;
    let model = super::checkpoint::load_nav(checkpoint, Some(&cfg.model), &device)?;
    let _autocast = crate::precision::scope(cfg.run.precision);
    evaluate(
        &model,
        data,
        split,
        32,
        0,
        cfg.finetune.max_actions,
        &device,
    )
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicBool, Ordering};

    use burn::module::{ModuleVisitor, Param};

    use super::*;
    use crate::config::NavModelConfig;

    /// Every float parameter's values, in the module's order.
    fn values<M: Module>(m: &M) -> Vec<Vec<f32>> {
        struct V(Vec<Vec<f32>>);
        impl ModuleVisitor for V {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.0
                    .push(p.val().into_data().try_to_vec::<f32>().unwrap());
            }
        }
        let mut v = V(Vec::new());
        m.visit(&mut v);
        v.0
    }

    /// Loading a checkpoint draws from burn's generator too (initialising
    /// the model it fills). Beside a seeded initialisation in another
    /// thread (runs training side by side: the demo, an experiment's cells,
    /// the test suite) those draws must not change the seeded weights.
    #[test]
    fn a_checkpoint_loaded_beside_a_seeded_initialisation_leaves_it_alone() {
        let dir = std::env::temp_dir().join(format!("cosmo_fresh_{}", std::process::id()));
        let base = dir.join("ck");
        let cfg = NavModelConfig::tiny();
        let cpu = crate::device::cpu();
        checkpoint::save(&base, &cfg.init(&cpu), &cfg, None, json!({})).unwrap();
        let weights = || values(&fresh(7, &cpu, |d| cfg.init(d)));
        let alone = weights();
        let done = AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                while !done.load(Ordering::Relaxed) {
                    checkpoint::load_nav(&base, Some(&cfg), &cpu).unwrap();
                }
            });
            for i in 0..30 {
                let same = weights() == alone;
                if !same {
                    done.store(true, Ordering::Relaxed);
                }
                assert!(same, "draw {i} changed by the load beside it");
            }
            done.store(true, Ordering::Relaxed);
        });
        std::fs::remove_dir_all(&dir).ok();
    }
}
