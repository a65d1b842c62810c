//! `cosmo pretrain --config FILE [--resume]`: the pretraining phase alone.

use std::path::PathBuf;

use cosmo::train::run::{prepare, pretrain_run, RunOptions};
use cosmo::train::runconfig::RunConfig;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub resume: bool,
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg = RunConfig::from_toml_file(&a.config)?;
    let (cfg, data) = prepare(&cfg)?;
    let (_, s, log) = pretrain_run(
        &cfg,
        &data,
        &RunOptions {
            resume: a.resume,
            quiet: a.quiet,
            no_checkpoints: false,
            stop_after: None,
        },
    )?;
    crate::curves::draw_run_curves(&log, &cfg.run.name)?;
    println!(
        "pretrain: {} steps in {:.0} s, {:.1} samples/s; checkpoint {}/pretrain_last.*",
        s.steps,
        s.seconds,
        s.samples_per_s(),
        cfg.run.out_dir.display()
    );
    Ok(())
}
