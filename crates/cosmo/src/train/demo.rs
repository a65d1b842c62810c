//! The demo job: one synthetic world, COSMO and DUET trained with the same
//! recipe (DAgger fine-tuning; the presets' pretraining phase is off, as it
//! measured worse at this size) at CPU size, both
//! scored greedily on val_unseen (houses never seen in training) by the
//! standard evaluator from their official-format predictions, next to the
//! reference baselines on the same episodes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use serde_json::{json, Value};

use vln::annotations::Task;
use vln::baselines::{run_baseline, Policy};
use vln::graph::Connectivity;
use vln::metrics::ground_truth::{GroundTruth, Task as GtTask};
use vln::metrics::score::score_predictions;

use crate::device::DeviceSpec;
use crate::error::CosmoError;

use super::data::vln_err;
use super::evaluate::evaluate;
use super::log::note;
use super::run::{claim_run_folder, prepare, train, Existing, RunOptions, RunOutcome};
use super::runconfig::RunConfig;

pub const COSMO_TOML: &str = include_str!("../../../../configs/run_demo_cosmo.toml");
pub const DUET_TOML: &str = include_str!("../../../../configs/run_demo_duet.toml");

pub struct DemoOptions {
    pub out_dir: PathBuf,
    /// A tiny world and a few steps (about a minute): for tests and smoke runs.
    pub quick: bool,
    pub quiet: bool,
    /// Train the two agents one after the other instead of side by side.
    pub sequential: bool,
    /// Delete the agents' earlier runs in `out_dir` and start over (without
    /// it a folder that holds them is refused).
    pub force: bool,
    /// Where both agents train and are evaluated.
    pub device: DeviceSpec,
}

/// One agent's headline numbers on val_unseen (rates x100, NE in metres).
#[derive(Clone, Debug)]
pub struct Row {
    pub name: String,
    pub sr: f64,
    pub spl: f64,
    pub osr: f64,
    pub ne: f64,
}

impl Row {
    fn from_means(name: &str, m: &Value) -> Row {
        let f = |k: &str| m.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
        Row {
            name: name.into(),
            sr: f("sr"),
            spl: f("spl"),
            osr: f("osr"),
            ne: f("ne"),
        }
    }
    pub fn json(&self) -> Value {
        let r = |x: f64| (x * 100.0).round() / 100.0;
        json!({"sr": r(self.sr), "spl": r(self.spl), "osr": r(self.osr), "ne": r(self.ne)})
    }
}

pub struct AgentRun {
    pub row: Row,
    pub outcome: RunOutcome,
    pub train_samples_per_s: f64,
    pub eval_episodes_per_s: f64,
    pub params: usize,
}

pub struct DemoReport {
    pub cosmo: AgentRun,
    pub duet: AgentRun,
    pub baselines: Vec<Row>,
    /// The oracle (parses the synthetic language itself): an upper bound, not a baseline.
    pub oracle: Option<Row>,
    pub episodes: usize,
    pub minutes: f64,
    pub world_dir: PathBuf,
}

impl DemoReport {
    /// The last stdout line: one JSON object.
    pub fn json(&self) -> Value {
        let mut b = serde_json::Map::new();
        for r in &self.baselines {
            b.insert(r.name.clone(), r.json());
        }
        let mut v = json!({
            "cosmo": self.cosmo.row.json(),
            "duet": self.duet.row.json(),
            "baselines": b,
            "minutes": (self.minutes * 100.0).round() / 100.0,
        });
        if let Some(o) = &self.oracle {
            v["oracle"] = o.json();
        }
        v
    }

    pub fn table(&self) -> String {
        let mut t = format!("val_unseen ({} episodes in unseen houses)\n", self.episodes);
        t += "| agent | SR | SPL | OSR | NE (m) |\n|---|---:|---:|---:|---:|\n";
        let mut rows: Vec<(String, &Row)> = vec![
            ("COSMO".into(), &self.cosmo.row),
            ("DUET".into(), &self.duet.row),
        ];
        rows.extend(self.baselines.iter().map(|r| (r.name.clone(), r)));
        rows.extend(
            self.oracle
                .iter()
                .map(|r| (format!("{} (upper bound)", r.name), r)),
        );
        for (name, r) in rows {
            t += &format!(
                "| {name} | {:.1} | {:.1} | {:.1} | {:.2} |\n",
                r.sr, r.spl, r.osr, r.ne
            );
        }
        t
    }
}

fn load_config(text: &str, name: &str, opts: &DemoOptions) -> Result<RunConfig, CosmoError> {
    let (out, quick) = (&opts.out_dir, opts.quick);
    let mut cfg = RunConfig::from_toml_str(text, name)?;
    cfg.run.out_dir = out.join(&cfg.run.name);
    cfg.run.device = opts.device;
    cfg.run.devices.clear();
    if quick {
        let s = &mut cfg.data.synth;
        s.houses = 8;
        s.train_paths = 6;
        s.unseen_paths = 3;
        s.val_seen_paths = 1;
        cfg.pretrain.steps = cfg.pretrain.steps.min(6);
        cfg.finetune.steps = cfg.finetune.steps.min(10);
        cfg.finetune.eval_every = 0;
    }
    Ok(cfg)
}

fn param_count<M: Module>(m: &M) -> usize {
    m.num_params()
}

fn run_agent(
    name: &str,
    cfg: &RunConfig,
    data: &super::data::NavData,
    world_dir: &Path,
    quiet: bool,
) -> Result<AgentRun, CosmoError> {
    let outcome = train(
        cfg,
        data,
        &RunOptions {
            resume: false,
            quiet,
            no_checkpoints: false,
            stop_after: None,
            nan_policy: super::trainer::NanPolicy::Stop,
        },
    )?;
    let valid = outcome.model.valid();
    let r = evaluate(
        &valid,
        data,
        "val_unseen",
        32,
        0,
        cfg.finetune.max_actions,
        &cfg.run.device.open()?,
    )?;
    // Score the official-format predictions with the file-level evaluator.
    let preds_path = cfg.run.out_dir.join("val_unseen_predictions.json");
    vln::preds::write_official(&preds_path, &r.predictions).map_err(vln_err)?;
    let preds = vln::preds::read_predictions(&preds_path).map_err(vln_err)?;
    let gt = GroundTruth::load(
        GtTask::R2r,
        &world_dir.join("R2R").join("R2R_val_unseen.json"),
    )
    .map_err(vln_err)?;
    let conn = Connectivity::new(world_dir.join("connectivity")).map_err(vln_err)?;
    let report = score_predictions(&gt, &conn, None, &preds).map_err(vln_err)?;
    let row = Row::from_means(name, &report.means_json());
    Ok(AgentRun {
        row,
        train_samples_per_s: outcome.finetune.samples_per_s(),
        eval_episodes_per_s: r.episodes_per_s(),
        params: param_count(&outcome.model),
        outcome,
    })
}

pub fn run_demo(opts: &DemoOptions) -> Result<DemoReport, CosmoError> {
    let started = Instant::now();
    let cosmo_cfg = load_config(COSMO_TOML, "configs/run_demo_cosmo.toml", opts)?;
    let duet_cfg = load_config(DUET_TOML, "configs/run_demo_duet.toml", opts)?;
    let mode = if opts.force {
        Existing::Replace
    } else {
        Existing::Refuse("pass --force to delete it and start over")
    };
    for cfg in [&cosmo_cfg, &duet_cfg] {
        claim_run_folder(cfg, mode, false)?;
    }
    if !opts.quiet {
        note(&format!(
            "demo: generating a synthetic world ({} houses)",
            cosmo_cfg.data.synth.houses
        ));
    }
    let (cosmo_cfg, data) = prepare(&cosmo_cfg)?;
    let world_dir = cosmo_cfg.run.out_dir.join("world");
    let mut duet_cfg = duet_cfg;
    duet_cfg.model.vocab = data.vocab.len();
    duet_cfg.data = cosmo_cfg.data.clone();
    let episodes = data.split("val_unseen")?.len();
    // Training at demo size keeps about one core busy: the two agents train
    // side by side. Without dropout nothing in training draws from burn's
    // shared RNG (initialisation is serialised), so each result is the one a
    // run of its own would give; with dropout they train one after the other.
    let side_by_side =
        !opts.sequential && cosmo_cfg.model.dropout == 0.0 && duet_cfg.model.dropout == 0.0;
    if !opts.quiet {
        note(&format!(
            "demo: {} training instructions, {} val_unseen episodes in unseen houses; training COSMO {} DUET",
            data.split("train")?.len(),
            episodes,
            if side_by_side { "beside" } else { "then" }
        ));
    }
    let train_one = |name: &str, cfg: &RunConfig| -> Result<AgentRun, CosmoError> {
        let r = run_agent(name, cfg, &data, &world_dir, opts.quiet)?;
        if !opts.quiet {
            note(&format!(
                "demo: {} val_unseen SR {:.1} SPL {:.1}",
                name.to_uppercase(),
                r.row.sr,
                r.row.spl
            ));
        }
        Ok(r)
    };
    let (cosmo, duet) = if side_by_side {
        std::thread::scope(|s| {
            // Backward passes recurse through the autograd graph: a main-sized stack.
            let thread = |name: &str| {
                std::thread::Builder::new()
                    .name(name.into())
                    .stack_size(64 << 20)
            };
            // Each run has a core: its inference stays on its own thread.
            let c = thread("cosmo")
                .spawn_scoped(s, || {
                    crate::par::keep_to_this_thread();
                    train_one("cosmo", &cosmo_cfg)
                })
                .expect("spawn a training thread");
            let d = thread("duet")
                .spawn_scoped(s, || {
                    crate::par::keep_to_this_thread();
                    train_one("duet", &duet_cfg)
                })
                .expect("spawn a training thread");
            (c.join(), d.join())
        })
    } else {
        (
            Ok(train_one("cosmo", &cosmo_cfg)),
            Ok(train_one("duet", &duet_cfg)),
        )
    };
    let joined = |r: std::thread::Result<Result<AgentRun, CosmoError>>| {
        r.unwrap_or_else(|p| std::panic::resume_unwind(p))
    };
    let (cosmo, duet) = (joined(cosmo)?, joined(duet)?);
    if !opts.quiet {
        note("demo: running baselines");
    }
    let mut baselines = Vec::new();
    for p in [Policy::Random, Policy::Forward, Policy::ShortestToRandom] {
        let out = run_baseline(&world_dir, Task::R2r, "val_unseen", p, 0, None).map_err(vln_err)?;
        baselines.push(Row::from_means(p.name(), &out.report.means_json()));
    }
    let oracle = run_baseline(&world_dir, Task::R2r, "val_unseen", Policy::Oracle, 0, None)
        .ok()
        .map(|o| Row::from_means(Policy::Oracle.name(), &o.report.means_json()));
    Ok(DemoReport {
        cosmo,
        duet,
        baselines,
        oracle,
        episodes,
        minutes: started.elapsed().as_secs_f64() / 60.0,
        world_dir,
    })
}
