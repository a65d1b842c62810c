//! The optimisation loop shared by pretraining and fine-tuning: per step a
//! loss from the phase's closure, backward, global-norm clipping, AdamW
//! with warmup + linear decay; JSONL records and a progress bar; periodic
//! evaluation; checkpoints that resume exactly (the data order and every
//! random draw are functions of the step, see [`super::rng`]); the
//! precision scope of the forward passes and f16's loss scale
//! ([`super::mixed`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::prelude::*;
use burn::store::ModuleSnapshot;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use crate::config::NavModelConfig;
use crate::error::CosmoError;
use crate::precision::{self, Precision};

use super::checkpoint;
use super::log::{JsonlLog, Progress};
use super::mixed::{LossScale, StepPrecision, MAX_OVERFLOWS_IN_A_ROW};
use super::parallel::{step_on, Shard, StepOutput};
use super::rng::Rng;
use super::runconfig::OptimSection;
use super::schedule::{adamw, clip_global_norm, lr_at};

pub struct PhaseSpec<'a> {
    /// The run's name: labels the progress bar (runs may train side by side).
    pub run: &'a str,
    pub phase: &'static str,
    pub steps: u64,
    pub optim: &'a OptimSection,
    pub seed: u64,
    pub log_every: u64,
    pub checkpoint_every: u64,
    pub eval_every: u64,
    /// Where `last` checkpoints of this phase go (None: never saved).
    pub checkpoint: Option<PathBuf>,
    pub model_config: &'a NavModelConfig,
    pub quiet: bool,
    /// Stop once this many steps are done, as if killed right after the
    /// checkpoint (tests of exact resume; time-boxed runs).
    pub stop_after: Option<u64>,
    pub nan_policy: NanPolicy,
    /// Where steps compute: the model's device, then any more for
    /// data-parallel steps (at least one).
    pub devices: &'a [Device],
    /// The precision scope of the steps' forward passes and of evaluation.
    pub precision: Precision,
}

/// What a step whose loss or gradient norm is NaN or infinite does. Either
/// way its update is never applied, so no checkpoint holds its weights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NanPolicy {
    /// End the run with an error; the last checkpoint stays the last good one.
    #[default]
    Stop,
    /// Drop the step's update, log it as skipped and go on (stopping after
    /// [`MAX_SKIPS_IN_A_ROW`] such steps in a row: the run has diverged).
    Skip,
}

pub const MAX_SKIPS_IN_A_ROW: u64 = 10;

/// What a step's closure reports besides its loss.
#[derive(Default)]
pub struct StepInfo {
    /// Episodes (or instructions) the step consumed.
    pub samples: usize,
    pub fields: Map<String, Value>,
}

/// Trainer state stored in each checkpoint's manifest.
#[derive(Serialize, Deserialize, Clone, Debug, Default)]
#[serde(deny_unknown_fields)]
pub struct TrainerState {
    pub phase: String,
    /// Steps done.
    pub step: u64,
    /// The phase's own state (e.g. the best validation score so far).
    pub extra: Value,
    /// f16's loss scale (absent at other precisions, and in checkpoints
    /// written before mixed precision).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss_scale: Option<LossScale>,
}

pub struct PhaseSummary {
    pub steps: u64,
    pub seconds: f64,
    pub samples: usize,
    pub losses: Vec<(u64, f64)>,
    pub resumed_from: Option<u64>,
}

impl PhaseSummary {
    pub fn samples_per_s(&self) -> f64 {
        self.samples as f64 / self.seconds.max(1e-9)
    }
}

/// Runs (or resumes) one phase. `step_fn(model, step, shard, rng)` returns
/// the loss of 0-based step `step` over its shard's share of the batch, on
/// the shard's device (the whole batch on the model's device unless
/// `spec.devices` names more, see [`super::parallel`]);
/// `eval_fn(model, steps_done, extra)` runs every `eval_every` steps and at
/// the end, and may record state in `extra`.
pub fn run_phase<M, S, E>(
    spec: &PhaseSpec<'_>,
    mut model: M,
    resume: bool,
    log: &mut JsonlLog,
    step_fn: S,
    mut eval_fn: E,
) -> Result<(M, TrainerState, PhaseSummary), CosmoError>
where
    M: Module + ModuleSnapshot + Clone,
    S: Fn(&M, u64, &Shard<'_>, &mut Rng) -> Result<(Tensor<1>, StepInfo), CosmoError> + Sync,
    E: FnMut(&M, u64, &mut Value, &Progress) -> Result<Map<String, Value>, CosmoError>,
{
    let _autocast = precision::scope(spec.precision);
    let mut optim = adamw(spec.optim);
    let mut state = TrainerState {
        phase: spec.phase.into(),
        step: 0,
        extra: Value::Null,
        loss_scale: None,
    };
    let mut resumed_from = None;
    if let (true, Some(base)) = (resume, &spec.checkpoint) {
        if checkpoint::manifest_path(base).exists() {
            let (m, o, st) = load_phase(base, spec.phase, spec.model_config, spec.optim, model)?;
            (model, optim) = (m, o);
            resumed_from = Some(st.step);
            state = st;
        }
    }
    // A run resumed at another precision starts or drops the loss scale.
    state.loss_scale =
        LossScale::for_precision(spec.precision).map(|fresh| state.loss_scale.unwrap_or(fresh));
    let dropout = spec.model_config.dropout > 0.0;
    let start = state.step;
    let label = format!("{} {}", spec.run, spec.phase);
    let mut progress = Progress::new(&label, start, spec.steps, spec.quiet);
    if let Some(s) = resumed_from {
        progress.println(&format!("{label}: resumed at step {s}"));
    }
    let started = Instant::now();
    let mut samples = 0usize;
    let mut losses = Vec::new();
    let mut window = (0.0f64, 0u64);
    let mut skips_in_a_row = 0u64;
    let mut overflows_in_a_row = 0u64;
    for step in start..spec.steps {
        let at = StepPrecision {
            precision: spec.precision,
            loss_scale: state.loss_scale.map_or(1.0, |s| s.scale),
        };
        let StepOutput {
            loss: loss_v,
            mut grads,
            info,
        } = step_on(&model, step, spec.seed, spec.devices, dropout, at, &step_fn)?;
        let grad_norm = clip_global_norm(&model, &mut grads, spec.optim.grad_clip, at.loss_scale);
        let lr = lr_at(spec.optim, step, spec.steps);
        state.step = step + 1;
        let overflow = loss_v.is_finite() && !grad_norm.is_finite();
        if let (true, Some(scale)) = (overflow, state.loss_scale.as_mut()) {
            // The scaled gradients left f16's range: skip the update, halve
            // the scale (a scaler's everyday work, so no message).
            let rec = json!({"phase": spec.phase, "step": step + 1, "lr": lr, "overflow": true, "loss_scale": scale.scale});
            log.write(&rec)?;
            scale.update(false);
            overflows_in_a_row += 1;
            if overflows_in_a_row >= MAX_OVERFLOWS_IN_A_ROW {
                let what = format!(
                    "the f16 gradients overflowed {overflows_in_a_row} steps in a row (loss scale \
                     down to {})",
                    scale.scale
                );
                let why = "the run stopped (run.precision = \"bf16\" or \"f32\" has f32's range)";
                return Err(diverged(spec, step + 1, &what, why, log));
            }
        } else if let Some(what) = non_finite(loss_v, grad_norm) {
            skips_in_a_row += 1;
            let stop = spec.nan_policy == NanPolicy::Stop || skips_in_a_row >= MAX_SKIPS_IN_A_ROW;
            let verdict = if stop { "stopped" } else { "skipped" };
            log.write(&json!({"phase": spec.phase, "step": step + 1, "lr": lr, verdict: what}))?;
            if stop {
                let why = if spec.nan_policy == NanPolicy::Skip {
                    format!("{skips_in_a_row} steps in a row were not finite (--nan-policy skip gives up after {MAX_SKIPS_IN_A_ROW})")
                } else {
                    "the run stopped (--nan-policy skip would drop such a step's update and go on)"
                        .to_string()
                };
                return Err(diverged(spec, step + 1, &what, &why, log));
            }
            progress.println(&format!(
                "{label}: step {}: {what}; update skipped",
                step + 1
            ));
        } else {
            skips_in_a_row = 0;
            overflows_in_a_row = 0;
            model = optim.step(lr, model, grads);
            samples += info.samples;
            losses.push((step + 1, loss_v));
            window = (window.0 + loss_v, window.1 + 1);
            let mut rec = json!({"phase": spec.phase, "step": step + 1, "loss": loss_v, "lr": lr, "grad_norm": grad_norm});
            if let Some(scale) = state.loss_scale.as_mut() {
                rec["loss_scale"] = json!(scale.scale);
                scale.update(true);
            }
            rec.as_object_mut().unwrap().extend(info.fields);
            if spec.log_every > 0 && (step + 1) % spec.log_every == 0 {
                log.write(&rec)?;
            }
            progress.update(
                step + 1,
                &format!("loss {:.4} lr {lr:.2e}", window.0 / window.1 as f64),
            );
            if window.1 >= 20 {
                window = (0.0, 0);
            }
        }
        let last = step + 1 == spec.steps;
        if spec.eval_every > 0 && (step + 1) % spec.eval_every == 0 || last {
            let fields = eval_fn(&model, step + 1, &mut state.extra, &progress)?;
            if !fields.is_empty() {
                let mut rec = json!({"phase": spec.phase, "step": step + 1, "eval": true});
                rec.as_object_mut().unwrap().extend(fields);
                log.write(&rec)?;
            }
        }
        let stop_here = spec.stop_after == Some(step + 1);
        if let Some(base) = &spec.checkpoint {
            let due = spec.checkpoint_every > 0 && (step + 1) % spec.checkpoint_every == 0;
            if due || last || stop_here {
                // The log's records up to this step must outlive the checkpoint.
                log.sync()?;
                save_state(base, &model, spec.model_config, Some(&optim), &state)?;
            }
        }
        if stop_here {
            break;
        }
    }
    progress.finish();
    let summary = PhaseSummary {
        steps: state.step - start,
        seconds: started.elapsed().as_secs_f64(),
        samples,
        losses,
        resumed_from,
    };
    Ok((model, state, summary))
}

/// What is not finite of a step's loss and gradient norm, in words.
fn non_finite(loss: f64, grad_norm: f64) -> Option<String> {
    if !loss.is_finite() {
        Some(format!("the loss is {loss}"))
    } else if !grad_norm.is_finite() {
        Some(format!("the gradient norm is {grad_norm} (loss {loss})"))
    } else {
        None
    }
}

/// The error ending a run at a non-finite step (`what` happened, `why`
/// it ends the run): names the checkpoint kept.
fn diverged(spec: &PhaseSpec<'_>, step: u64, what: &str, why: &str, log: &JsonlLog) -> CosmoError {
    let kept = spec
        .checkpoint
        .as_deref()
        .filter(|b| checkpoint::manifest_path(b).exists())
        .and_then(|b| {
            let m = checkpoint::read_manifest(b).ok()?;
            let st: TrainerState = serde_json::from_value(m.state).ok()?;
            Some((checkpoint::manifest_path(b), st.step))
        });
    let (file, kept) = match kept {
        Some((path, at)) => (
            path.display().to_string(),
            format!(
                "this checkpoint (step {at}) is the last good one, and --resume continues from it"
            ),
        ),
        None if !log.path().as_os_str().is_empty() => (
            log.path().display().to_string(),
            "no checkpoint was written yet".to_string(),
        ),
        None => (
            spec.run.to_string(),
            "no checkpoint was written yet".to_string(),
        ),
    };
    CosmoError::Load {
        file,
        detail: format!(
            "{} step {step}: {what}: {why}; {kept}; a lower learning rate ({}.optim.lr) or grad_clip usually cures it",
            spec.phase, spec.phase
        ),
    }
}

/// Loads the checkpoint `base` of `phase` into `model` (freshly built) with
/// a fresh optimizer, as a resumed phase does: refused when damaged, written
/// for another model config or by another phase.
pub fn load_phase<M: ModuleSnapshot>(
    base: &Path,
    phase: &str,
    model_config: &NavModelConfig,
    optim: &OptimSection,
    model: M,
) -> Result<(M, burn::optim::ModuleOptimizer, TrainerState), CosmoError> {
    let file = checkpoint::manifest_path(base).display().to_string();
    let loaded = checkpoint::load(base, Some(model_config), model, Some(adamw(optim)))?;
    let st: TrainerState =
        serde_json::from_value(loaded.manifest.state.clone()).map_err(|e| CosmoError::Load {
            file: file.clone(),
            detail: format!("malformed trainer state: {e}"),
        })?;
    if st.phase != phase {
        return Err(CosmoError::Config {
            file,
            key: "state.phase".into(),
            detail: format!("expected a {phase} checkpoint, found {}", st.phase),
        });
    }
    let optim = loaded.optimizer.expect("optimizer requested");
    Ok((loaded.model, optim, st))
}

pub fn save_state<M: ModuleSnapshot>(
    base: &Path,
    model: &M,
    cfg: &NavModelConfig,
    optim: Option<&burn::optim::ModuleOptimizer>,
    state: &TrainerState,
) -> Result<(), CosmoError> {
    checkpoint::save(
        base,
        model,
        cfg,
        optim,
        serde_json::to_value(state).expect("state serialises"),
    )
}
