//! `cosmo train --config FILE [--resume]`: pretraining (if configured) and
//! DAgger fine-tuning with validation, checkpoints, log and curves.

use std::path::PathBuf;

use cosmo::train::run::{claim_run_folder, prepare, train, Existing, RunOptions};
use cosmo::train::runconfig::RunConfig;

/// A run folder (`run.out_dir`) that already holds a run (config.toml,
/// log.jsonl, checkpoints) is refused unless --resume or --force says what
/// to do with it.
#[derive(clap::Args)]
pub struct Args {
    /// Run preset (TOML), e.g. configs/run_demo_cosmo.toml.
    #[arg(long)]
    pub config: PathBuf,
    /// Continue the run in run.out_dir from its last checkpoints, exactly
    /// (an error when it has none, a damaged one, or was started with
    /// another config).
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Delete the run in run.out_dir (config, log, checkpoints, pictures,
    /// world/) and start over.
    #[arg(long)]
    pub force: bool,
    #[arg(long)]
    pub quiet: bool,
}

impl Args {
    /// Claims the run folder of `cfg` (before anything is written to it).
    pub fn claim(&self, cfg: &RunConfig, pretrain_only: bool) -> anyhow::Result<()> {
        let mode = match (self.resume, self.force) {
            (true, _) => Existing::Resume,
            (_, true) => Existing::Replace,
            _ => Existing::Refuse(
                "pass --resume to continue it from its last checkpoint, or --force to delete it and start over",
            ),
        };
        claim_run_folder(cfg, mode, pretrain_only).map_err(|e| e.in_file(&self.config))?;
        Ok(())
    }

    /// Options of a run started from the command line (`pretrain` shares them).
    pub fn options(&self) -> RunOptions {
        RunOptions {
            resume: self.resume,
            quiet: self.quiet,
            no_checkpoints: false,
            stop_after: None,
        }
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg = RunConfig::from_toml_file(&a.config)?;
    a.claim(&cfg, false)?;
    let named = |e: cosmo::error::CosmoError| e.in_file(&a.config);
    let (cfg, data) = prepare(&cfg).map_err(named)?;
    let out = train(&cfg, &data, &a.options()).map_err(named)?;
    let pictures = crate::curves::draw_run_curves(&out.log_path, &cfg.run.name)?;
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
