//! `cosmo eval --config FILE --checkpoint CKPT --split S [--submit OUT.json]`:
//! greedy batched evaluation; official-format predictions for submission
//! (REVERIE runs: with `predObjId`).

use std::path::PathBuf;

use cosmo::train::run::{eval_checkpoint, prepare};
use cosmo::train::runconfig::RunConfig;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    pub config: PathBuf,
    /// Checkpoint base path, e.g. runs/demo/demo_cosmo/best (or its .json).
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(long, default_value = "val_unseen")]
    pub split: String,
    /// Write the predictions here in the official leaderboard format.
    #[arg(long)]
    pub submit: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg = RunConfig::from_toml_file(&a.config)?;
    let (cfg, data) = prepare(&cfg)?;
    let r = eval_checkpoint(&cfg, &data, &a.checkpoint, &a.split)?;
    // REVERIE: predictions carry predObjId (the best OG score at the final
    // viewpoint), written by `write_official` below.
    if r.reverie.is_some() {
        println!("{}", r.summary());
    } else {
        println!(
        "{}: SR {:.1} SPL {:.1} OSR {:.1} NE {:.2} nDTW {:.1} TL {:.2} ({} episodes, {:.1} episodes/s)",
        r.split,
        r.means.sr,
        r.means.spl,
        r.means.osr,
        r.means.ne,
        r.means.ndtw,
        r.means.tl,
        r.episodes,
        r.episodes_per_s()
    );
    }
    if let Some(p) = &a.submit {
        vln::preds::write_official(p, &r.predictions)?;
        println!("predictions: {}", p.display());
    }
    Ok(())
}
