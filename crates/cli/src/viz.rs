//! `cosmo viz`: a top-down map of one episode (ground truth, the agent's
//! path, outcome, metrics, instruction) as PNG or SVG.

use std::path::PathBuf;

use anyhow::Context;
use vln::preds::read_predictions;
use vln_viz::{find_prediction, save_map, Sources};

#[derive(clap::Args)]
pub struct Args {
    /// Directory of <scan>_connectivity.json files.
    #[arg(long)]
    connectivity: PathBuf,
    /// Annotation file (R2R_<split>.json or REVERIE_<split>.json; the task is told by its fields).
    #[arg(long)]
    annotations: PathBuf,
    /// REVERIE only: BBox directory or merged BBoxes.json (goal viewpoints of the target).
    #[arg(long)]
    bboxes: Option<PathBuf>,
    /// Predictions, official or DUET format.
    #[arg(long)]
    preds: PathBuf,
    /// The episode to draw, e.g. 4332_0.
    #[arg(long)]
    instr_id: String,
    /// Output picture; .png or .svg (never one of the inputs).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut inputs = vec![
        ("--preds", args.preds.as_path()),
        ("--annotations", args.annotations.as_path()),
    ];
    inputs.extend(args.bboxes.as_deref().map(|b| ("--bboxes", b)));
    crate::outputs::not_an_input("--out", &args.out, &inputs)?;
    let src = Sources::load(
        &args.connectivity,
        &args.annotations,
        args.bboxes.as_deref(),
    )?;
    let preds = read_predictions(&args.preds)?;
    let pred = find_prediction(&args.preds, &preds, &args.instr_id)?;
    let ep = src
        .episode(pred)
        .with_context(|| format!("drawing {} of {}", args.instr_id, args.preds.display()))?;
    save_map(&ep.scene, &args.out)?;
    let outcome = if ep.scene.success == Some(true) {
        "success"
    } else {
        "failure"
    };
    println!(
        "{}: {outcome}, {} -> {}",
        args.instr_id,
        ep.scene.outcome_note,
        args.out.display()
    );
    Ok(())
}
