//! The `cosmo` binary: parses arguments and calls the libraries; no logic of its own.

use clap::{Parser, Subcommand};

mod env_cmd;
mod score;

mod info;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "cosmo", version, about = "Low-cost vision-and-language navigation (COSMO, DUET) in Rust")]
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
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info(args) => info::run(args),
        Command::Score(a) => score::run(a),
        Command::Env(a) => env_cmd::run(a),
    }
}
