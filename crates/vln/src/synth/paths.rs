//! Sampling ground-truth paths: shortest paths of 4-6 edges (~10 m), as R2R's
//! are, that end where the instruction can say to stop.

use rand::rngs::StdRng;

use super::house::House;
use super::language::{r2r_instruction, reverie_instruction, stop_objects};
use super::render::seen_objects;
use super::rng::{below, pick, uniform};

pub const MIN_EDGES: usize = 4;
pub const MAX_EDGES: usize = 6;
const MIN_LEN: f64 = 6.0;
const MAX_LEN: f64 = 16.0;

/// Single-source shortest paths (Dijkstra on a small graph).
pub fn dijkstra(house: &House, src: usize) -> (Vec<f64>, Vec<usize>) {
    let n = house.n();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[src] = 0.0;
    for _ in 0..n {
        let Some(u) = (0..n)
            .filter(|&i| !done[i] && dist[i].is_finite())
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        else {
            break;
        };
        done[u] = true;
        for &v in &house.adj[u] {
            let d = dist[u] + house.edge_len(u, v);
            if d < dist[v] {
                dist[v] = d;
                prev[v] = u;
            }
        }
    }
    (dist, prev)
}

pub fn walk_back(prev: &[usize], src: usize, dst: usize) -> Vec<usize> {
    let mut p = vec![dst];
    while *p.last().expect("non-empty") != src {
        p.push(prev[*p.last().expect("non-empty")]);
    }
    p.reverse();
    p
}

/// A sampled episode in viewpoint indices.
#[derive(Clone, Debug)]
pub struct Episode {
    pub path: Vec<usize>,
    pub heading: f64,
    pub distance: f64,
    pub instructions: Vec<String>,
    /// REVERIE target (object index into house.objects).
    pub target: Option<usize>,
}

fn path_len(house: &House, p: &[usize]) -> f64 {
    p.windows(2).map(|w| house.edge_len(w[0], w[1])).sum()
}

fn heading(rng: &mut StdRng) -> f64 {
    (uniform(rng, 0.0, std::f64::consts::TAU) * 1000.0).round() / 1000.0
}

/// R2R episodes: start anywhere, end next to a uniquely describable object,
/// crossing at least one doorway.
pub fn r2r_episodes(house: &House, n: usize, n_instr: usize, rng: &mut StdRng) -> Vec<Episode> {
    let goals: Vec<(usize, Vec<usize>)> = (0..house.n())
        .map(|v| (v, stop_objects(house, v)))
        .filter(|(_, o)| !o.is_empty())
        .collect();
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < n && tries < n * 40 && !goals.is_empty() {
        tries += 1;
        let start = below(rng, house.n());
        let (dist, prev) = dijkstra(house, start);
        let ok: Vec<&(usize, Vec<usize>)> = goals
            .iter()
            .filter(|(g, _)| {
                let p = walk_back(&prev, start, *g);
                (MIN_EDGES..=MAX_EDGES).contains(&(p.len() - 1))
                    && (MIN_LEN..=MAX_LEN).contains(&dist[*g])
                    && house.viewpoints[start].room != house.viewpoints[*g].room
            })
            .collect();
        if ok.is_empty() {
            continue;
        }
        let (goal, objs) = pick(rng, &ok);
        let obj = *pick(rng, objs);
        let path = walk_back(&prev, start, *goal);
        let h = heading(rng);
        let instructions: Vec<String> = (0..n_instr)
            .filter_map(|_| r2r_instruction(house, &path, h, obj, rng))
            .collect();
        if instructions.len() < n_instr {
            continue;
        }
        let distance = (path_len(house, &path) * 100.0).round() / 100.0;
        out.push(Episode {
            path,
            heading: h,
            distance,
            instructions,
            target: None,
        });
    }
    out
}

/// REVERIE episodes: end at a viewpoint from which the target is visible.
pub fn reverie_episodes(house: &House, n: usize, n_instr: usize, rng: &mut StdRng) -> Vec<Episode> {
    let obj2vps = obj2vps(house);
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < n && tries < n * 40 {
        tries += 1;
        let obj = below(rng, house.objects.len());
        if obj2vps[obj].is_empty() {
            continue;
        }
        let start = below(rng, house.n());
        let (dist, prev) = dijkstra(house, start);
        let ends: Vec<usize> = obj2vps[obj]
            .iter()
            .copied()
            .filter(|&g| {
                let p = walk_back(&prev, start, g);
                (MIN_EDGES..=MAX_EDGES).contains(&(p.len() - 1))
                    && (MIN_LEN..=MAX_LEN).contains(&dist[g])
            })
            .collect();
        if ends.is_empty() {
            continue;
        }
        let end = *pick(rng, &ends);
        let h = heading(rng);
        let instructions: Vec<String> = (0..n_instr)
            .filter_map(|_| reverie_instruction(house, obj, rng))
            .collect();
        if instructions.len() < n_instr {
            continue;
        }
        let path = walk_back(&prev, start, end);
        let distance = (path_len(house, &path) * 100.0).round() / 100.0;
        out.push(Episode {
            path,
            heading: h,
            distance,
            instructions,
            target: Some(obj),
        });
    }
    out
}

/// Viewpoints from which each object is visible (REVERIE obj2vps).
pub fn obj2vps(house: &House) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = vec![vec![]; house.objects.len()];
    for v in 0..house.n() {
        for s in seen_objects(house, v) {
            out[s.obj].push(v);
        }
    }
    out
}
