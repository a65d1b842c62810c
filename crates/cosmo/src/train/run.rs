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

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::*;
use serde_json::{json, Map, Value};

use vln::synth;

use crate::error::{CosmoError, RUN_CONFIG};
use crate::model::NavModel;

use super::checkpoint::atomic_write;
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
use super::trainer::{run_phase, save_state, PhaseSpec, PhaseSummary, StepInfo, TrainerState};

/// Builds the run's data by `data.source`: a synthetic world generated
/// in-process (written to `run.out_dir/world/`), or the dataset folder
/// `data.dir`. Fixes the model's vocab to the data's vocabulary size (the
/// word vocabulary's, or BERT's for folders); the returned config is the
/// effective one.
pub fn prepare(cfg: &RunConfig) -> Result<(RunConfig, NavData), CosmoError> {
    let d = &cfg.data;
    let data = match d.source.as_str() {
        "synthetic" => {
            let world = synth::generate(&d.synth.to_synth());
            NavData::from_synth_task(
                &world,
                &cfg.run.out_dir.join("world"),
                d.max_instr_len,
                cfg.run.task,
            )?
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
    let mut eff = cfg.clone();
    eff.model.vocab = data.vocab.len();
    Ok((eff, data))
}

pub struct RunOptions {
    pub resume: bool,
    pub quiet: bool,
    /// Skip writing checkpoints (quick demo runs).
    pub no_checkpoints: bool,
    /// Stop fine-tuning after this many steps, as if killed (see [`PhaseSpec::stop_after`]).
    pub stop_after: Option<u64>,
}

impl RunOptions {
    /// A quiet run from scratch that writes no checkpoints (timings, tests).
    pub fn scratch() -> Self {
        RunOptions {
            resume: false,
            quiet: true,
            no_checkpoints: true,
            stop_after: None,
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

fn train_device() -> Device {
    Device::default().autodiff()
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
    let device = train_device();
    let model = {
        let _rng = burn_rng_lock();
        device.seed(Rng::stream(cfg.run.seed, purpose::INIT, 0).next_u64());
        let m = PretrainModel::new(
            cfg.model.init(&device),
            cfg.model.hidden,
            cfg.model.vocab,
            if p.mrc > 0.0 { data.logit_dim() } else { 0 },
            &device,
        );
        materialize(&m);
        m
    };
    let train = data.split("train")?;
    let mut order = DataOrder::new(cfg.run.seed, train.len());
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
    };
    let vocab = cfg.model.vocab;
    let max_actions = cfg.finetune.max_actions;
    let (model, _, summary) = run_phase(
        &spec,
        model,
        opts.resume,
        log,
        |m: &PretrainModel, step, rng| {
            let owned: Vec<NavItem> = order
                .batch(step, p.batch)
                .into_iter()
                .map(|i| along_path(&train[i]))
                .collect();
            let items: Vec<&NavItem> = owned.iter().collect();
            let task = draw_task(p, &mut Rng::stream(cfg.run.seed, purpose::TASK, step));
            let mut info = StepInfo {
                samples: items.len(),
                fields: Map::new(),
            };
            info.fields.insert("task".into(), json!(task.name()));
            let loss = match task {
                PretrainTask::Mlm => mlm_loss(m, &items, vocab, data.specials, rng, &device),
                PretrainTask::Sap => {
                    let (l, acc) = sap_loss(m, data, &items, max_actions, rng, &device)?;
                    info.fields.insert("sap_acc".into(), json!(acc));
                    l
                }
                PretrainTask::Og => {
                    let (l, acc) = og_loss(m, data, &items, max_actions, rng, &device)?;
                    info.fields.insert("og_acc".into(), json!(acc));
                    l
                }
                PretrainTask::Mrc => {
                    let head = m.mrc.as_ref().expect("the MRC head exists when mrc > 0");
                    let (l, acc) = mrc_loss(&m.nav, head, data, &items, rng, &device)?;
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
    let device = train_device();
    let eval_device = Device::default();
    let model = match init {
        Some(m) => m,
        None => {
            let _rng = burn_rng_lock();
            device.seed(Rng::stream(cfg.run.seed, purpose::INIT, 1).next_u64());
            let m = cfg.model.init(&device);
            materialize(&m);
            m
        }
    };
    let train = data.split("train")?;
    let mut order = DataOrder::new(cfg.run.seed ^ 0xF1, train.len());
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
    };
    let mut last_evals: Vec<EvalResult> = Vec::new();
    let (model, _, summary) = run_phase(
        &spec,
        model,
        opts.resume,
        log,
        |m: &NavModel, step, rng| {
            let picked: Vec<&NavItem> = order
                .batch(step, f.batch)
                .into_iter()
                .map(|i| &train[i])
                .collect();
            // REVERIE: a fresh endpoint per draw; R2R items pass unchanged.
            let owned = finetune_draw(data, &picked, endpoint_seed, step);
            let items: Vec<&NavItem> = owned.iter().collect();
            let og = if reverie && m.og_head.is_some() && f.og_weight > 0.0 {
                OgLoss::AtGoals
            } else {
                OgLoss::Off
            };
            // A rollout whose loss weight is zero would only cost time.
            let mut loss = Tensor::<1>::zeros([1], &device);
            let mut info = StepInfo {
                samples: 0,
                fields: Map::new(),
            };
            let (mut og_targets, mut og_correct) = (0, 0);
            for (feedback, weight, acc_key) in [
                (Feedback::Teacher, f.teacher_weight, "tf_acc"),
                (Feedback::Sample, f.sample_weight, "sample_acc"),
            ] {
                if weight <= 0.0 {
                    continue;
                }
                let r = rollout_og(m, data, &items, feedback, f.max_actions, og, rng, &device)?;
                if let Some(l) = r.loss {
                    loss = loss + l * weight;
                }
                // DUET weights each rollout's OG loss as its navigation loss.
                if let Some(l) = r.og_loss {
                    loss = loss + l * (weight * f.og_weight);
                }
                info.samples += items.len();
                info.fields.insert(
                    acc_key.into(),
                    json!(r.agree as f64 / r.decisions.max(1) as f64),
                );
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

/// Pretraining (when `pretrain.steps > 0`) then fine-tuning.
pub fn train(cfg: &RunConfig, data: &NavData, opts: &RunOptions) -> Result<RunOutcome, CosmoError> {
    let out = &cfg.run.out_dir;
    std::fs::create_dir_all(out).map_err(|e| CosmoError::Load {
        file: out.display().to_string(),
        detail: e.to_string(),
    })?;
    atomic_write(&out.join("config.toml"), cfg.to_toml().as_bytes())?;
    let log_path = out.join("log.jsonl");
    let mut log = if opts.no_checkpoints {
        JsonlLog::open(&log_path, Some(("", 0)))?
    } else if opts.resume {
        resume_log(&log_path, out)?
    } else {
        JsonlLog::open(&log_path, Some(("", 0))).and_then(|_| {
            atomic_write(&log_path, b"")?;
            JsonlLog::open(&log_path, None)
        })?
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

/// Pretraining alone (`cosmo pretrain`): writes `pretrain_last.*` and the log.
pub fn pretrain_run(
    cfg: &RunConfig,
    data: &NavData,
    opts: &RunOptions,
) -> Result<(NavModel, PhaseSummary, PathBuf), CosmoError> {
    if cfg.pretrain.steps == 0 {
        return Err(CosmoError::Config {
            file: RUN_CONFIG.into(),
            key: "pretrain.steps".into(),
            detail: "expected at least 1 for `cosmo pretrain` (the demo presets set 0)".into(),
        });
    }
    let out = &cfg.run.out_dir;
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
    let device = Device::default();
    let model = super::checkpoint::load_nav(checkpoint, Some(&cfg.model), &device)?;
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
