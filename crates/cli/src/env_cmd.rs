//! `cosmo env ...`: inspect the navigation environment.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;
use vln::graph::Connectivity;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: EnvCommand,
}

#[derive(clap::Subcommand)]
enum EnvCommand {
    /// Panorama candidates (navigable neighbours) of every viewpoint of a scan.
    Candidates(CandidatesArgs),
}

#[derive(clap::Args)]
struct CandidatesArgs {
    /// Directory of <scan>_connectivity.json files.
    #[arg(long)]
    connectivity: PathBuf,
    #[arg(long)]
    scan: String,
    /// Print JSON (the default output is one line per candidate).
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Row<'a> {
    viewpoint: &'a str,
    view_index: usize,
    heading: f64,
    elevation: f64,
    distance: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        EnvCommand::Candidates(a) => candidates(a),
    }
}

fn candidates(a: CandidatesArgs) -> anyhow::Result<()> {
    let graph = Connectivity::new(&a.connectivity)?.scan(&a.scan)?;
    let mut out: BTreeMap<&str, Vec<Row>> = BTreeMap::new();
    for i in 0..graph.len() {
        let rows = graph
            .candidates(i)
            .iter()
            .map(|c| Row { viewpoint: graph.id(c.viewpoint), view_index: c.view_index, heading: c.heading, elevation: c.elevation, distance: c.distance })
            .collect();
        out.insert(graph.id(i), rows);
    }
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        for (vp, rows) in &out {
            for r in rows {
                println!("{vp} -> {} view {:2} heading {:.4} elevation {:.4} distance {:.3}", r.viewpoint, r.view_index, r.heading, r.elevation, r.distance);
            }
        }
    }
    Ok(())
}
