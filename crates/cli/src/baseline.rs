//! `cosmo baseline`: reference policies (random, forward, shortest-to-random,
//! oracle) on a dataset split, scored by the standard evaluator.

use std::path::PathBuf;

use vln::baselines::{run_baseline, summary_row, Policy};
use vln::metrics::ground_truth::Task;
use vln::preds::write_official;
use vln::tokenizer::InstrTokenizer;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum TaskArg {
    R2r,
    Reverie,
}

#[derive(clap::Args)]
pub struct Args {
    /// random | forward | shortest-to-random | oracle
    #[arg(long)]
    policy: Policy,
    /// Dataset folder (layout of `cosmo data check`).
    #[arg(long)]
    data: PathBuf,
    #[arg(long, default_value = "val_unseen")]
    split: String,
    #[arg(long, value_enum, default_value_t = TaskArg::R2r)]
    task: TaskArg,
    /// Write the trajectories here (official format; never one of the inputs).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// BERT vocabulary, needed only if the annotations carry no instr_encodings.
    #[arg(long)]
    vocab: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (task, files_task) = match a.task {
        TaskArg::R2r => (Task::R2r, vln::annotations::Task::R2r),
        TaskArg::Reverie => (Task::Reverie, vln::annotations::Task::Reverie),
    };
    if let Some(out) = &a.out {
        let ann = vln::annotations::annotation_file(&a.data, files_task, &a.split);
        let mut inputs: Vec<(&str, &std::path::Path)> = Vec::new();
        inputs.extend(ann.as_deref().map(|p| ("the --split annotations", p)));
        inputs.extend(a.vocab.as_deref().map(|p| ("--vocab", p)));
        crate::outputs::not_an_input("--out", out, &inputs)?;
    }
    let tok = a
        .vocab
        .as_ref()
        .map(InstrTokenizer::from_vocab)
        .transpose()?;
    let out = run_baseline(&a.data, task, &a.split, a.policy, a.seed, tok.as_ref())?;
    if let Some(p) = &a.out {
        write_official(p, &out.predictions)?;
    }
    match task {
        Task::R2r => println!("| policy | SR | OSR | SPL | NE | TL |\n|---|---|---|---|---|---|"),
        Task::Reverie => {
            println!("| policy | SR | OSR | SPL | RGS | TL |\n|---|---|---|---|---|---|")
        }
    }
    println!("{}", summary_row(a.policy, task, &out.report));
    println!("{}", out.report.means_json());
    if !out.report.errors.is_empty() {
        anyhow::bail!(
            "{} predictions could not be scored",
            out.report.errors.len()
        );
    }
    Ok(())
}
