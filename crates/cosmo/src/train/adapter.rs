//! Environment observations -> model inputs (the contract of
//! `crate::inputs`). Map tokens are `[stop]` then the topological map's nodes
//! in map order, so map node m is token 1 + m and its id is m (stable for
//! the whole episode, as the map only grows). Pano tokens are the 36
//! views, then (REVERIE) the current viewpoint's objects, then padding.

use std::sync::Arc;

use vln::env::Observation;
use vln::geometry::{relative_angle_feature, view_angle_features, NUM_VIEWS};
use vln::topo::MAX_DIST;

use crate::inputs::{MapBatch, NodeKind, PanoBatch, TextBatch};

use crate::error::CosmoError;

use super::data::{NavData, VpObjects};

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

/// Token ids of several instructions, padded to the longest with `pad`
/// (the data's [`super::vocab::Specials::pad`]).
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

/// Per-episode bookkeeping the map token needs beyond the environment:
/// the action step at which each map node was last current.
#[derive(Clone, Debug, Default)]
pub struct VisitSteps(pub Vec<usize>);

impl VisitSteps {
    /// Records that map node `node` is current at 1-based step `step`.
    pub fn mark(&mut self, node: usize, step: usize) {
        if self.0.len() <= node {
            self.0.resize(node + 1, 0);
        }
        self.0[node] = step;
    }
    fn get(&self, node: usize) -> usize {
        self.0.get(node).copied().unwrap_or(0)
    }
}

/// Panorama and map inputs for one step of a batch.
pub fn step_inputs(
    data: &NavData,
    obs: &[Observation<'_>],
    visits: &[VisitSteps],
    max_step_id: usize,
) -> Result<(PanoBatch, MapBatch), CosmoError> {
    step_inputs_objects(data, obs, visits, max_step_id).map(|(p, m, _)| (p, m))
}

/// [`step_inputs`] plus each row's objects (token `NUM_VIEWS + j` is object
/// j of its row; `None` for data without objects).
#[allow(clippy::type_complexity)]
pub fn step_inputs_objects(
    data: &NavData,
    obs: &[Observation<'_>],
    visits: &[VisitSteps],
    max_step_id: usize,
) -> Result<(PanoBatch, MapBatch, Vec<Option<Arc<VpObjects>>>), CosmoError> {
    let b = obs.len();
    let f = data.feat_dim;
    let objects = obs
        .iter()
        .map(|o| data.objects(o.graph.scan(), o.vp))
        .collect::<Result<Vec<_>, _>>()?;
    let n_obj = objects
        .iter()
        .map(|o| o.as_ref().map_or(0, |o| o.len()))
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
    for (r, o) in obs.iter().enumerate() {
        let scan = o.graph.scan();
        pano.feats
            .extend_from_slice(&data.view_features(scan, o.vp)?);
        for a in view_angle_features(o.heading, o.elevation) {
            pano.loc
                .extend_from_slice(&[a[0], a[1], a[2], a[3], 1.0, 1.0, 1.0]);
        }
        pano.mask[r * v..r * v + NUM_VIEWS].fill(true);
        if let Some(objs) = &objects[r] {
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
        let tm = o.map;
        let n = tm.len();
        let pos = tm.position_features(o.heading, o.elevation);
        // Local position rows: the start node (map node 0) relative to here in
        // columns 0..7 of every row, the candidate's own feature in 7..14.
        for row in 0..=v {
            let at = (r * (v + 1) + row) * 14;
            pano.local_pos[at..at + 7].copy_from_slice(&pos[0]);
        }
        // Candidates: when two share a view the nearer one keeps it.
        let mut best: Vec<Option<(f64, usize)>> = vec![None; NUM_VIEWS];
        for c in o.candidates {
            if best[c.view_index].is_none_or(|(d, _)| c.distance < d) {
                best[c.view_index] = Some((c.distance, c.viewpoint));
            }
        }
        for (view, cand) in best.iter().enumerate() {
            if let Some((_, vp)) = cand {
                let node = tm.node_of(*vp).expect("candidates are map nodes");
                pano.nav_types[r * v + view] = 1;
                pano.cand_map_token[r * v + view] = 1 + node as i64;
                let at = (r * (v + 1) + 1 + view) * 14 + 7;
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
                    .map(|&(n, view)| (n as i64, view))
                    .collect();
            }
            map.pos[t * 7..t * 7 + 7].copy_from_slice(&pos[m]);
            map.step_ids[t] = if node.visited {
                visits[r].get(m).min(max_step_id) as i64
            } else {
                0
            };
        }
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
    Ok((pano, map, objects))
}
