//! One cell: trained as `cosmo train` trains a preset (claim, prepare,
//! train), resumed where a killed run left a checkpoint, left alone when
//! finished. Besides the run's own files the cell folder gets
//! `val_unseen_predictions.json` (the final model's, for the breakdowns)
//! and `cell.json` (the fine-tuning speed), the last file written: a cell
//! with it is complete.

use std::path::Path;

use anyhow::Context;
use serde_json::json;

use cosmo::train::checkpoint;
use cosmo::train::data::NavData;
use cosmo::train::evaluate::EvalResult;
use cosmo::train::experiment::{finished, Cell, Experiment};
use cosmo::train::run::{claim_run_folder, eval_checkpoint, prepare, train, Existing, RunOptions};
use cosmo::train::runconfig::RunConfig;
use cosmo::train::trainer::NanPolicy;

use super::progress::Board;

pub const CELL_FILE: &str = "cell.json";
pub const PREDICTIONS: &str = "val_unseen_predictions.json";
const SPLIT: &str = "val_unseen";

/// Brings cell `c` (number `i` on the board) to its end.
pub fn run(exp: &Experiment, c: Cell, i: usize, board: &Board) -> anyhow::Result<()> {
    let r = complete(exp, c, i, board);
    match &r {
        Ok(()) => board.done(i),
        Err(e) => board.failed(i, &format!("{e:#}")),
    }
    r
}

fn complete(exp: &Experiment, c: Cell, i: usize, board: &Board) -> anyhow::Result<()> {
    let cfg = exp.cell_config(c);
    let dir = cfg.run.out_dir.clone();
    let in_file = |e: cosmo::error::CosmoError| e.in_file(&exp.file);
    if finished(&cfg) {
        // Also refuses a cell whose config the experiment file no longer gives.
        claim_run_folder(&cfg, Existing::Resume, false).map_err(in_file)?;
        if dir.join(CELL_FILE).exists() {
            board.started(i, "finished earlier: read back");
            return Ok(());
        }
        // Trained, then killed before its predictions or speed were kept.
        board.started(i, "trained earlier: evaluating");
        let (cfg, data) = prepare(&cfg).map_err(in_file)?;
        write_predictions(&cfg, &data, None)?;
        return write_cell_file(&dir, None);
    }
    let resume = ["last", "pretrain_last"]
        .iter()
        .any(|b| checkpoint::manifest_path(&dir.join(b)).exists());
    // A run killed before its first checkpoint has nothing worth keeping.
    let mode = if resume {
        Existing::Resume
    } else {
        Existing::Replace
    };
    claim_run_folder(&cfg, mode, false).map_err(in_file)?;
    std::fs::remove_file(dir.join(CELL_FILE)).ok();
    board.started(
        i,
        if resume {
            "resuming from its checkpoint"
        } else {
            "training"
        },
    );
    let (cfg, data) = prepare(&cfg).map_err(in_file)?;
    let opts = RunOptions {
        resume,
        // The board shows the cell's progress; its own bars would fight it.
        quiet: true,
        no_checkpoints: false,
        stop_after: None,
        nan_policy: NanPolicy::Stop,
    };
    let out = train(&cfg, &data, &opts).map_err(in_file)?;
    crate::curves::draw_run_curves(&out.log_path, &cfg.run.name)?;
    write_predictions(&cfg, &data, out.evals.iter().find(|r| r.split == SPLIT))?;
    let f = &out.finetune;
    write_cell_file(
        &dir,
        Some(json!({
            "steps": f.steps, "seconds": f.seconds, "episodes": f.samples,
            "episodes_per_s": f.samples_per_s(), "resumed_from": f.resumed_from,
        })),
    )
}

/// The final model's val_unseen predictions: the run's last validation
/// when it covered the whole split, else an evaluation of `last` (the same
/// weights). A dataset without val_unseen has none (no breakdown).
fn write_predictions(
    cfg: &RunConfig,
    data: &NavData,
    final_eval: Option<&EvalResult>,
) -> anyhow::Result<()> {
    let Ok(items) = data.split(SPLIT) else {
        return Ok(());
    };
    let dir = &cfg.run.out_dir;
    let whole = final_eval.filter(|r| r.predictions.len() == items.len());
    let owned;
    let r = match whole {
        Some(r) => r,
        None => {
            owned = eval_checkpoint(cfg, data, &dir.join("last"), SPLIT)?;
            &owned
        }
    };
    vln::preds::write_official(&dir.join(PREDICTIONS), &r.predictions)?;
    Ok(())
}

/// `cell.json`: the fine-tuning phase of this process (null when the run
/// was trained by a process that was killed before writing it).
fn write_cell_file(dir: &Path, finetune: Option<serde_json::Value>) -> anyhow::Result<()> {
    let v = json!({ "finetune": finetune });
    vln::atomic::write_atomic(&dir.join(CELL_FILE), v.to_string().as_bytes())
        .with_context(|| format!("{}: cannot write the cell's summary", dir.display()))
}
