//! `cosmo train --config FILE [--resume]`: pretraining (if configured) and
//! DAgger fine-tuning with validation, checkpoints, log and curves.

use std::path::PathBuf;

use cosmo::train::run::{prepare, train, RunOptions};
use cosmo::train::runconfig::RunConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Run preset (TOML), e.g. configs/run_demo_cosmo.toml.
    #[arg(long)]
    pub config: PathBuf,
    /// Continue from the run folder's last checkpoints, exactly.
    #[arg(long)]
    pub resume: bool,
    #[arg(long)]
    pub quiet: bool,
}

impl Args {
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
