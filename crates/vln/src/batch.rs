//! Framework-free padded batches (flat `Vec`s + shapes + masks) for the
//! three inputs of a navigation step, and seeded epoch shuffling.
//!
//! Panorama tokens follow DUET's order: one token per candidate (the
//! feature of the view it is assigned to, the angle of its exact
//! direction), then the views no candidate uses in index order, then the
//! objects. Map tokens are `[stop]`, visited nodes, then ghost nodes, each in
//! map order. Padding is zeros with `mask = false`.

use crate::env::Observation;
use crate::features::{ObjectFeatures, ViewFeatures, FEAT_DIM, NUM_VIEWS};
use crate::geometry::{relative_angle_feature, view_elevation, view_heading};
use crate::topo::TopoMap;

/// Camera image size, for the object box features (DESIGN §5).
const IMG_W: f32 = 640.0;
const IMG_H: f32 = 480.0;

pub const NAV_OTHER: i64 = 0;
pub const NAV_CANDIDATE: i64 = 1;
pub const NAV_OBJECT: i64 = 2;

/// Instruction ids, (batch, len), padded with `pad_id`.
#[derive(Debug, Clone, PartialEq)]
pub struct TextBatch {
    pub batch: usize,
    pub len: usize,
    pub ids: Vec<i64>,
    pub mask: Vec<bool>,
}

pub fn text_batch(encodings: &[&[u32]], pad_id: u32) -> TextBatch {
    let len = encodings.iter().map(|e| e.len()).max().unwrap_or(0);
    let mut ids = Vec::with_capacity(encodings.len() * len);
    let mut mask = Vec::with_capacity(encodings.len() * len);
    for e in encodings {
        for k in 0..len {
            ids.push(e.get(k).copied().unwrap_or(pad_id) as i64);
            mask.push(k < e.len());
        }
    }
    TextBatch {
        batch: encodings.len(),
        len,
        ids,
        mask,
    }
}

/// One agent's panorama tokens, unpadded.
#[derive(Debug, Clone, PartialEq)]
pub struct PanoTokens {
    /// tokens x FEAT_DIM.
    pub feats: Vec<f32>,
    /// [sin h, cos h, sin e, cos e] relative to the agent, then views
    /// [1, 1, 1], objects [h/480, w/640, hw/(480*640)].
    pub loc: Vec<[f32; 7]>,
    pub nav_types: Vec<i64>,
    /// View index of each token; -1 for objects.
    pub view_ix: Vec<i64>,
    /// Graph viewpoint of each candidate token (the first `cand_vps.len()`).
    pub cand_vps: Vec<usize>,
    /// Object ids of the object tokens (the last `obj_ids.len()`).
    pub obj_ids: Vec<String>,
}

impl PanoTokens {
    pub fn len(&self) -> usize {
        self.nav_types.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nav_types.is_empty()
    }
}

/// DUET's panorama token layout for one observation.
pub fn pano_tokens(
    obs: &Observation<'_>,
    views: &ViewFeatures,
    objects: Option<&ObjectFeatures>,
) -> PanoTokens {
    let (h0, e0) = (obs.heading, obs.elevation);
    let mut t = PanoTokens {
        feats: Vec::new(),
        loc: Vec::new(),
        nav_types: Vec::new(),
        view_ix: Vec::new(),
        cand_vps: Vec::new(),
        obj_ids: Vec::new(),
    };
    let mut used = [false; NUM_VIEWS];
    let push = |t: &mut PanoTokens, feat: &[f32], a: [f32; 4], b: [f32; 3], nav: i64, ix: i64| {
        t.feats.extend_from_slice(feat);
        t.loc.push([a[0], a[1], a[2], a[3], b[0], b[1], b[2]]);
        t.nav_types.push(nav);
        t.view_ix.push(ix);
    };
    for c in obs.candidates {
        used[c.view_index] = true;
        let a = relative_angle_feature(c.heading, c.elevation, h0, e0);
        push(
            &mut t,
            views.view(c.view_index),
            a,
            [1.0; 3],
            NAV_CANDIDATE,
            c.view_index as i64,
        );
        t.cand_vps.push(c.viewpoint);
    }
    for ix in (0..NUM_VIEWS).filter(|&ix| !used[ix]) {
        let a = relative_angle_feature(view_heading(ix), view_elevation(ix), h0, e0);
        push(&mut t, views.view(ix), a, [1.0; 3], NAV_OTHER, ix as i64);
    }
    if let Some(o) = objects {
        for i in 0..o.len() {
            let [hd, el] = o.directions[i];
            let [w, h] = o.sizes[i];
            let a = relative_angle_feature(hd as f64, el as f64, h0, e0);
            push(
                &mut t,
                o.object(i),
                a,
                [h / IMG_H, w / IMG_W, h * w / (IMG_H * IMG_W)],
                NAV_OBJECT,
                -1,
            );
            t.obj_ids.push(o.obj_ids[i].clone());
        }
    }
    t
}

/// Panorama tokens of a batch, (batch, tokens, ...), padded.
#[derive(Debug, Clone, PartialEq)]
pub struct PanoBatch {
    pub batch: usize,
    pub tokens: usize,
    /// batch x tokens x FEAT_DIM.
    pub feats: Vec<f32>,
    /// batch x tokens x 7.
    pub loc: Vec<f32>,
    pub nav_types: Vec<i64>,
    pub view_ix: Vec<i64>,
    pub mask: Vec<bool>,
    /// Per row: the candidates' graph viewpoints and the object ids.
    pub cand_vps: Vec<Vec<usize>>,
    pub obj_ids: Vec<Vec<String>>,
}

pub fn pano_batch(rows: &[PanoTokens]) -> PanoBatch {
    let n = rows.iter().map(PanoTokens::len).max().unwrap_or(0);
    let b = rows.len();
    let mut out = PanoBatch {
        batch: b,
        tokens: n,
        feats: vec![0.0; b * n * FEAT_DIM],
        loc: vec![0.0; b * n * 7],
        nav_types: vec![NAV_OTHER; b * n],
        view_ix: vec![-1; b * n],
        mask: vec![false; b * n],
        cand_vps: Vec::with_capacity(b),
        obj_ids: Vec::with_capacity(b),
    };
    for (r, t) in rows.iter().enumerate() {
        let k = t.len();
        out.feats[r * n * FEAT_DIM..(r * n + k) * FEAT_DIM].copy_from_slice(&t.feats);
        for (i, l) in t.loc.iter().enumerate() {
            out.loc[(r * n + i) * 7..(r * n + i + 1) * 7].copy_from_slice(l);
        }
        out.nav_types[r * n..r * n + k].copy_from_slice(&t.nav_types);
        out.view_ix[r * n..r * n + k].copy_from_slice(&t.view_ix);
        out.mask[r * n..r * n + k]
            .iter_mut()
            .for_each(|m| *m = true);
        out.cand_vps.push(t.cand_vps.clone());
        out.obj_ids.push(t.obj_ids.clone());
    }
    out
}

/// Map tokens of a batch: `[stop]` + visited + ghosts, padded to the largest map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapBatch {
    pub batch: usize,
    pub tokens: usize,
    /// Map node of each token (`None` for stop and padding), batch x tokens.
    pub nodes: Vec<Option<usize>>,
    /// Step at which a visited node was first visited; 0 for stop and ghosts.
    pub step_ids: Vec<i64>,
    pub visited: Vec<bool>,
    /// batch x tokens x 7 position features (zeros for stop).
    pub pos: Vec<f32>,
    /// batch x tokens x tokens map distances (zeros on the stop row/column).
    pub dist: Vec<f32>,
    pub mask: Vec<bool>,
}

/// `maps[r]` is seen from heading/elevation `dirs[r]` (the agent's).
pub fn map_batch(maps: &[&TopoMap], dirs: &[(f64, f64)]) -> MapBatch {
    assert_eq!(maps.len(), dirs.len(), "one direction per map");
    let n = 1 + maps.iter().map(|m| m.len()).max().unwrap_or(0);
    let b = maps.len();
    let mut out = MapBatch {
        batch: b,
        tokens: n,
        nodes: vec![None; b * n],
        step_ids: vec![0; b * n],
        visited: vec![false; b * n],
        pos: vec![0.0; b * n * 7],
        dist: vec![0.0; b * n * n],
        mask: vec![false; b * n],
    };
    for (r, (m, &(h, e))) in maps.iter().zip(dirs).enumerate() {
        let order: Vec<usize> = (0..m.len())
            .filter(|&i| m.node(i).visited)
            .chain((0..m.len()).filter(|&i| !m.node(i).visited))
            .collect();
        let pos = m.position_features(h, e);
        out.mask[r * n] = true;
        for (t, &node) in order.iter().enumerate() {
            let k = r * n + 1 + t;
            let nd = m.node(node);
            out.nodes[k] = Some(node);
            out.visited[k] = nd.visited;
            out.step_ids[k] = if nd.visited { nd.step as i64 } else { 0 };
            out.pos[k * 7..(k + 1) * 7].copy_from_slice(&pos[node]);
            out.mask[k] = true;
            for (u, &other) in order.iter().enumerate() {
                out.dist[(r * n + 1 + t) * n + 1 + u] = m.distance(node, other) as f32;
            }
        }
    }
    out
}

/// SplitMix64: a fixed, documented generator, so an order depends only on
/// (seed, epoch), never on a dependency's version.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A permutation of 0..n for (seed, epoch): Fisher-Yates on SplitMix64.
pub fn epoch_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut state = seed ^ epoch.wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        // Multiply-shift maps 64 random bits to 0..=i without modulo bias
        // worth caring about at these sizes.
        let j = ((splitmix(&mut state) as u128 * (i as u128 + 1)) >> 64) as usize;
        order.swap(i, j);
    }
    order
}

/// The item indices of each batch of an epoch, in order. The last batch is
/// shorter unless `drop_last`.
pub fn epoch_batches(
    n: usize,
    batch: usize,
    seed: u64,
    epoch: u64,
    drop_last: bool,
) -> Vec<Vec<usize>> {
    assert!(batch > 0, "batch size must be positive");
    epoch_order(n, seed, epoch)
        .chunks(batch)
        .filter(|c| !drop_last || c.len() == batch)
        .map(<[usize]>::to_vec)
        .collect()
}
