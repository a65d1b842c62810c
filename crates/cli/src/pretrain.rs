//! `cosmo pretrain --config FILE [--resume | --force]`: the pretraining
//! phase alone (`cosmo train --resume` then fine-tunes from it). Its run
//! folder follows `cosmo train`'s rules.

use cosmo::train::run::{prepare, pretrain_run};
use cosmo::train::runconfig::RunConfig;

/// The same arguments as `cosmo train` (--resume continues pretraining
/// from pretrain_last).
pub use crate::train::Args;

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg = RunConfig::from_toml_file(&a.config)?;
    a.claim(&cfg, true)?;
    let named = |e: cosmo::error::CosmoError| e.in_file(&a.config);
    let (cfg, data) = prepare(&cfg).map_err(named)?;
    let (_, s, log) = pretrain_run(&cfg, &data, &a.options()).map_err(named)?;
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
