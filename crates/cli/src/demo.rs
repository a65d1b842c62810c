//! `cosmo demo`: synthetic world -> DAgger fine-tune (pretraining if the
//! presets enable it) -> greedy
//! evaluation on unseen houses, COSMO beside DUET and the baselines. The
//! last stdout line is one JSON object for scripts.

use std::path::PathBuf;

use cosmo::train::demo::{run_demo, DemoOptions};

use crate::curves::draw_run_curves;

#[derive(clap::Args)]
pub struct Args {
    /// Runs folder: each agent's run (checkpoints, log, pictures; the world
    /// under OUT/demo_cosmo/world) goes to OUT/<run.name>, OUT/demo_cosmo and
    /// OUT/demo_duet, the naming of `cosmo train --out OUT` [default:
    /// runs/demo, with --quick runs/demo-quick]. Agents' runs already in it
    /// are refused unless --force.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// A tiny world and a few steps (under a minute): a smoke test.
    #[arg(long)]
    pub quick: bool,
    /// Overwrite: delete the agents' earlier runs in --out and start over.
    #[arg(long)]
    pub force: bool,
    /// No progress output on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Train COSMO, then DUET (by default they train side by side, each on
    /// about one core; the results are the same either way).
    #[arg(long)]
    pub sequential: bool,
    /// Print only the JSON line (without --json the tables come first and
    /// the same JSON object is still the last stdout line).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub device: crate::args::DeviceArg,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    a.device.open()?;
    let default = if a.quick {
        "runs/demo-quick"
    } else {
        "runs/demo"
    };
    let rep = run_demo(&DemoOptions {
        out_dir: a.out.unwrap_or_else(|| PathBuf::from(default)),
        quick: a.quick,
        quiet: a.quiet,
        sequential: a.sequential,
        force: a.force,
        device: a.device.device.unwrap_or_default(),
    })?;
    let mut pictures = Vec::new();
    for agent in [&rep.cosmo, &rep.duet] {
        pictures.extend(draw_run_curves(&agent.outcome.log_path, &agent.row.name)?);
    }
    if a.json {
        println!("{}", rep.json());
        return Ok(());
    }
    println!("{}", rep.table());
    for (name, agent) in [("COSMO", &rep.cosmo), ("DUET", &rep.duet)] {
        println!(
            "{name}: {} parameters; fine-tuning {:.1} episodes/s ({:.0} s), evaluation {:.1} episodes/s",
            agent.params, agent.train_samples_per_s, agent.outcome.finetune.seconds, agent.eval_episodes_per_s
        );
    }
    println!("world: {}", rep.world_dir.display());
    for p in &pictures {
        println!("picture: {}", p.display());
    }
    println!("{}", rep.json());
    Ok(())
}
