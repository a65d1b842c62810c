//! `cosmo pretrain --config FILE [--resume | --force]`: the pretraining
//! phase alone (`cosmo train --resume` then fine-tunes from it). Its run
//! folder follows `cosmo train`'s rules.

use cosmo::train::run::pretrain_run;

/// The same arguments as `cosmo train` (--resume continues pretraining
/// from pretrain_last).
pub use crate::train::Args;

pub fn run(a: Args) -> anyhow::Result<()> {
    let (cfg, data) = a.prepare(true)?;
    let (_, s, log) = pretrain_run(&cfg, &data, &a.options()).map_err(|e| e.in_file(&a.config))?;
    let pictures = crate::curves::draw_run_curves(&log, &cfg.run.name)?;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "run": cfg.run.name,
                "run_folder": cfg.run.out_dir,
                "pretrain": crate::args::phase_json(&s),
                "checkpoint": cfg.run.out_dir.join("pretrain_last"),
                "pictures": pictures,
            })
        );
        return Ok(());
    }
    println!(
        "pretrain: {} steps in {:.0} s, {:.1} samples/s; checkpoint {}/pretrain_last.*",
        s.steps,
        s.seconds,
        s.samples_per_s(),
        cfg.run.out_dir.display()
    );
    Ok(())
}
