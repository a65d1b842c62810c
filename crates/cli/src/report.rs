//! `cosmo report`: a static HTML page comparing prediction files: summary
//! metrics, breakdowns by instruction and path length, best/worst episode maps.

use std::path::PathBuf;

use vln::preds::read_predictions;
use vln_viz::{write_report, ReportOptions, Run, Sources};

use crate::args::{DataArgs, TaskArg};

#[derive(clap::Args)]
pub struct Args {
    /// Prediction files (official or DUET format), one report column each.
    #[arg(long, value_name = "FILE", num_args = 1.., required = true)]
    preds: Vec<PathBuf>,
    #[command(flatten)]
    data: DataArgs,
    /// With --data: the benchmark whose annotation file is read (an
    /// --annotations file's own fields tell its task).
    #[arg(long, value_enum, default_value_t = TaskArg::R2r)]
    task: TaskArg,
    /// Episodes in each of the best and worst galleries (first prediction file).
    #[arg(long, default_value_t = 6)]
    gallery: usize,
    /// Page title.
    #[arg(long, default_value = "cosmo evaluation report")]
    title: String,
    /// Output folder (index.html and maps/); an index.html named as one of
    /// the inputs is refused.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[arg(long, help = crate::args::JSON_HELP)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let files = args.data.resolve(args.task)?;
    let mut inputs: Vec<(&str, &std::path::Path)> = args
        .preds
        .iter()
        .map(|p| ("--preds", p.as_path()))
        .collect();
    inputs.extend(files.inputs());
    crate::outputs::not_an_input("--out", &args.out.join("index.html"), &inputs)?;
    let src = Sources::load(
        &files.connectivity,
        &files.annotations,
        files.bboxes.as_deref(),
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
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "index": summary.index,
                "maps": summary.maps.len(),
                "scored": summary.scored,
            })
        );
        return Ok(());
    }
    println!(
        "{} ({} maps; scored {:?} episodes)",
        summary.index.display(),
        summary.maps.len(),
        summary.scored
    );
    Ok(())
}
