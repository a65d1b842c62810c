//! Observations -> the batches of [`super::inputs`]. Map tokens are `[stop]`
//! then the topological map's nodes in map order, so map node m is token
//! 1 + m and its id is m (stable for the whole episode, as the map only
//! grows). Pano tokens are the 36 views in a [`PanoOrder`], then the current
//! viewpoint's objects (REVERIE), then padding.

use crate::env::Observation;
use crate::geometry::{relative_angle_feature, view_angle_features, NUM_VIEWS};
use crate::topo::MAX_DIST;

use super::inputs::{InputError, MapBatch, NodeKind, PanoBatch, TextBatch};
use super::PanoOrder;

/// Token ids of several instructions, padded to the longest (at least one
/// token) with `pad`.
pub fn text_batch(tokens: &[&[u32]], pad: u32) -> TextBatch {
    let len = tokens.iter().map(|t| t.len()).max().unwrap_or(1).max(1);
    let mut ids = Vec::with_capacity(tokens.len() * len);
    let mut mask = Vec::with_capacity(tokens.len() * len);
    for t in tokens {
        for k in 0..len {
            ids.push(t.get(k).copied().unwrap_or(pad) as i64);
            mask.push(k < t.len());
        }
    }
    TextBatch {
        batch: tokens.len(),
        len,
        ids,
        mask,
    }
}

/// The objects seen from one viewpoint, as the pano tokens take them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VpObjects {
    /// n x feat_dim features.
    pub feats: Vec<f32>,
    /// Absolute heading and elevation (radians) of each object's centre.
    pub directions: Vec<[f32; 2]>,
    /// Width and height in pixels of each object's box.
    pub sizes: Vec<[f32; 2]>,
    pub obj_ids: Vec<String>,
}

impl VpObjects {
    pub fn len(&self) -> usize {
        self.obj_ids.len()
    }
    pub fn is_empty(&self) -> bool {
        self.obj_ids.is_empty()
    }
}

/// The 7-d location feature of an object seen from heading `h`, elevation
/// `e`: DUET's `[sin, cos]` of the relative angles, then box height / 480,
/// width / 640 and area / (480 * 640).
pub fn object_loc(direction: [f32; 2], size: [f32; 2], h: f64, e: f64) -> [f32; 7] {
    let a = relative_angle_feature(direction[0] as f64, direction[1] as f64, h, e);
    let (bw, bh) = (size[0], size[1]);
    [
        a[0],
        a[1],
        a[2],
        a[3],
        bh / 480.0,
        bw / 640.0,
        bh * bw / (480.0 * 640.0),
    ]
}

/// What one episode's inputs carry from step to step, per map node: the
/// step at which it was last current and the pano token of each of its
/// views then (ghost tokens name their observers' tokens).
#[derive(Clone, Debug, Default)]
pub struct EpisodeMemory {
    nodes: Vec<Option<NodeMemo>>,
}

#[derive(Clone, Copy, Debug)]
struct NodeMemo {
    step: usize,
    view_token: [u8; NUM_VIEWS],
}

impl EpisodeMemory {
    fn remember(&mut self, node: usize, memo: NodeMemo) {
        if self.nodes.len() <= node {
            self.nodes.resize(node + 1, None);
        }
        self.nodes[node] = Some(memo);
    }

    fn node(&self, node: usize) -> Option<&NodeMemo> {
        self.nodes.get(node).and_then(Option::as_ref)
    }

    /// The step (1-based) at which map node `node` was last current; 0 if never.
    pub fn step_of(&self, node: usize) -> usize {
        self.node(node).map_or(0, |m| m.step)
    }

    /// The pano token that view `view` of map node `node` had when the node
    /// was last current (the view itself for a node never current).
    pub fn token_of(&self, node: usize, view: usize) -> usize {
        self.node(node)
            .map_or(view, |m| m.view_token[view] as usize)
    }
}

/// One row's features: the current viewpoint's 36 x feat_dim view rows and
/// its objects, if the data has objects.
#[derive(Clone, Copy, Debug)]
pub struct PanoRow<'a> {
    pub views: &'a [f32],
    pub objects: Option<&'a VpObjects>,
}

/// A step's panorama and map batches. Where each row's views went is in
/// its memory: [`EpisodeMemory::token_of`] the current node.
#[derive(Clone, Debug, PartialEq)]
pub struct StepInputs {
    pub pano: PanoBatch,
    pub map: MapBatch,
}

/// The 36 view indices in token order for a viewpoint whose candidate
/// views are marked in `is_cand`.
fn view_layout(order: PanoOrder, is_cand: &[bool; NUM_VIEWS]) -> [u8; NUM_VIEWS] {
    let mut views: [u8; NUM_VIEWS] = std::array::from_fn(|v| v as u8);
    if order == PanoOrder::CandidatesFirst {
        // A stable sort keeps each group in view-index order.
        views.sort_by_key(|&v| !is_cand[v as usize]);
    }
    views
}

/// Panorama and map inputs for one step of a batch: row r observes `obs[r]`
/// with the features `rows[r]` (`feat_dim` wide). Marks each row's current
/// node as current at 1-based step `step` in `memory[r]` first; step ids
/// are capped at `max_step_id`. An error if a row's view features are not
/// 36 x `feat_dim`.
///
/// # Panics
/// If `obs`, `rows` and `memory` differ in length.
pub fn step_inputs(
    order: PanoOrder,
    obs: &[Observation<'_>],
    rows: &[PanoRow<'_>],
    feat_dim: usize,
    memory: &mut [EpisodeMemory],
    step: usize,
    max_step_id: usize,
) -> Result<StepInputs, InputError> {
    assert!(
        obs.len() == rows.len() && obs.len() == memory.len(),
        "one feature row and one memory per observation"
    );
    let (b, f) = (obs.len(), feat_dim);
    let n_obj = rows
        .iter()
        .map(|row| row.objects.map_or(0, VpObjects::len))
        .max()
        .unwrap_or(0);
    let v = NUM_VIEWS + n_obj;
    let g = 1 + obs.iter().map(|o| o.map.len()).max().unwrap_or(0);
    let mut pano = PanoBatch {
        batch: b,
        tokens: v,
        feat_dim: f,
        feats: Vec::with_capacity(b * v * f),
        loc: Vec::with_capacity(b * v * 7),
        nav_types: vec![0; b * v],
        mask: vec![false; b * v],
        cand_map_token: vec![-1; b * v],
        local_pos: vec![0.0; b * (v + 1) * 14],
    };
    let mut map = MapBatch {
        batch: b,
        tokens: g,
        kinds: vec![NodeKind::Pad; b * g],
        node_ids: vec![-1; b * g],
        ghost_observers: vec![Vec::new(); b * g],
        pos: vec![0.0; b * g * 7],
        step_ids: vec![0; b * g],
        dist: vec![0.0; b * g * g],
    };
    for (r, (o, row)) in obs.iter().zip(rows).enumerate() {
        if row.views.len() != NUM_VIEWS * f {
            return Err(InputError {
                field: "pano.feats",
                detail: format!(
                    "row {r}: expected {NUM_VIEWS} x {f} view features, got {} values",
                    row.views.len()
                ),
            });
        }
        let tm = o.map;
        let pos = tm.position_features(o.heading, o.elevation);
        // Candidates: when two share a view the nearer one keeps it.
        let mut best: Vec<Option<(f64, usize)>> = vec![None; NUM_VIEWS];
        for c in o.candidates {
            if best[c.view_index].is_none_or(|(d, _)| c.distance < d) {
                best[c.view_index] = Some((c.distance, c.viewpoint));
            }
        }
        let is_cand: [bool; NUM_VIEWS] = std::array::from_fn(|view| best[view].is_some());
        let layout = view_layout(order, &is_cand);
        let mut view_token = [0u8; NUM_VIEWS];
        for (t, &view) in layout.iter().enumerate() {
            view_token[view as usize] = t as u8;
        }
        memory[r].remember(tm.current(), NodeMemo { step, view_token });

        // View tokens, in layout order.
        let angles = view_angle_features(o.heading, o.elevation);
        for &view in &layout {
            let view = view as usize;
            pano.feats
                .extend_from_slice(&row.views[view * f..(view + 1) * f]);
            let a = angles[view];
            pano.loc
                .extend_from_slice(&[a[0], a[1], a[2], a[3], 1.0, 1.0, 1.0]);
        }
        pano.mask[r * v..r * v + NUM_VIEWS].fill(true);
        if let Some(objs) = row.objects {
            pano.feats.extend_from_slice(&objs.feats);
            for j in 0..objs.len() {
                pano.loc.extend_from_slice(&object_loc(
                    objs.directions[j],
                    objs.sizes[j],
                    o.heading,
                    o.elevation,
                ));
                pano.nav_types[r * v + NUM_VIEWS + j] = 2;
                pano.mask[r * v + NUM_VIEWS + j] = true;
            }
        }
        pano.feats.resize((r + 1) * v * f, 0.0);
        pano.loc.resize((r + 1) * v * 7, 0.0);
        // Local position rows: the start node (map node 0) relative to here in
        // columns 0..7 of every row, the candidate's own feature in 7..14.
        for local in 0..=v {
            let at = (r * (v + 1) + local) * 14;
            pano.local_pos[at..at + 7].copy_from_slice(&pos[0]);
        }
        for (view, cand) in best.iter().enumerate() {
            if let Some((_, vp)) = cand {
                let node = tm.node_of(*vp).expect("candidates are map nodes");
                let t = view_token[view] as usize;
                pano.nav_types[r * v + t] = 1;
                pano.cand_map_token[r * v + t] = 1 + node as i64;
                let at = (r * (v + 1) + 1 + t) * 14 + 7;
                pano.local_pos[at..at + 7].copy_from_slice(&pos[node]);
            }
        }

        // Map tokens.
        map.kinds[r * g] = NodeKind::Stop;
        let cur = tm.current();
        for (m, node) in tm.nodes().iter().enumerate() {
            let t = r * g + 1 + m;
            map.kinds[t] = if m == cur {
                NodeKind::Current
            } else if node.visited {
                NodeKind::Visited
            } else {
                NodeKind::Ghost
            };
            map.node_ids[t] = m as i64;
            if !node.visited {
                map.ghost_observers[t] = node
                    .seen_from
                    .iter()
                    .map(|&(n, view)| (n as i64, memory[r].token_of(n, view)))
                    .collect();
            }
            map.pos[t * 7..t * 7 + 7].copy_from_slice(&pos[m]);
            map.step_ids[t] = if node.visited {
                memory[r].step_of(m).min(max_step_id) as i64
            } else {
                0
            };
        }
        let n = tm.len();
        let pd = tm.pair_distances();
        for i in 0..n {
            for j in 0..n {
                let d = pd[i * n + j];
                map.dist[(r * g + 1 + i) * g + 1 + j] = if d.is_finite() {
                    d / MAX_DIST as f32
                } else {
                    1.0
                };
            }
        }
    }
    Ok(StepInputs { pano, map })
}
