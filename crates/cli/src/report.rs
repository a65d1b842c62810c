//! `cosmo report`: a static HTML page comparing prediction files: summary
//! metrics, breakdowns by instruction and path length, best/worst episode maps.

use std::path::PathBuf;

use vln::preds::read_predictions;
use vln_viz::{write_report, ReportOptions, Run, Sources};

#[derive(clap::Args)]
pub struct Args {
    /// Prediction files (official or DUET format), one report column each.
    #[arg(long, num_args = 1.., required = true)]
    preds: Vec<PathBuf>,
    /// Directory of <scan>_connectivity.json files.
    #[arg(long)]
    connectivity: PathBuf,
    /// Annotation file all predictions are scored against.
    #[arg(long)]
    annotations: PathBuf,
    /// REVERIE only: BBox directory or merged BBoxes.json.
    #[arg(long)]
    bboxes: Option<PathBuf>,
    /// Episodes in each of the best and worst galleries (first prediction file).
    #[arg(long, default_value_t = 6)]
    gallery: usize,
    /// Page title.
    #[arg(long, default_value = "cosmo evaluation report")]
    title: String,
    /// Output folder (index.html and maps/).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let src = Sources::load(
        &args.connectivity,
        &args.annotations,
        args.bboxes.as_deref(),
    )?;
    let mut runs = Vec::with_capacity(args.preds.len());
    for file in &args.preds {
        let name = file.file_stem().map_or_else(
            || file.display().to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        runs.push(Run {
            name,
            preds: read_predictions(file)?,
            file: file.clone(),
        });
    }
    let opts = ReportOptions {
        gallery: args.gallery,
        title: args.title,
    };
    let summary = write_report(&src, &runs, &args.out, &opts)?;
    println!(
        "{} ({} maps; scored {:?} episodes)",
        summary.index.display(),
        summary.maps.len(),
        summary.scored
    );
    Ok(())
}
