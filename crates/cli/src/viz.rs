//! `cosmo viz`: a top-down map of one episode (ground truth, the agent's
//! path, outcome, metrics, instruction) as PNG or SVG.

use std::path::PathBuf;

use anyhow::Context;
use vln::preds::read_predictions;
use vln_viz::{find_prediction, save_map, Sources};

use crate::args::{DataArgs, TaskArg};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    data: DataArgs,
    /// With --data: the benchmark whose annotation file is read (an
    /// --annotations file's own fields tell its task).
    #[arg(long, value_enum, default_value_t = TaskArg::R2r)]
    task: TaskArg,
    /// Predictions, official or DUET format.
    #[arg(long, value_name = "FILE")]
    preds: PathBuf,
    /// The episode to draw, e.g. 4332_0.
    #[arg(long)]
    instr_id: String,
    /// Output picture; .png or .svg (never one of the inputs).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    #[arg(long, help = crate::args::JSON_HELP)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let files = args.data.resolve(args.task)?;
    let mut inputs = vec![("--preds", args.preds.as_path())];
    inputs.extend(files.inputs());
    crate::outputs::not_an_input("--out", &args.out, &inputs)?;
    let src = Sources::load(
        &files.connectivity,
        &files.annotations,
        files.bboxes.as_deref(),
    )?;
    let preds = read_predictions(&args.preds)?;
    let pred = find_prediction(&args.preds, &preds, &args.instr_id)?;
    let ep = src
        .episode(pred)
        .with_context(|| format!("drawing {} of {}", args.instr_id, args.preds.display()))?;
    save_map(&ep.scene, &args.out)?;
    if args.json {
        let metrics: serde_json::Map<String, serde_json::Value> = ep
            .scene
            .metrics
            .iter()
            .map(|(k, v)| (k.clone(), v.clone().into()))
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "instr_id": args.instr_id,
                "success": ep.scene.success,
                "outcome": ep.scene.outcome_note,
                "metrics": metrics,
                "out": args.out,
            })
        );
        return Ok(());
    }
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
