//! Navigation-core benchmark on the real data (COSMO_DATA, default
//! ../shared/data from the workspace root): candidates for every viewpoint
//! of the 90 scans, scoring the 2,349 R2R val_unseen shortest-agent
//! predictions, environment steps for a batch of 64 agents, and building a
//! batch of 8 agents' step inputs with 768-d features (`vln::batch`, what
//! a training or evaluation step pays on the host before the network).
//! Single-threaded; medians over repeats. Run: `cargo bench -p vln --bench env`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use vln::batch::{step_inputs, EpisodeMemory, PanoOrder, PanoRow};
use vln::env::{EpisodeSpec, NavEnv};
use vln::expert::Action;
use vln::geometry::compute_candidates;
use vln::graph::Connectivity;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::score_predictions;
use vln::preds::read_predictions;

fn data() -> PathBuf {
    let p = std::env::var_os("COSMO_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| "../shared/data".into());
    if p.is_relative() {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(p)
    } else {
        p
    }
}

fn median(mut f: impl FnMut() -> usize, reps: usize) -> (Duration, usize) {
    let mut times = Vec::with_capacity(reps);
    let mut n = 0;
    for _ in 0..reps {
        let t = Instant::now();
        n = std::hint::black_box(f());
        times.push(t.elapsed());
    }
    times.sort();
    (times[reps / 2], n)
}

fn main() {
    let root = data();
    let conn = Connectivity::new(root.join("matterport/connectivity")).expect("connectivity dir");
    let scans = conn.scans().unwrap();
    let t = Instant::now();
    for s in &scans {
        conn.scan(s).unwrap();
    }
    println!(
        "load + all-pairs shortest paths, {} scans (1 thread): {:.1} ms",
        scans.len(),
        t.elapsed().as_secs_f64() * 1e3
    );
    let graphs: Vec<_> = scans.iter().map(|s| conn.scan(s).unwrap()).collect();

    let (dt, n) = median(
        || {
            graphs
                .iter()
                .map(|g| {
                    (0..g.len())
                        .map(|i| {
                            let near = g.neighbours(i).iter().map(|&(j, _)| (j, g.position(j)));
                            compute_candidates(g.position(i), near).len()
                        })
                        .sum::<usize>()
                })
                .sum()
        },
        11,
    );
    let vps: usize = graphs.iter().map(|g| g.len()).sum();
    println!(
        "candidates for all {vps} viewpoints ({n} candidates): {:.2} ms median of 11",
        dt.as_secs_f64() * 1e3
    );

    let gt = GroundTruth::load(Task::R2r, &root.join("R2R/R2R_val_unseen.json")).unwrap();
    let t = Instant::now();
    let preds = read_predictions(&root.join("R2R/val_unseen_shortest_agent.json")).unwrap();
    println!(
        "parse {} predictions: {:.1} ms",
        preds.len(),
        t.elapsed().as_secs_f64() * 1e3
    );
    let (dt, n) = median(
        || {
            score_predictions(&gt, &conn, None, &preds)
                .unwrap()
                .items
                .len()
        },
        21,
    );
    println!(
        "score {n} R2R val_unseen predictions (graphs loaded): {:.2} ms median of 21",
        dt.as_secs_f64() * 1e3
    );

    let mut ids: Vec<&String> = gt.items.keys().collect();
    ids.sort();
    let specs: Vec<EpisodeSpec> = ids
        .iter()
        .step_by(ids.len() / 64)
        .take(64)
        .map(|id| {
            let g = &gt.items[*id];
            EpisodeSpec {
                instr_id: (*id).clone(),
                scan: g.scan.clone(),
                start: g.path[0].clone(),
                heading: 0.0,
                path: g.path.clone(),
                goals: vec![g.path.last().unwrap().clone()],
            }
        })
        .collect();
    for (name, policy) in [
        ("expert", 0u8),
        ("explore (farthest-first ghost, runs to 15 actions)", 1),
    ] {
        let (dt, steps) = median(
            || {
                let mut env = NavEnv::new(&conn, specs.clone()).unwrap();
                let mut steps = 0;
                while !env.all_done() {
                    let actions: Vec<Action> = match policy {
                        0 => env.expert_actions(),
                        _ => env
                            .episodes()
                            .iter()
                            .map(|e| {
                                let m = e.map();
                                m.ghosts()
                                    .max_by(|&a, &b| {
                                        m.distance(m.current(), a)
                                            .total_cmp(&m.distance(m.current(), b))
                                    })
                                    .map_or(Action::Stop, Action::MoveTo)
                            })
                            .collect(),
                    };
                    // What a trainer reads per step: observations and map features.
                    for o in env.observe() {
                        std::hint::black_box(o.map.position_features(o.heading, o.elevation));
                        std::hint::black_box(o.map.pair_distances());
                    }
                    env.step(&actions).unwrap();
                    steps += 1;
                }
                steps
            },
            11,
        );
        println!(
            "env batch of 64, {name}: {steps} batch steps in {:.2} ms = {:.1} us per batch step ({:.0} agent-steps/s), incl. observe + map features; median of 11",
            dt.as_secs_f64() * 1e3,
            dt.as_secs_f64() * 1e6 / steps as f64,
            64.0 * steps as f64 / dt.as_secs_f64()
        );
    }

    // Step inputs for 8 expert agents, 768-d features from a pool of
    // distinct buffers (as a feature cache hands out).
    let pool: Vec<Vec<f32>> = (0..64)
        .map(|k| (0..36 * 768).map(|i| ((i * 31 + k) % 97) as f32).collect())
        .collect();
    for order in [PanoOrder::Views, PanoOrder::CandidatesFirst] {
        let (dt, steps) = median(
            || {
                let mut env = NavEnv::new(&conn, specs[..8].to_vec()).unwrap();
                let mut memory = vec![EpisodeMemory::default(); 8];
                let mut steps = 0;
                while !env.all_done() {
                    let obs = env.observe();
                    let rows: Vec<PanoRow<'_>> = (0..8)
                        .map(|r| PanoRow {
                            views: &pool[(r * 7 + steps) % 64],
                            objects: None,
                        })
                        .collect();
                    let inputs =
                        step_inputs(order, &obs, &rows, 768, &mut memory, steps + 1, 99).unwrap();
                    std::hint::black_box(inputs);
                    drop(obs);
                    env.step(&env.expert_actions()).unwrap();
                    steps += 1;
                }
                steps
            },
            11,
        );
        println!(
            "step inputs, batch of 8 expert agents, 768-d features, {order:?} order: {:.1} us per batch step (incl. env observe + step); median of 11",
            dt.as_secs_f64() * 1e6 / steps as f64
        );
    }
}
