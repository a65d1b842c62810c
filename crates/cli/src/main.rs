//! The `cosmo` binary: parses arguments and calls the libraries; no logic of its own.
//!
//! One module per subcommand (`info`, `score`, `demo`, `train`, `eval`, ...),
//! each an `Args` struct (clap) and a `run` function; the shared dataset
//! options are in `args`. `cosmo --help` lists the subcommands, and
//! `cosmo demo` runs the whole job (synthetic world, training, comparison).

use clap::{Parser, Subcommand};

mod alloc;
mod args;
mod baseline;
mod data;
mod env_cmd;
mod report;
mod score;
mod synth;
mod viz;

mod bench;
mod curves;
mod demo;
mod eval;
mod experiment;
mod info;
mod outputs;
mod pretrain;
mod train;

#[derive(Parser)]
#[command(
    name = "cosmo",
    version,
    about = "Low-cost vision-and-language navigation (COSMO, DUET) in Rust"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Parameters and MACs of a model on the paper's probe.
    Info(info::Args),
    /// Score predictions with the standard R2R / REVERIE metrics.
    Score(score::Args),
    /// Inspect the navigation environment (candidates, ...).
    Env(env_cmd::Args),
    /// Draw one episode from above: ground truth, the agent's path, metrics, instruction (PNG/SVG).
    Viz(viz::Args),
    /// Static HTML report: summary, breakdowns by instruction/path length, best and worst maps.
    Report(report::Args),
    /// Generate a synthetic dataset folder (houses, features, R2R/REVERIE instructions).
    Synth(synth::Args),
    /// Run a reference policy (random, forward, shortest-to-random, oracle) and score it.
    Baseline(baseline::Args),
    /// Dataset tools: `data check` validates a dataset folder.
    Data(data::Args),
    /// The main job: synthetic world, DAgger fine-tuning, COSMO vs DUET vs baselines on unseen houses.
    Demo(demo::Args),
    /// Pretraining + DAgger fine-tuning from a run preset (TOML); a used run folder needs --resume or --force.
    Train(train::Args),
    /// The pretraining phase alone (MLM, SAP).
    Pretrain(pretrain::Args),
    /// Greedy evaluation of a checkpoint; --out writes official-format predictions.
    Eval(eval::Args),
    /// A grid of runs: variants x seeds of a preset, resumable, with mean +- std tables and curves.
    Experiment(experiment::Args),
    /// Medians of text encoding, navigation and training steps (`--json`, `--out` for bench/torch).
    Bench(bench::Args),
}

fn main() -> anyhow::Result<()> {
    alloc::tune();
    let cli = Cli::parse();
    let done = match cli.command {
        Command::Info(args) => info::run(args),
        Command::Score(a) => score::run(a),
        Command::Env(a) => env_cmd::run(a),
        Command::Viz(a) => viz::run(a),
        Command::Report(a) => report::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Baseline(a) => baseline::run(a),
        Command::Data(a) => data::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Train(a) => train::run(a),
        Command::Pretrain(a) => pretrain::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Experiment(a) => experiment::run(a),
    };
    cosmo::device::settle();
    done
}

#[cfg(test)]
mod tests {
    #[test]
    fn cli_is_well_formed() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
