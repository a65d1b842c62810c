//! `cosmo eval --config FILE --checkpoint CKPT --split S [--out OUT.json]`:
//! greedy batched evaluation; official-format predictions for submission
//! (REVERIE runs: with `predObjId`).

use std::path::{Path, PathBuf};

use cosmo::train::run::{eval_checkpoint, prepare};
use cosmo::train::runconfig::RunConfig;

#[derive(clap::Args)]
pub struct Args {
    /// The run preset the checkpoint was trained with. Synthetic data: the
    /// world of the run folder that holds --checkpoint (one with a
    /// config.toml; else the preset's run.out_dir) is used, and a preset
    /// whose [data.synth] differs from that world's synth.json is refused
    /// (never regenerated), so the scores are always on the world the run
    /// was trained on.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Checkpoint base path, e.g. runs/demo/demo_cosmo/best (or its .json).
    #[arg(long, value_name = "PATH")]
    pub checkpoint: PathBuf,
    /// The split to evaluate (train, val_seen, val_unseen, test, or any
    /// split the data has).
    #[arg(long, value_name = "SPLIT", default_value = "val_unseen")]
    pub split: String,
    /// Write the predictions here in the official leaderboard format (never
    /// the config or the checkpoint's files).
    #[arg(long, value_name = "FILE", alias = "submit")]
    pub out: Option<PathBuf>,
    /// Also evaluate with every episode given another episode's instruction
    /// (the unimodal "no language" ablation): how much the agent relies on
    /// the instruction is the gap between the two lines.
    #[arg(long)]
    pub swap_instructions: bool,
    #[arg(long, help = crate::args::JSON_HELP)]
    pub json: bool,
    #[command(flatten)]
    pub device: crate::args::DeviceArg,
    #[command(flatten)]
    pub precision: crate::args::PrecisionArg,
}

/// The run folder `checkpoint` lies in, when it is one (holds config.toml).
fn run_folder_of(checkpoint: &Path) -> Option<PathBuf> {
    let dir = match checkpoint.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    dir.join("config.toml").is_file().then(|| dir.to_path_buf())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        let ckpt = cosmo::train::checkpoint::files(&a.checkpoint);
        let mut inputs: Vec<(&str, &std::path::Path)> = vec![("--config", &a.config)];
        inputs.extend(ckpt.iter().map(|p| ("--checkpoint", p.as_path())));
        crate::outputs::not_an_input("--out", out, &inputs)?;
    }
    let mut cfg = RunConfig::from_toml_file(&a.config)?;
    if let Some(dir) = run_folder_of(&a.checkpoint) {
        cfg.run.out_dir = dir;
    }
    a.device.apply(&mut cfg);
    a.precision.apply(&mut cfg);
    let (cfg, mut data) = prepare(&cfg).map_err(|e| e.in_file(&a.config))?;
    let r = eval_checkpoint(&cfg, &data, &a.checkpoint, &a.split)?;
    // REVERIE: predictions carry predObjId (the best OG score at the final
    // viewpoint), written by `write_official` below.
    let mut json = crate::args::eval_json(&r);
    if !a.json {
        println!("{}", r.summary());
    }
    if a.swap_instructions {
        data.swap_instructions(&a.split)?;
        let s = eval_checkpoint(&cfg, &data, &a.checkpoint, &a.split)?;
        if a.json {
            json["swapped_instructions"] = crate::args::eval_json(&s);
        } else {
            println!("swapped instructions: {}", s.summary());
        }
    }
    if let Some(p) = &a.out {
        vln::preds::write_official(p, &r.predictions)?;
        json["predictions"] = serde_json::json!(p);
        if !a.json {
            println!("predictions: {}", p.display());
        }
    }
    if a.json {
        println!("{json}");
    }
    Ok(())
}
