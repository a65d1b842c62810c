//! `cosmo eval --config FILE --checkpoint CKPT --split S [--submit OUT.json]`:
//! greedy batched evaluation; official-format predictions for submission
//! (REVERIE runs: with `predObjId`).

use std::path::PathBuf;

use cosmo::train::run::{eval_checkpoint, prepare};
use cosmo::train::runconfig::RunConfig;

#[derive(clap::Args)]
pub struct Args {
    /// The run preset the checkpoint was trained with. Synthetic data: the
    /// run folder's world is used, and a preset whose [data.synth] differs
    /// from that world's synth.json is refused (never regenerated), so the
    /// scores are always on the world the run was trained on.
    #[arg(long)]
    pub config: PathBuf,
    /// Checkpoint base path, e.g. runs/demo/demo_cosmo/best (or its .json).
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(long, default_value = "val_unseen")]
    pub split: String,
    /// Write the predictions here in the official leaderboard format (never
    /// the config or the checkpoint's files).
    #[arg(long)]
    pub submit: Option<PathBuf>,
    /// Also evaluate with every episode given another episode's instruction
    /// (the unimodal "no language" ablation): how much the agent relies on
    /// the instruction is the gap between the two lines.
    #[arg(long)]
    pub swap_instructions: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(out) = &a.submit {
        let (manifest, weights, optim) = cosmo::train::checkpoint::paths(&a.checkpoint);
        crate::outputs::not_an_input(
            "--submit",
            out,
            &[
                ("--config", &a.config),
                ("--checkpoint", &manifest),
                ("--checkpoint", &weights),
                ("--checkpoint", &optim),
            ],
        )?;
    }
    let cfg = RunConfig::from_toml_file(&a.config)?;
    let (cfg, mut data) = prepare(&cfg).map_err(|e| e.in_file(&a.config))?;
    let r = eval_checkpoint(&cfg, &data, &a.checkpoint, &a.split)?;
    // REVERIE: predictions carry predObjId (the best OG score at the final
    // viewpoint), written by `write_official` below.
    println!("{}", r.summary());
    if a.swap_instructions {
        data.swap_instructions(&a.split)?;
        let s = eval_checkpoint(&cfg, &data, &a.checkpoint, &a.split)?;
        println!("swapped instructions: {}", s.summary());
    }
    if let Some(p) = &a.submit {
        vln::preds::write_official(p, &r.predictions)?;
        println!("predictions: {}", p.display());
    }
    Ok(())
}
