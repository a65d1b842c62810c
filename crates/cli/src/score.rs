//! `cosmo score`: the standard R2R / REVERIE evaluator on a prediction file.

use std::collections::HashSet;
use std::path::PathBuf;

use anyhow::{bail, Context};
use vln::graph::Connectivity;
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::score_predictions;
use vln::preds::{read_predictions, write_official};

use crate::args::{DataArgs, TaskArg};

#[derive(clap::Args)]
pub struct Args {
    /// Benchmark whose metrics to compute.
    #[arg(long, value_enum)]
    task: TaskArg,
    #[command(flatten)]
    data: DataArgs,
    /// Predictions, official or DUET format.
    #[arg(long, value_name = "FILE")]
    preds: PathBuf,
    /// Write per-item metrics (fractions) as JSON lines here (never one of the inputs).
    #[arg(long, value_name = "FILE")]
    per_item: Option<PathBuf>,
    /// Also write the predictions in the official submission format here
    /// (never one of the inputs).
    #[arg(long, value_name = "FILE", alias = "export")]
    out: Option<PathBuf>,
    #[arg(long, help = crate::args::JSON_HELP)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let files = args.data.resolve(args.task)?;
    let mut inputs = vec![("--preds", args.preds.as_path())];
    inputs.extend(files.inputs());
    if let Some(out) = &args.per_item {
        crate::outputs::not_an_input("--per-item", out, &inputs)?;
    }
    if let Some(out) = &args.out {
        inputs.extend(args.per_item.as_deref().map(|p| ("--per-item", p)));
        crate::outputs::not_an_input("--out", out, &inputs)?;
    }
    let task = Task::from(args.task);
    let bboxes = files.bboxes.as_deref();
    if matches!((task, bboxes), (Task::Reverie, None)) {
        bail!("--task reverie needs --bboxes (BBox directory or BBoxes.json), or a --data folder holding REVERIE/BBoxes.json or REVERIE/BBox/")
    }
    let conn = Connectivity::new(&files.connectivity)?;
    let gt = GroundTruth::load(task, &files.annotations)?;
    let preds = read_predictions(&args.preds)?;
    let obj2vps = match (task, bboxes) {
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
    if let Some(out) = &args.out {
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
