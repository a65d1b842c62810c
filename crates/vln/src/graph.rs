//! Matterport3D navigation graphs: loading `<scan>_connectivity.json`,
//! validation, all-pairs shortest paths and path reconstruction.
//!
//! Viewpoint ids are interned to dense `usize` indices per scan; only
//! `included` viewpoints become nodes (the simulator never places an agent on
//! the others). Distances and shortest-path trees are computed once per scan
//! when it is first loaded, so every later query is a table lookup.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::Deserialize;

use crate::geometry::{self, Candidate};
use crate::{Error, Result};

/// Sentinel in the shortest-path tree for "no parent" (root or unreachable).
const NO_PARENT: u32 = u32::MAX;

/// Largest position coordinate a connectivity file may hold (metres; the
/// Matterport houses span tens of metres).
const MAX_COORD: f64 = 1e6;

/// One node given to [`ScanGraph::build`].
#[derive(Debug, Clone)]
pub struct NodeSpec {
    pub id: String,
    /// World position (x, y, z), z up, metres.
    pub position: [f64; 3],
    /// Height of the camera above the floor (metres).
    pub height: f64,
}

/// The navigation graph of one scan with all-pairs shortest paths.
#[derive(Debug)]
pub struct ScanGraph {
    scan: String,
    ids: Vec<String>,
    index: HashMap<String, usize>,
    positions: Vec<[f64; 3]>,
    heights: Vec<f64>,
    /// Sorted neighbour lists with edge weights (Euclidean distance).
    adj: Vec<Vec<(usize, f64)>>,
    /// `dist[i * n + j]`, `f64::INFINITY` when j is unreachable from i.
    dist: Vec<f64>,
    /// `parent[root * n + v]`: next viewpoint from v towards `root`.
    parent: Vec<u32>,
    /// Navigable neighbours per node as seen from the panorama (DESIGN §3).
    candidates: Vec<Vec<Candidate>>,
}

impl ScanGraph {
    /// Builds a graph from nodes and undirected edges (index pairs); edge
    /// weights are the Euclidean distances between positions.
    pub fn build(
        scan: impl Into<String>,
        nodes: Vec<NodeSpec>,
        edges: &[(usize, usize)],
    ) -> Result<Self> {
        let scan = scan.into();
        let n = nodes.len();
        let mut index = HashMap::with_capacity(n);
        for (i, node) in nodes.iter().enumerate() {
            if index.insert(node.id.clone(), i).is_some() {
                return Err(Error::invalid(&scan, &node.id, "duplicate viewpoint id"));
            }
        }
        let positions: Vec<[f64; 3]> = nodes.iter().map(|v| v.position).collect();
        let mut adj = vec![Vec::new(); n];
        for &(a, b) in edges {
            if a >= n || b >= n || a == b {
                return Err(Error::invalid(
                    &scan,
                    format!("edge {a}-{b}"),
                    format!("expected two distinct node indices below {n}"),
                ));
            }
            let w = euclid(positions[a], positions[b]);
            if !adj[a].iter().any(|&(j, _)| j == b) {
                adj[a].push((b, w));
                adj[b].push((a, w));
            }
        }
        for list in &mut adj {
            list.sort_by_key(|&(j, _)| j);
        }
        let (dist, parent) = all_pairs(&adj);
        let mut graph = ScanGraph {
            scan,
            ids: nodes.iter().map(|v| v.id.clone()).collect(),
            index,
            positions,
            heights: nodes.iter().map(|v| v.height).collect(),
            adj,
            dist,
            parent,
            candidates: Vec::new(),
        };
        graph.candidates = (0..n)
            .map(|i| {
                let near = graph.adj[i].iter().map(|&(j, _)| (j, graph.positions[j]));
                geometry::compute_candidates(graph.positions[i], near)
            })
            .collect();
        Ok(graph)
    }

    /// Parses and validates the text of a `<scan>_connectivity.json` file;
    /// `path` is used for error messages only.
    pub fn from_json(scan: &str, path: &Path, text: &str) -> Result<Self> {
        let raw = parse_connectivity(path, text)?;
        let n = raw.len();
        // Keep included viewpoints only, renumbered densely in file order.
        let mut new_ix = vec![usize::MAX; n];
        let mut nodes = Vec::new();
        for (i, v) in raw.iter().enumerate() {
            if v.included {
                new_ix[i] = nodes.len();
                nodes.push(NodeSpec {
                    id: v.image_id.clone(),
                    position: [v.pose[3], v.pose[7], v.pose[11]],
                    height: v.height.unwrap_or(0.0),
                });
            }
        }
        let mut edges = Vec::new();
        for i in 0..n {
            for j in (i + 1)..n {
                if raw[i].unobstructed[j] && new_ix[i] != usize::MAX && new_ix[j] != usize::MAX {
                    edges.push((new_ix[i], new_ix[j]));
                }
            }
        }
        ScanGraph::build(scan, nodes, &edges).map_err(|e| match e {
            Error::Invalid { key, msg, .. } => Error::invalid(path, key, msg),
            other => other,
        })
    }

    pub fn scan(&self) -> &str {
        &self.scan
    }
    /// Number of (included) viewpoints.
    pub fn len(&self) -> usize {
        self.ids.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
    pub fn id(&self, i: usize) -> &str {
        &self.ids[i]
    }
    pub fn ids(&self) -> &[String] {
        &self.ids
    }
    pub fn index_of(&self, vp: &str) -> Option<usize> {
        self.index.get(vp).copied()
    }
    /// Like [`index_of`](Self::index_of) but an error naming the scan.
    pub fn require(&self, vp: &str) -> Result<usize> {
        self.index_of(vp)
            .ok_or_else(|| Error::not_found("viewpoint", format!("{vp} in scan {}", self.scan)))
    }
    pub fn position(&self, i: usize) -> [f64; 3] {
        self.positions[i]
    }
    pub fn height(&self, i: usize) -> f64 {
        self.heights[i]
    }
    /// Neighbours of `i` with edge lengths, sorted by index.
    pub fn neighbours(&self, i: usize) -> &[(usize, f64)] {
        &self.adj[i]
    }
    pub fn is_edge(&self, i: usize, j: usize) -> bool {
        self.adj[i].binary_search_by_key(&j, |&(k, _)| k).is_ok()
    }
    /// Shortest-path distance (metres); `f64::INFINITY` if unreachable.
    #[inline]
    pub fn distance(&self, i: usize, j: usize) -> f64 {
        self.dist[i * self.ids.len() + j]
    }
    /// Euclidean distance between two viewpoints' positions.
    pub fn euclidean(&self, i: usize, j: usize) -> f64 {
        euclid(self.positions[i], self.positions[j])
    }
    /// Next viewpoint on the shortest path from `i` to `j` (`None` if i == j
    /// or unreachable).
    #[inline]
    pub fn next_hop(&self, i: usize, j: usize) -> Option<usize> {
        let p = self.parent[j * self.ids.len() + i];
        (p != NO_PARENT).then_some(p as usize)
    }
    /// Shortest path from `i` to `j`, both included; `None` if unreachable.
    pub fn path(&self, i: usize, j: usize) -> Option<Vec<usize>> {
        if !self.distance(i, j).is_finite() {
            return None;
        }
        let mut out = vec![i];
        let mut v = i;
        while v != j {
            v = self.next_hop(v, j)?;
            out.push(v);
        }
        Some(out)
    }
    /// Heading and elevation of the direction from viewpoint `from` to `to`.
    pub fn direction(&self, from: usize, to: usize) -> (f64, f64) {
        geometry::direction(self.positions[from], self.positions[to])
    }
    /// Panorama candidates of viewpoint `i` (DESIGN §3), one per neighbour.
    pub fn candidates(&self, i: usize) -> &[Candidate] {
        &self.candidates[i]
    }
}

/// One entry of a `<scan>_connectivity.json` file, as written.
#[derive(Deserialize)]
pub(crate) struct RawViewpoint {
    pub image_id: String,
    pub pose: Vec<f64>,
    pub included: bool,
    pub unobstructed: Vec<bool>,
    #[serde(default)]
    pub visible: Option<Vec<bool>>,
    #[serde(default)]
    pub height: Option<f64>,
}

/// Parses a connectivity file and checks its shape (unique ids, 16-number
/// finite poses, one `unobstructed` / `visible` flag per viewpoint,
/// symmetric `unobstructed`); every viewpoint is kept, in file order.
pub(crate) fn parse_connectivity(path: &Path, text: &str) -> Result<Vec<RawViewpoint>> {
    let raw: Vec<RawViewpoint> = crate::error::parse_json(path, text)?;
    let n = raw.len();
    let mut first = HashMap::with_capacity(n);
    for (i, v) in raw.iter().enumerate() {
        let key = |field: &str| format!("viewpoint {} (#{i}) field {field}", v.image_id);
        // Excluded viewpoints too: MatterSim indexes every one by id.
        if let Some(j) = first.insert(v.image_id.as_str(), i) {
            return Err(Error::invalid(
                path,
                key("image_id"),
                format!("duplicate viewpoint id (also #{j}): expected unique ids"),
            ));
        }
        if v.pose.len() != 16 {
            return Err(Error::invalid(
                path,
                key("pose"),
                format!("expected 16 numbers, found {}", v.pose.len()),
            ));
        }
        if v.pose.iter().any(|x| !x.is_finite()) {
            return Err(Error::invalid(path, key("pose"), "expected finite numbers"));
        }
        // Beyond this, squared distances overflow (infinite edge lengths)
        // and float32 positions (MatterSim) become infinite.
        if let Some(x) = [v.pose[3], v.pose[7], v.pose[11]]
            .into_iter()
            .find(|x| x.abs() > MAX_COORD)
        {
            return Err(Error::invalid(
                path,
                key("pose"),
                format!("position coordinate {x:e}: expected metres within ±{MAX_COORD:e}"),
            ));
        }
        if v.unobstructed.len() != n {
            return Err(Error::invalid(
                path,
                key("unobstructed"),
                format!(
                    "expected {n} booleans (one per viewpoint), found {}",
                    v.unobstructed.len()
                ),
            ));
        }
        if let Some(vis) = &v.visible {
            if vis.len() != n {
                return Err(Error::invalid(
                    path,
                    key("visible"),
                    format!(
                        "expected {n} booleans (one per viewpoint), found {}",
                        vis.len()
                    ),
                ));
            }
        }
    }
    for i in 0..n {
        for j in (i + 1)..n {
            if raw[i].unobstructed[j] != raw[j].unobstructed[i] {
                return Err(Error::invalid(
                        path,
                        format!("viewpoint {} field unobstructed[{j}]", raw[i].image_id),
                        format!("expected the same value as unobstructed[{i}] of viewpoint {} (graphs are undirected)", raw[j].image_id),
                    ));
            }
        }
    }
    Ok(raw)
}

fn euclid(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[derive(PartialEq)]
struct HeapItem(f64, usize);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for HeapItem {
    // Min-heap on distance, ties by index for determinism.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

/// Dijkstra from every node: graphs are sparse (degree ~5), so this beats
/// Floyd-Warshall. Returns the distance table and per-root parent pointers.
fn all_pairs(adj: &[Vec<(usize, f64)>]) -> (Vec<f64>, Vec<u32>) {
    let n = adj.len();
    let mut dist = vec![f64::INFINITY; n * n];
    let mut parent = vec![NO_PARENT; n * n];
    let mut heap = BinaryHeap::new();
    for root in 0..n {
        let d = &mut dist[root * n..(root + 1) * n];
        let p = &mut parent[root * n..(root + 1) * n];
        d[root] = 0.0;
        heap.push(HeapItem(0.0, root));
        while let Some(HeapItem(du, u)) = heap.pop() {
            if du > d[u] {
                continue;
            }
            for &(v, w) in &adj[u] {
                let nd = du + w;
                if nd < d[v] {
                    d[v] = nd;
                    p[v] = u as u32;
                    heap.push(HeapItem(nd, v));
                }
            }
        }
    }
    (dist, parent)
}

/// A directory of `<scan>_connectivity.json` files, loaded lazily per scan
/// and cached; shareable between threads.
#[derive(Debug)]
pub struct Connectivity {
    dir: PathBuf,
    cache: Mutex<HashMap<String, Arc<ScanGraph>>>,
}

impl Connectivity {
    /// Opens a connectivity directory (files are read on first use).
    pub fn new(dir: impl Into<PathBuf>) -> Result<Self> {
        let dir = dir.into();
        if !dir.is_dir() {
            return Err(Error::invalid(
                &dir,
                "connectivity",
                "expected a directory of <scan>_connectivity.json files",
            ));
        }
        Ok(Connectivity {
            dir,
            cache: Mutex::new(HashMap::new()),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn file_of(&self, scan: &str) -> PathBuf {
        self.dir.join(format!("{scan}_connectivity.json"))
    }

    /// Scans with a connectivity file in the directory, sorted.
    pub fn scans(&self) -> Result<Vec<String>> {
        let rd = std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let mut out = Vec::new();
        for entry in rd {
            let entry = entry.map_err(|e| Error::io(&self.dir, e))?;
            if let Some(name) = entry.file_name().to_str() {
                if let Some(scan) = name.strip_suffix("_connectivity.json") {
                    out.push(scan.to_string());
                }
            }
        }
        out.sort();
        Ok(out)
    }

    /// The graph of `scan`, loading and caching it on first use.
    pub fn scan(&self, scan: &str) -> Result<Arc<ScanGraph>> {
        if let Some(g) = self.cache.lock().unwrap().get(scan) {
            return Ok(g.clone());
        }
        // Load outside the lock so different scans load in parallel.
        let path = self.file_of(scan);
        let text = std::fs::read_to_string(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => {
                Error::not_found("scan", format!("{scan} (no file {})", path.display()))
            }
            _ => Error::io(&path, e),
        })?;
        let graph = Arc::new(ScanGraph::from_json(scan, &path, &text)?);
        let mut cache = self.cache.lock().unwrap();
        Ok(cache.entry(scan.to_string()).or_insert(graph).clone())
    }

    /// Loads several scans in parallel (e.g. all scans of a split).
    pub fn preload<'a>(&self, scans: impl IntoIterator<Item = &'a str>) -> Result<()> {
        use rayon::prelude::*;
        let mut list: Vec<&str> = scans.into_iter().collect();
        list.sort();
        list.dedup();
        list.par_iter().try_for_each(|s| self.scan(s).map(|_| ()))
    }
}
