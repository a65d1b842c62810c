//! `cosmo env ...`: inspect the navigation environment.

use std::collections::BTreeMap;
use std::io::Write;

use serde::Serialize;
use vln::graph::Connectivity;

use crate::args::GraphArgs;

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
    #[command(flatten)]
    data: GraphArgs,
    /// Scan (house) id, e.g. 8194nk5LbLH.
    #[arg(long)]
    scan: String,
    /// Print one JSON object {viewpoint: [candidate, ...]} (the default
    /// output is one line per candidate).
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
    let graph = Connectivity::new(a.data.connectivity()?)?.scan(&a.scan)?;
    let mut out: BTreeMap<&str, Vec<Row>> = BTreeMap::new();
    for i in 0..graph.len() {
        let rows = graph
            .candidates(i)
            .iter()
            .map(|c| Row {
                viewpoint: graph.id(c.viewpoint),
                view_index: c.view_index,
                heading: c.heading,
                elevation: c.elevation,
                distance: c.distance,
            })
            .collect();
        out.insert(graph.id(i), rows);
    }
    let mut w = std::io::BufWriter::new(std::io::stdout().lock());
    let res = if a.json {
        serde_json::to_writer(&mut w, &out)
            .map_err(std::io::Error::from)
            .and_then(|_| writeln!(w))
    } else {
        out.iter()
            .flat_map(|(vp, rows)| rows.iter().map(move |r| (vp, r)))
            .try_for_each(|(vp, r)| {
                writeln!(
                    w,
                    "{vp} -> {} view {:2} heading {:.4} elevation {:.4} distance {:.3}",
                    r.viewpoint, r.view_index, r.heading, r.elevation, r.distance
                )
            })
    };
    match res.and_then(|_| w.flush()) {
        // A closed pipe (e.g. `| head`) is not an error.
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}
