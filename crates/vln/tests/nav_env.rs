//! Environment, topological map and expert: map distances against an
//! independent Floyd-Warshall over the observed edges, expert rollouts
//! reaching every fixture goal, action budget and episode ends.

use std::sync::Arc;

use nav_common::fixtures;
use vln::env::{Episode, EpisodeSpec, NavEnv, Status, MAX_ACTIONS};
use vln::expert::Action;
use vln::graph::{Connectivity, ScanGraph};
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::score_predictions;
use vln::topo::TopoMap;

mod nav_common;

fn conn() -> Connectivity {
    Connectivity::new(fixtures().join("connectivity")).unwrap()
}

fn specs(gt: &GroundTruth) -> Vec<EpisodeSpec> {
    let mut ids: Vec<&String> = gt.items.keys().collect();
    ids.sort();
    ids.iter()
        .map(|id| {
            let g = &gt.items[*id];
            EpisodeSpec {
                instr_id: (*id).clone(),
                scan: g.scan.clone(),
                start: g.path[0].clone(),
                heading: 1.0,
                path: g.path.clone(),
                goals: vec![g.path.last().unwrap().clone()],
            }
        })
        .collect()
}

#[test]
fn expert_rollouts_reach_every_goal() {
    let conn = conn();
    let gt = GroundTruth::load(
        Task::R2r,
        &fixtures().join("r2r/R2R_val_unseen_subset.json"),
    )
    .unwrap();
    let mut env = NavEnv::new(&conn, specs(&gt)).unwrap();
    let mut rounds = 0;
    while !env.all_done() {
        let a = env.expert_actions();
        env.step(&a).unwrap();
        rounds += 1;
        assert!(rounds <= MAX_ACTIONS + 1);
    }
    let preds: Vec<_> = env
        .episodes()
        .iter()
        .map(|e| {
            assert_eq!(e.status(), Status::Stopped, "{}", e.spec.instr_id);
            let last = e.trajectory().last().unwrap().0;
            assert_eq!(e.graph().id(last), e.spec.goals[0]);
            e.prediction(None)
        })
        .collect();
    let rep = score_predictions(&gt, &conn, None, &preds).unwrap();
    assert!(rep.errors.is_empty(), "{:?}", rep.errors);
    let m = rep.means_json();
    assert_eq!(m["sr"].as_f64().unwrap(), 100.0);
    // The expert walks shortest paths: SPL is 100 up to the GT paths that are not shortest.
    assert!(m["spl"].as_f64().unwrap() > 99.0, "{m}");
    assert!(m["ne"].as_f64().unwrap() == 0.0);
}

/// Independent map-graph distances: Floyd-Warshall over the edges observed
/// from visited nodes.
fn observed_floyd(g: &ScanGraph, map: &TopoMap) -> Vec<Vec<f64>> {
    let n = map.len();
    let mut d = vec![vec![f64::INFINITY; n]; n];
    for i in 0..n {
        d[i][i] = 0.0;
    }
    for i in 0..n {
        if map.node(i).visited {
            for j in 0..n {
                let (a, b) = (map.node(i).viewpoint, map.node(j).viewpoint);
                if g.is_edge(a, b) {
                    d[i][j] = g.euclidean(a, b);
                    d[j][i] = d[i][j];
                }
            }
        }
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                if d[i][k] + d[k][j] < d[i][j] {
                    d[i][j] = d[i][k] + d[k][j];
                }
            }
        }
    }
    d
}

#[test]
fn random_policy_maps_match_oracle() {
    let conn = conn();
    let mut seed = 12345u64;
    let mut rnd = |n: usize| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) % n as u64) as usize
    };
    let mut episodes = 0;
    for scan in conn.scans().unwrap() {
        let g = conn.scan(&scan).unwrap();
        for trial in 0..6 {
            let start = g.id((trial * 7919) % g.len()).to_string();
            let spec = EpisodeSpec {
                instr_id: format!("{scan}_{trial}"),
                scan: scan.clone(),
                start,
                heading: 0.3,
                path: vec![],
                goals: vec![],
            };
            let mut ep = Episode::new(&conn, spec).unwrap();
            while !ep.done() {
                let map = ep.map();
                let cur = map.current();
                let target = loop {
                    let t = rnd(map.len());
                    if t != cur {
                        break t;
                    }
                };
                let before = ep.trajectory().len();
                let want_path = map.path(cur, target);
                ep.step(Action::MoveTo(target)).unwrap();
                let traj = ep.trajectory();
                // Intermediate viewpoints recorded; heading = last edge's heading.
                assert_eq!(traj.len() - before, want_path.len() - 1);
                let (a, b) = (traj[traj.len() - 2].0, traj[traj.len() - 1].0);
                assert!(g.is_edge(a, b));
                assert!((traj.last().unwrap().1 - g.direction(a, b).0).abs() < 1e-12);
                assert_eq!(ep.observe().heading, traj.last().unwrap().1);
            }
            assert!(ep.actions_taken() <= MAX_ACTIONS);
            assert!(ep.status() == Status::OutOfActions || ep.status() == Status::Exhausted);
            if ep.status() == Status::Exhausted {
                assert!(!ep.map().has_ghosts());
            }
            let map = ep.map();
            let d = observed_floyd(&g, map);
            for i in 0..map.len() {
                for j in 0..map.len() {
                    assert!(
                        (map.distance(i, j) - d[i][j]).abs() < 1e-9,
                        "{scan}: {i} {j}"
                    );
                    let p = map.path(i, j);
                    let len: f64 = p
                        .windows(2)
                        .map(|w| g.euclidean(map.node(w[0]).viewpoint, map.node(w[1]).viewpoint))
                        .sum();
                    assert!((len - d[i][j]).abs() < 1e-9);
                    assert_eq!(map.steps(i, j), p.len() - 1);
                }
            }
            // Ghosts: seen from exactly the visited nodes adjacent to them, through the candidate's view.
            for k in map.ghosts() {
                let mut want: Vec<(usize, usize)> = (0..map.len())
                    .filter(|&v| map.node(v).visited)
                    .filter_map(|v| {
                        g.candidates(map.node(v).viewpoint)
                            .iter()
                            .find(|c| c.viewpoint == map.node(k).viewpoint)
                            .map(|c| (v, c.view_index))
                    })
                    .collect();
                let mut got = map.node(k).seen_from.clone();
                want.sort();
                got.sort();
                assert_eq!(got, want);
                assert_eq!(map.node(k).step, 0);
            }
            // The map holds exactly the visited nodes and their neighbours.
            for i in 0..map.len() {
                if map.node(i).visited {
                    for &(nb, _) in g.neighbours(map.node(i).viewpoint) {
                        assert!(map.node_of(nb).is_some());
                    }
                    assert!(map.node(i).step >= 1);
                }
            }
            let pf = map.position_features(0.3, 0.0);
            let c = map.current();
            assert!(
                (pf[c][0] - (-0.3f64).sin() as f32).abs() < 1e-6
                    && pf[c][4] == 0.0
                    && pf[c][5] == 0.0
                    && pf[c][6] == 0.0
            );
            for i in 0..map.len() {
                assert!((pf[i][5] - (map.distance(c, i) / 30.0) as f32).abs() < 1e-6);
                assert!((pf[i][6] - map.steps(c, i) as f32 / 10.0).abs() < 1e-6);
            }
            assert_eq!(map.pair_distances().len(), map.len() * map.len());
            episodes += 1;
        }
    }
    assert_eq!(episodes, 24);
}

#[test]
fn exhaustion_stop_and_bad_actions() {
    use vln::graph::NodeSpec;
    let p = |id: &str, x: f64| NodeSpec {
        id: id.into(),
        position: [x, 0.0, 0.0],
        height: 1.5,
    };
    let g = Arc::new(ScanGraph::build("two", vec![p("a", 0.0), p("b", 2.0)], &[(0, 1)]).unwrap());
    let mut map = TopoMap::new(g.clone(), 0);
    assert_eq!(map.ghosts().collect::<Vec<_>>(), vec![1]);
    assert_eq!(map.node(1).seen_from, vec![(0, 15)]);
    map.visit(1, 2);
    assert!(!map.has_ghosts() && map.node(1).step == 2 && map.current() == 1);

    let conn = conn();
    let scan = conn.scans().unwrap()[0].clone();
    let gr = conn.scan(&scan).unwrap();
    let spec = EpisodeSpec {
        instr_id: "x".into(),
        scan: scan.clone(),
        start: gr.id(0).into(),
        heading: 0.0,
        path: vec![],
        goals: vec![gr.id(0).into()],
    };
    let mut ep = Episode::new(&conn, spec.clone()).unwrap();
    assert_eq!(ep.expert(), Action::Stop, "already at the goal");
    assert!(
        ep.step(Action::MoveTo(0)).is_err(),
        "moving to the current node"
    );
    assert!(ep.step(Action::MoveTo(10_000)).is_err());
    ep.step(Action::Stop).unwrap();
    assert_eq!(ep.status(), Status::Stopped);
    ep.step(Action::MoveTo(1)).unwrap();
    assert_eq!(ep.trajectory().len(), 1, "finished episodes ignore actions");
    let mut bad = spec;
    bad.start = "nope".into();
    let e = Episode::new(&conn, bad).unwrap_err().to_string();
    assert!(e.contains("nope") && e.contains(&scan), "{e}");
}

/// DUET's end rule: a finished episode walks back to a visited node along
/// the map's shortest path, recorded viewpoint by viewpoint, spending no
/// action; an unfinished episode or an unvisited node is refused.
#[test]
fn finished_episode_walks_back_to_a_visited_node() {
    let conn = conn();
    let gt = GroundTruth::load(
        Task::R2r,
        &fixtures().join("r2r/R2R_val_unseen_subset.json"),
    )
    .unwrap();
    let spec = specs(&gt)
        .into_iter()
        .find(|s| s.path.len() >= 4)
        .expect("a path of three moves");
    let mut env = NavEnv::new(&conn, vec![spec.clone()]).unwrap();
    for _ in 0..3 {
        let a = env.expert_actions();
        assert_ne!(a[0], Action::Stop);
        env.step(&a).unwrap();
    }
    let e = env.episode(0);
    let start_node = e
        .map()
        .node_of(e.graph().index_of(&spec.start).unwrap())
        .unwrap();
    let ghost = e.map().ghosts().next().expect("a ghost node");
    assert!(env.end_at(0, start_node).is_err(), "episode still running");
    env.step(&[Action::Stop]).unwrap();
    assert!(env.end_at(0, ghost).is_err(), "never visited");
    let before: Vec<usize> = env.episode(0).trajectory().iter().map(|t| t.0).collect();
    let actions = env.episode(0).actions_taken();
    env.end_at(0, start_node).unwrap();
    let e = env.episode(0);
    let after: Vec<usize> = e.trajectory().iter().map(|t| t.0).collect();
    assert_eq!(&after[..before.len()], &before[..]);
    // Back along the same three edges (the shortest way on this map).
    let back: Vec<usize> = before.iter().rev().copied().collect();
    assert_eq!(&after[before.len() - 1..], &back[..]);
    assert_eq!(e.actions_taken(), actions);
    assert_eq!(e.map().current(), start_node);
    // Each point of the walk faces along the edge just travelled.
    for (k, w) in after.windows(2).enumerate().skip(before.len() - 1) {
        let h = e.trajectory()[k + 1].1;
        assert!((h - e.graph().direction(w[0], w[1]).0).abs() < 1e-12);
    }
}
