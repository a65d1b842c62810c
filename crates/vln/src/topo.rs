//! The agent's topological map of one episode (DUET's graph memory):
//! visited nodes, the current node, and ghost nodes (seen but not visited),
//! with which visited node saw each ghost through which view, step ids and
//! shortest distances on the observed map graph.
//!
//! The map graph holds the edges the agent has observed (each visited node
//! to each of its neighbours). All-pairs distances are updated incrementally
//! per added edge, O(n^2), so a step costs microseconds for maps of ~100 nodes.

use std::collections::HashMap;
use std::sync::Arc;

use crate::geometry::relative_angle_feature;
use crate::graph::ScanGraph;

/// Scale of the distance entries of the position feature (DESIGN §5).
pub const MAX_DIST: f64 = 30.0;
/// Scale of the step-count entry of the position feature.
pub const MAX_STEP: f64 = 10.0;

const NONE: u32 = u32::MAX;

/// One node of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapNode {
    /// Graph index of the viewpoint.
    pub viewpoint: usize,
    pub visited: bool,
    /// Action step at which the node was first visited (1 = start), 0 for ghosts.
    pub step: usize,
    /// (visited map node, view index) pairs through which this node was seen.
    pub seen_from: Vec<(usize, usize)>,
}

#[derive(Debug, Clone)]
pub struct TopoMap {
    graph: Arc<ScanGraph>,
    nodes: Vec<MapNode>,
    of_vp: HashMap<usize, usize>,
    current: usize,
    /// Map-graph adjacency: (node, weight).
    adj: Vec<Vec<(usize, f64)>>,
    /// dist[i][j] on the map graph.
    dist: Vec<Vec<f64>>,
    /// next[i][j]: first node after i on a shortest map path to j.
    next: Vec<Vec<u32>>,
}

impl TopoMap {
    /// A map holding the start viewpoint, visited at step 1, and its neighbours.
    pub fn new(graph: Arc<ScanGraph>, start: usize) -> Self {
        let mut map = TopoMap {
            graph,
            nodes: Vec::new(),
            of_vp: HashMap::new(),
            current: 0,
            adj: Vec::new(),
            dist: Vec::new(),
            next: Vec::new(),
        };
        map.visit(start, 1);
        map
    }

    pub fn graph(&self) -> &Arc<ScanGraph> {
        &self.graph
    }
    pub fn len(&self) -> usize {
        self.nodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
    pub fn nodes(&self) -> &[MapNode] {
        &self.nodes
    }
    pub fn node(&self, i: usize) -> &MapNode {
        &self.nodes[i]
    }
    /// Map node of a graph viewpoint, if it is on the map.
    pub fn node_of(&self, vp: usize) -> Option<usize> {
        self.of_vp.get(&vp).copied()
    }
    /// The current node (map index).
    pub fn current(&self) -> usize {
        self.current
    }
    /// The graph viewpoint of the current node.
    pub fn current_viewpoint(&self) -> usize {
        self.nodes[self.current].viewpoint
    }
    /// Map indices of ghost (unvisited) nodes.
    pub fn ghosts(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.nodes.len()).filter(|&i| !self.nodes[i].visited)
    }
    pub fn has_ghosts(&self) -> bool {
        self.nodes.iter().any(|n| !n.visited)
    }

    fn add_node(&mut self, vp: usize) -> usize {
        if let Some(i) = self.of_vp.get(&vp) {
            return *i;
        }
        let i = self.nodes.len();
        self.nodes.push(MapNode {
            viewpoint: vp,
            visited: false,
            step: 0,
            seen_from: Vec::new(),
        });
        self.of_vp.insert(vp, i);
        self.adj.push(Vec::new());
        for row in &mut self.dist {
            row.push(f64::INFINITY);
        }
        for row in &mut self.next {
            row.push(NONE);
        }
        let mut row = vec![f64::INFINITY; i + 1];
        row[i] = 0.0;
        self.dist.push(row);
        self.next.push(vec![NONE; i + 1]);
        i
    }

    /// Adds the undirected edge u-v of weight w and updates all pairs: a
    /// shortest path uses a new edge at most once, so old distances suffice.
    fn add_edge(&mut self, u: usize, v: usize, w: f64) {
        if self.adj[u].iter().any(|&(k, _)| k == v) {
            return;
        }
        self.adj[u].push((v, w));
        self.adj[v].push((u, w));
        let n = self.nodes.len();
        let du: Vec<f64> = (0..n).map(|i| self.dist[i][u]).collect();
        let dv: Vec<f64> = (0..n).map(|i| self.dist[i][v]).collect();
        let nu: Vec<u32> = (0..n)
            .map(|i| if i == u { v as u32 } else { self.next[i][u] })
            .collect();
        let nv: Vec<u32> = (0..n)
            .map(|i| if i == v { u as u32 } else { self.next[i][v] })
            .collect();
        for i in 0..n {
            if !du[i].is_finite() && !dv[i].is_finite() {
                continue;
            }
            let row = &mut self.dist[i];
            let nrow = &mut self.next[i];
            for j in 0..n {
                let via_uv = du[i] + w + dv[j];
                let via_vu = dv[i] + w + du[j];
                if via_uv < row[j] && via_uv <= via_vu {
                    row[j] = via_uv;
                    nrow[j] = nu[i];
                } else if via_vu < row[j] {
                    row[j] = via_vu;
                    nrow[j] = nv[i];
                }
            }
        }
    }

    /// Marks graph viewpoint `vp` visited (at action step `step`) and current,
    /// and adds its navigable neighbours as ghosts seen through their views.
    pub fn visit(&mut self, vp: usize, step: usize) {
        let graph = self.graph.clone();
        let c = self.add_node(vp);
        self.current = c;
        if self.nodes[c].visited {
            return;
        }
        self.nodes[c].visited = true;
        self.nodes[c].step = step;
        for cand in graph.candidates(vp) {
            let k = self.add_node(cand.viewpoint);
            if !self.nodes[k].visited {
                self.nodes[k].seen_from.push((c, cand.view_index));
            }
            self.add_edge(c, k, cand.distance);
        }
    }

    /// Shortest distance between two map nodes on the observed map graph.
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        self.dist[a][b]
    }

    /// Map nodes of a shortest path from `a` to `b` (both ends included).
    pub fn path(&self, a: usize, b: usize) -> Vec<usize> {
        let mut out = vec![a];
        let mut v = a;
        while v != b {
            let nx = self.next[v][b];
            assert!(
                nx != NONE && out.len() <= self.nodes.len(),
                "map nodes {a} and {b} are connected"
            );
            v = nx as usize;
            out.push(v);
        }
        out
    }

    /// Number of edges on the shortest map path from `a` to `b`.
    pub fn steps(&self, a: usize, b: usize) -> usize {
        let mut v = a;
        let mut k = 0;
        while v != b {
            v = self.next[v][b] as usize;
            k += 1;
        }
        k
    }

    /// Pairwise map-graph distances, row-major n x n.
    pub fn pair_distances(&self) -> Vec<f32> {
        self.dist
            .iter()
            .flat_map(|row| row.iter().map(|&d| d as f32))
            .collect()
    }

    /// DESIGN §5 position feature of every map node relative to the current
    /// node seen with (heading, elevation): [sin dh, cos dh, sin de, cos de,
    /// euclid/30, map distance/30, map steps/10].
    pub fn position_features(&self, heading: f64, elevation: f64) -> Vec<[f32; 7]> {
        let cur = self.current;
        let cvp = self.nodes[cur].viewpoint;
        (0..self.nodes.len())
            .map(|i| {
                let vp = self.nodes[i].viewpoint;
                let (h, e) = self.graph.direction(cvp, vp);
                let a = relative_angle_feature(h, e, heading, elevation);
                [
                    a[0],
                    a[1],
                    a[2],
                    a[3],
                    (self.graph.euclidean(cvp, vp) / MAX_DIST) as f32,
                    (self.dist[cur][i] / MAX_DIST) as f32,
                    (self.steps(cur, i) as f64 / MAX_STEP) as f32,
                ]
            })
            .collect()
    }
}
