//! `cosmo data check`: validate a dataset folder (layout in `vln::check`).

use std::path::PathBuf;

use clap::{Subcommand, ValueEnum};
use vln::annotations::Task;
use vln::check::{check_dataset, CheckOptions};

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

#[derive(Clone, Copy, ValueEnum)]
enum TaskArg {
    R2r,
    Reverie,
}

#[derive(clap::Args)]
struct CheckArgs {
    #[arg(long, value_enum)]
    task: TaskArg,
    /// Dataset folder (connectivity/, R2R/, REVERIE/, features/).
    #[arg(long)]
    data: PathBuf,
    /// Splits to check, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "train,val_seen,val_unseen,test"
    )]
    splits: Vec<String>,
    /// BERT vocab.txt or tokenizer.json to check raw instructions against.
    #[arg(long)]
    vocab: Option<PathBuf>,
    /// Feature datasets to decode fully (presence of every key is always checked).
    #[arg(long, default_value_t = 50)]
    decode: usize,
    /// Decode every feature dataset.
    #[arg(long)]
    full: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        DataCmd::Check(a) => {
            let task = match a.task {
                TaskArg::R2r => Task::R2r,
                TaskArg::Reverie => Task::Reverie,
            };
            let opts = CheckOptions {
                splits: a.splits,
                vocab: a.vocab,
                decode: if a.full { usize::MAX } else { a.decode },
                ..CheckOptions::new(task)
            };
            let report = check_dataset(&a.data, &opts);
            print!("{}", report.render());
            if !report.is_ok() {
                anyhow::bail!(
                    "{}: {} problem(s) would stop a run",
                    a.data.display(),
                    report.errors()
                );
            }
            Ok(())
        }
    }
}
