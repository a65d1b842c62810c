//! `cosmo data check`: validate a dataset folder (layout in `vln::check`).

use std::path::PathBuf;

use clap::Subcommand;
use vln::check::{check_dataset, CheckOptions, CheckReport, Level};

use crate::args::{DataDir, TaskArg};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: DataCmd,
}

#[derive(Subcommand)]
enum DataCmd {
    /// Check annotations against connectivity, features and BBoxes; list what is missing.
    Check(CheckArgs),
}

#[derive(clap::Args)]
struct CheckArgs {
    /// Benchmark whose annotations (and, for REVERIE, BBoxes and object
    /// features) to check.
    #[arg(long, value_enum)]
    task: TaskArg,
    #[command(flatten)]
    data: DataDir,
    /// Splits to check, comma-separated.
    #[arg(
        long,
        value_name = "SPLIT,...",
        value_delimiter = ',',
        default_value = "train,val_seen,val_unseen,test"
    )]
    splits: Vec<String>,
    /// BERT vocab.txt or tokenizer.json to check raw instructions against.
    #[arg(long, value_name = "FILE")]
    vocab: Option<PathBuf>,
    /// Feature datasets to decode fully (presence of every key is always checked).
    #[arg(long, default_value_t = 50)]
    decode: usize,
    /// Decode every feature dataset.
    #[arg(long)]
    full: bool,
    #[arg(long, help = crate::args::JSON_HELP)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        DataCmd::Check(a) => {
            let opts = CheckOptions {
                splits: a.splits,
                vocab: a.vocab,
                decode: if a.full { usize::MAX } else { a.decode },
                ..CheckOptions::new(a.task.into())
            };
            let dir = &a.data.data;
            let report = check_dataset(dir, &opts);
            if a.json {
                println!("{}", report_json(&report));
            } else {
                print!("{}", report.render());
            }
            if !report.is_ok() {
                anyhow::bail!(
                    "{}: {} problem(s) would stop a run",
                    dir.display(),
                    report.errors()
                );
            }
            Ok(())
        }
    }
}

/// The report as one JSON object: what `render` prints.
fn report_json(r: &CheckReport) -> serde_json::Value {
    let findings: Vec<serde_json::Value> = r
        .findings
        .iter()
        .map(|f| {
            let level = match f.level {
                Level::Ok => "ok",
                Level::Warning => "warning",
                Level::Error => "error",
            };
            serde_json::json!({"level": level, "area": f.area, "msg": f.msg})
        })
        .collect();
    serde_json::json!({
        "data": r.dir,
        "task": vln::annotations::task_dir(r.task),
        "ok": r.is_ok(),
        "errors": r.errors(),
        "warnings": r.warnings(),
        "findings": findings,
    })
}
