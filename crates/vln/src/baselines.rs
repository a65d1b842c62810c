//! Reference policies run through the real environment and scored by the
//! real evaluator: they bracket what an agent should reach.
//!
//! - `random`: 3-7 moves, each to a random unvisited neighbour.
//! - `forward`: 5 moves (R2R's mean path), each to the neighbour closest to
//!   straight ahead.
//! - `shortest-to-random`: the shortest path to a uniformly random viewpoint
//!   (knows the map, ignores the instruction).
//! - `oracle`: parses the instruction with the synthetic generator's own
//!   semantics ([`crate::synth::language`]), finds the named object on the
//!   house's semantic map and walks the shortest path to it. Only for
//!   synthetic folders (it regenerates the houses from `synth.json`).
//!
//! Low scores for the first three and a high one for the oracle show that
//! the task needs the instruction and that the instruction suffices.

use std::path::Path;

use rand::rngs::StdRng;
use serde_json::Value;

use crate::annotations::{bbox_source, load_split, Obj2Vps, Task};
use crate::env::{Episode, EpisodeSpec};
use crate::error::{Error, Result};
use crate::expert::Action;
use crate::geometry::wrap_pi;
use crate::graph::{Connectivity, ScanGraph};
use crate::metrics::ground_truth::GroundTruth;
use crate::metrics::score::{score_predictions, ScoreReport};
use crate::preds::Prediction;
use crate::synth::language::{resolve_r2r, resolve_reverie};
use crate::synth::rng::{below, mix, stream};
use crate::synth::{self, SynthWorld};
use crate::tokenizer::InstrTokenizer;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Policy {
    Random,
    Forward,
    ShortestToRandom,
    Oracle,
}

impl std::str::FromStr for Policy {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "random" => Ok(Policy::Random),
            "forward" => Ok(Policy::Forward),
            "shortest-to-random" => Ok(Policy::ShortestToRandom),
            "oracle" => Ok(Policy::Oracle),
            _ => Err(format!(
                "unknown policy {s}: expected random, forward, shortest-to-random or oracle"
            )),
        }
    }
}

impl Policy {
    pub fn name(self) -> &'static str {
        match self {
            Policy::Random => "random",
            Policy::Forward => "forward",
            Policy::ShortestToRandom => "shortest-to-random",
            Policy::Oracle => "oracle",
        }
    }
}

pub struct BaselineOutput {
    pub predictions: Vec<Prediction>,
    pub report: ScoreReport,
}

/// Moves to graph viewpoint `vp`, which must be on the map.
fn go(ep: &mut Episode, vp: usize) -> Result<()> {
    let node = ep
        .map()
        .node_of(vp)
        .ok_or_else(|| Error::not_found("map node for viewpoint", ep.graph().id(vp).to_string()))?;
    ep.step(Action::MoveTo(node))
}

fn unvisited_neighbours(ep: &Episode) -> Vec<usize> {
    let obs = ep.observe();
    obs.graph
        .neighbours(obs.vp)
        .iter()
        .map(|&(j, _)| j)
        .filter(|&j| {
            ep.map()
                .node_of(j)
                .is_none_or(|n| !ep.map().node(n).visited)
        })
        .collect()
}

/// Some ghost node's viewpoint (when every neighbour was visited).
fn any_ghost(ep: &Episode, rng: &mut StdRng) -> Option<usize> {
    let g: Vec<usize> = ep
        .map()
        .ghosts()
        .map(|i| ep.map().node(i).viewpoint)
        .collect();
    (!g.is_empty()).then(|| g[below(rng, g.len())])
}

/// Walks the graph's shortest path to `target`, one edge per action.
fn walk_to(ep: &mut Episode, graph: &ScanGraph, target: usize) -> Result<()> {
    while !ep.done() {
        let cur = ep.observe().vp;
        if cur == target {
            break;
        }
        match graph.next_hop(cur, target) {
            Some(n) => go(ep, n)?,
            None => break,
        }
    }
    Ok(())
}

/// The semantic world behind a synthetic folder.
pub fn synth_world(dir: &Path) -> Result<SynthWorld> {
    let cfg = synth::write::read_config(dir)?;
    Ok(synth::generate(&cfg))
}

/// Runs `policy` on every instruction of `task`/`split` in the dataset
/// folder `dir` and scores the trajectories.
/// `tok` is needed only when the annotation files carry no `instr_encodings`.
pub fn run_baseline(
    dir: &Path,
    task: Task,
    split: &str,
    policy: Policy,
    seed: u64,
    tok: Option<&InstrTokenizer>,
) -> Result<BaselineOutput> {
    let conn = Connectivity::new(dir.join("connectivity"))?;
    let obj2vps = match task {
        Task::Reverie => {
            let src = bbox_source(dir).ok_or_else(|| {
                Error::invalid(dir.join("REVERIE"), "BBox", "missing BBox/ or BBoxes.json")
            })?;
            Some(Obj2Vps::load(&src, None)?)
        }
        Task::R2r => None,
    };
    let data = load_split(dir, task, split, tok, obj2vps.as_ref())?;
    let world = match policy {
        Policy::Oracle => Some(synth_world(dir)?),
        _ => None,
    };
    let mut preds = Vec::with_capacity(data.items.len());
    for item in &data.items {
        let spec = EpisodeSpec {
            instr_id: item.instr_id.clone(),
            scan: item.scan.clone(),
            start: item.path[0].clone(),
            heading: item.heading,
            path: item.path.clone(),
            goals: item.goals.clone(),
        };
        let mut ep = Episode::new(&conn, spec)?;
        let graph = ep.graph().clone();
        let mut rng = stream(
            seed,
            20 + policy as u64,
            mix(item.instr_id.bytes().fold(0, |h, b| mix(h ^ b as u64))),
        );
        let mut pred_obj = None;
        match policy {
            Policy::Random => {
                for _ in 0..3 + below(&mut rng, 5) {
                    let n = unvisited_neighbours(&ep);
                    let next = if n.is_empty() {
                        any_ghost(&ep, &mut rng)
                    } else {
                        Some(n[below(&mut rng, n.len())])
                    };
                    match next {
                        Some(v) if !ep.done() => go(&mut ep, v)?,
                        _ => break,
                    }
                }
            }
            Policy::Forward => {
                for _ in 0..5 {
                    let obs = ep.observe();
                    let n = unvisited_neighbours(&ep);
                    let best = obs
                        .candidates
                        .iter()
                        .filter(|c| n.contains(&c.viewpoint))
                        .min_by(|a, b| {
                            wrap_pi(a.heading - obs.heading)
                                .abs()
                                .total_cmp(&wrap_pi(b.heading - obs.heading).abs())
                        })
                        .map(|c| c.viewpoint);
                    match best.or_else(|| any_ghost(&ep, &mut rng)) {
                        Some(v) if !ep.done() => go(&mut ep, v)?,
                        _ => break,
                    }
                }
            }
            Policy::ShortestToRandom => {
                let target = below(&mut rng, graph.len());
                walk_to(&mut ep, &graph, target)?;
            }
            Policy::Oracle => {
                let world = world.as_ref().expect("loaded for the oracle");
                let house = world.house(&item.scan).ok_or_else(|| {
                    Error::invalid(dir.join("synth.json"), &item.scan, "scan not in the regenerated synthetic world (folder edited or not synthetic)")
                })?;
                let start = ep.observe().vp;
                let goal_vp: Option<String> = match task {
                    Task::R2r => resolve_r2r(house, &item.instruction)
                        .map(|v| house.viewpoints[v].id.clone()),
                    Task::Reverie => resolve_reverie(house, &item.instruction).and_then(|o| {
                        pred_obj = Some(house.objects[o].id.to_string());
                        // The nearest viewpoint from which the object is visible.
                        let vps = &synth::paths::obj2vps(house)[o];
                        vps.iter()
                            .filter_map(|&v| graph.index_of(&house.viewpoints[v].id))
                            .min_by(|&a, &b| {
                                graph
                                    .distance(start, a)
                                    .total_cmp(&graph.distance(start, b))
                            })
                            .map(|g| graph.id(g).to_string())
                    }),
                };
                if let Some(g) = goal_vp.and_then(|g| graph.index_of(&g)) {
                    walk_to(&mut ep, &graph, g)?;
                }
            }
        }
        ep.step(Action::Stop)?;
        preds.push(ep.prediction(pred_obj));
    }
    let gt = GroundTruth::load(task, &data.file)?;
    let report = score_predictions(&gt, &conn, obj2vps.as_ref(), &preds)?;
    Ok(BaselineOutput {
        predictions: preds,
        report,
    })
}

/// A markdown table row of the headline metrics.
pub fn summary_row(policy: Policy, task: Task, report: &ScoreReport) -> String {
    let m = report.means_json();
    let f = |k: &str| m.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    match task {
        Task::R2r => format!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
            policy.name(),
            f("sr"),
            f("osr"),
            f("spl"),
            f("ne"),
            f("tl")
        ),
        Task::Reverie => format!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
            policy.name(),
            f("sr"),
            f("osr"),
            f("spl"),
            f("rgs"),
            f("tl")
        ),
    }
}
