//! `cosmo score`: the standard R2R / REVERIE evaluator on a prediction file.

use std::collections::HashSet;
use std::path::PathBuf;

use anyhow::{bail, Context};
use vln::graph::Connectivity;
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::score_predictions;
use vln::preds::{read_predictions, write_official};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum TaskArg {
    R2r,
    Reverie,
}

#[derive(clap::Args)]
pub struct Args {
    /// Benchmark whose metrics to compute.
    #[arg(long, value_enum)]
    task: TaskArg,
    /// Directory of <scan>_connectivity.json files.
    #[arg(long)]
    connectivity: PathBuf,
    /// Annotation file holding the ground truth (R2R_<split>.json, REVERIE_<split>.json).
    #[arg(long)]
    annotations: PathBuf,
    /// REVERIE BBox directory or merged BBoxes.json (goal viewpoints of objects).
    #[arg(long)]
    bboxes: Option<PathBuf>,
    /// Predictions, official or DUET format.
    #[arg(long)]
    preds: PathBuf,
    /// Write per-item metrics (fractions) as JSON lines here (never one of the inputs).
    #[arg(long)]
    per_item: Option<PathBuf>,
    /// Also write the predictions in the official submission format here
    /// (never one of the inputs).
    #[arg(long)]
    export: Option<PathBuf>,
    /// Print the means as one JSON object (the default output is a table).
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut inputs = vec![
        ("--preds", args.preds.as_path()),
        ("--annotations", args.annotations.as_path()),
    ];
    inputs.extend(args.bboxes.as_deref().map(|b| ("--bboxes", b)));
    if let Some(out) = &args.per_item {
        crate::outputs::not_an_input("--per-item", out, &inputs)?;
    }
    if let Some(out) = &args.export {
        inputs.extend(args.per_item.as_deref().map(|p| ("--per-item", p)));
        crate::outputs::not_an_input("--export", out, &inputs)?;
    }
    let task = match args.task {
        TaskArg::R2r => Task::R2r,
        TaskArg::Reverie => Task::Reverie,
    };
    if matches!((task, &args.bboxes), (Task::Reverie, None)) {
        bail!("--task reverie needs --bboxes (BBox directory or BBoxes.json)")
    }
    let conn = Connectivity::new(&args.connectivity)?;
    let gt = GroundTruth::load(task, &args.annotations)?;
    let preds = read_predictions(&args.preds)?;
    let obj2vps = match (task, &args.bboxes) {
        (Task::Reverie, Some(b)) => {
            let scans: HashSet<String> = gt.items.values().map(|g| g.scan.clone()).collect();
            Some(Obj2Vps::load(b, Some(&scans))?)
        }
        _ => None,
    };
    let report = score_predictions(&gt, &conn, obj2vps.as_ref(), &preds)?;
    if let Some(out) = &args.per_item {
        report
            .write_per_item(out)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if let Some(out) = &args.export {
        write_official(out, &preds)?;
    }
    if !report.errors.is_empty() {
        for e in report.errors.iter().take(50) {
            eprintln!("error: {}: {}", e.instr_id, e.msg);
        }
        if report.errors.len() > 50 {
            eprintln!("... and {} more", report.errors.len() - 50);
        }
        bail!(
            "{} of {} predictions in {} could not be scored",
            report.errors.len(),
            preds.len(),
            args.preds.display()
        );
    }
    if report.unpredicted > 0 {
        eprintln!("note: {} of {} ground-truth instr_ids have no prediction; means are over the {} predicted items", report.unpredicted, gt.items.len(), report.items.len());
    }
    let means = report.means_json();
    if args.json {
        println!("{}", serde_json::to_string(&means)?);
    } else {
        for (k, v) in means.as_object().expect("means are an object") {
            println!("{k:>6} {:>8.2}", v.as_f64().unwrap_or(f64::NAN));
        }
    }
    Ok(())
}
