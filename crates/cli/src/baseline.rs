//! `cosmo baseline`: reference policies (random, forward, shortest-to-random,
//! oracle) on a dataset split, scored by the standard evaluator.

use std::path::PathBuf;

use vln::baselines::{run_baseline, summary_row, Policy};
use vln::metrics::ground_truth::Task;
use vln::preds::write_official;
use vln::tokenizer::InstrTokenizer;

use crate::args::{DataDir, TaskArg};

/// The reference policies (`vln::baselines`).
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum PolicyArg {
    /// 3-7 moves, each to a random unvisited neighbour.
    Random,
    /// 5 moves, each to the neighbour closest to straight ahead.
    Forward,
    /// The shortest path to a uniformly random viewpoint (knows the map,
    /// ignores the instruction).
    ShortestToRandom,
    /// Reads the instruction with the generator's own semantics and walks
    /// to the named object (synthetic folders only).
    Oracle,
}

impl From<PolicyArg> for Policy {
    fn from(p: PolicyArg) -> Self {
        match p {
            PolicyArg::Random => Policy::Random,
            PolicyArg::Forward => Policy::Forward,
            PolicyArg::ShortestToRandom => Policy::ShortestToRandom,
            PolicyArg::Oracle => Policy::Oracle,
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// The reference policy to run.
    #[arg(long, value_enum)]
    policy: PolicyArg,
    #[command(flatten)]
    data: DataDir,
    /// The split to run on (its annotation file in --data).
    #[arg(long, value_name = "SPLIT", default_value = "val_unseen")]
    split: String,
    /// Benchmark: which annotations to run and which metrics to report.
    #[arg(long, value_enum, default_value_t = TaskArg::R2r)]
    task: TaskArg,
    /// Write the trajectories here (official format; never one of the inputs).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Seed of the random policies.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// BERT vocabulary, needed only if the annotations carry no instr_encodings.
    #[arg(long, value_name = "FILE")]
    vocab: Option<PathBuf>,
    /// Print only the JSON line of means (without --json the table comes
    /// first and the same JSON object is still the last stdout line).
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let task = Task::from(a.task);
    let policy = Policy::from(a.policy);
    let data = &a.data.data;
    if let Some(out) = &a.out {
        let ann = vln::annotations::annotation_file(data, task, &a.split);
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
    let out = run_baseline(data, task, &a.split, policy, a.seed, tok.as_ref())?;
    if let Some(p) = &a.out {
        write_official(p, &out.predictions)?;
    }
    if !a.json {
        match task {
            Task::R2r => {
                println!("| policy | SR | OSR | SPL | NE | TL |\n|---|---|---|---|---|---|")
            }
            Task::Reverie => {
                println!("| policy | SR | OSR | SPL | RGS | TL |\n|---|---|---|---|---|---|")
            }
        }
        println!("{}", summary_row(policy, task, &out.report));
    }
    println!("{}", out.report.means_json());
    if !out.report.errors.is_empty() {
        anyhow::bail!(
            "{} predictions could not be scored",
            out.report.errors.len()
        );
    }
    Ok(())
}
