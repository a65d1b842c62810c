//! `cosmo train --config FILE [--resume]`: pretraining (if configured) and
//! DAgger fine-tuning with validation, checkpoints, log and curves.

use std::path::PathBuf;

use anyhow::Context;

use cosmo::train::data::NavData;
use cosmo::train::run::{claim_run_folder, prepare, train, Existing, RunOptions};
use cosmo::train::runconfig::RunConfig;
use cosmo::train::trainer::NanPolicy;

/// A run folder (`run.out_dir`, or OUT/<run.name> with --out) that already
/// holds a run (config.toml, log.jsonl, checkpoints) is refused unless
/// --resume or --force says what to do with it.
#[derive(clap::Args)]
pub struct Args {
    /// Run preset (TOML), e.g. configs/run_demo_cosmo.toml.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Continue the run in the run folder from its last checkpoints, exactly
    /// (an error when it has none, a damaged one, or was started with
    /// another config).
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Overwrite: delete the run in the run folder (config, log,
    /// checkpoints, pictures, world/) and start over.
    #[arg(long)]
    pub force: bool,
    /// No progress output on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Runs folder: the run folder is OUT/<run.name>, the naming `cosmo demo
    /// --out OUT` gives its agents (OUT/demo_cosmo for
    /// configs/run_demo_cosmo.toml) [default: the preset's run.out_dir].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[arg(long, help = crate::args::JSON_HELP)]
    pub json: bool,
    /// What a step whose loss or gradient norm is NaN or infinite does:
    /// `stop` ends the run with an error, keeping the last checkpoint (whose
    /// weights are all from finite steps); `skip` drops that step's update
    /// and goes on, giving up after 10 such steps in a row.
    #[arg(long, value_enum, default_value_t = NanPolicyArg::Stop)]
    pub nan_policy: NanPolicyArg,
    #[command(flatten)]
    pub device: crate::args::DeviceArg,
    #[command(flatten)]
    pub devices: crate::args::DevicesArg,
    #[command(flatten)]
    pub precision: crate::args::PrecisionArg,
}

/// `--nan-policy` values.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum NanPolicyArg {
    Stop,
    Skip,
}

impl From<NanPolicyArg> for NanPolicy {
    fn from(a: NanPolicyArg) -> Self {
        match a {
            NanPolicyArg::Stop => NanPolicy::Stop,
            NanPolicyArg::Skip => NanPolicy::Skip,
        }
    }
}

impl Args {
    /// Reads the preset, claims its run folder (before anything is written
    /// to it) and prepares its data; `pretrain_only` for `cosmo pretrain`.
    pub fn prepare(&self, pretrain_only: bool) -> anyhow::Result<(RunConfig, NavData)> {
        let mut cfg = RunConfig::from_toml_file(&self.config)?;
        crate::args::run_folder(&mut cfg, self.out.as_deref());
        self.device.apply(&mut cfg);
        self.devices.apply(&mut cfg, &self.config)?;
        self.precision.apply(&mut cfg);
        // A device that cannot open fails here, before the folder is claimed.
        cfg.run.open_devices().with_context(|| {
            format!(
                "{}: run.device / run.devices / run.precision (or --device / --devices / --precision)",
                self.config.display()
            )
        })?;
        let mode = match (self.resume, self.force) {
            (true, _) => Existing::Resume,
            (_, true) => Existing::Replace,
            _ => Existing::Refuse(
                "pass --resume to continue it from its last checkpoint, or --force to delete it and start over",
            ),
        };
        claim_run_folder(&cfg, mode, pretrain_only).map_err(|e| e.in_file(&self.config))?;
        Ok(prepare(&cfg).map_err(|e| e.in_file(&self.config))?)
    }

    /// Options of a run started from the command line (`pretrain` shares them).
    pub fn options(&self) -> RunOptions {
        RunOptions {
            resume: self.resume,
            quiet: self.quiet,
            no_checkpoints: false,
            stop_after: None,
            nan_policy: self.nan_policy.into(),
        }
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (cfg, data) = a.prepare(false)?;
    let out = train(&cfg, &data, &a.options()).map_err(|e| e.in_file(&a.config))?;
    let pictures = crate::curves::draw_run_curves(&out.log_path, &cfg.run.name)?;
    if a.json {
        use crate::args::{eval_json, phase_json};
        println!(
            "{}",
            serde_json::json!({
                "run": cfg.run.name,
                "run_folder": cfg.run.out_dir,
                "pretrain": out.pretrain.as_ref().map(phase_json),
                "finetune": phase_json(&out.finetune),
                "evals": out.evals.iter().map(eval_json).collect::<Vec<_>>(),
                "pictures": pictures,
            })
        );
        return Ok(());
    }
    if let Some(p) = &out.pretrain {
        println!(
            "pretrain: {} steps in {:.0} s, {:.1} samples/s",
            p.steps,
            p.seconds,
            p.samples_per_s()
        );
    }
    let f = &out.finetune;
    println!(
        "finetune: {} steps in {:.0} s, {:.1} episodes/s",
        f.steps,
        f.seconds,
        f.samples_per_s()
    );
    for r in &out.evals {
        if r.reverie.is_some() {
            println!("{}", r.summary());
            continue;
        }
        println!(
            "{}: SR {:.1} SPL {:.1} OSR {:.1} NE {:.2} ({} episodes, {:.1} episodes/s)",
            r.split,
            r.means.sr,
            r.means.spl,
            r.means.osr,
            r.means.ne,
            r.episodes,
            r.episodes_per_s()
        );
    }
    println!(
        "checkpoints: {}/last.*, {}/best.*",
        cfg.run.out_dir.display(),
        cfg.run.out_dir.display()
    );
    for p in pictures {
        println!("picture: {}", p.display());
    }
    Ok(())
}
