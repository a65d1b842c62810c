//! The paper's cost probe (DESIGN §5) and the model's size and MAC figures.
//!
//! Probe: batch 1; 40 instruction tokens including `[CLS]`/`[SEP]`; the current
//! node with 36 views and 3 ghost neighbours seen only from it; 6 visited
//! nodes including the current one, the other 5 cached (not re-encoded); so
//! 10 map tokens and 37 local tokens. MACs = one text-encoder pass (with the
//! once-per-episode CS3 text parts) plus one navigation step.

use std::collections::BTreeMap;

use burn::module::Module;
use burn::prelude::*;
use serde::Serialize;
use vln::batch::{MapBatch, NodeKind, PanoBatch, TextBatch};

use crate::config::NavModelConfig;
use crate::cost::{self, MacReport};
use crate::heads::ScoreHeadConfig;
use crate::model::{EpisodeState, NavModel};

pub const PROBE_TEXT_TOKENS: usize = 40;
pub const PROBE_VIEWS: usize = 36;
pub const PROBE_GHOSTS: usize = 3;
pub const PROBE_VISITED: usize = 6;

/// Deterministic filler values in [-1, 1).
fn filler(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// The probe's text: `[CLS]` 38 wordpieces `[SEP]` (shorter for a model whose
/// `max_positions` is below 40, such as the tiny preset).
pub fn probe_text(cfg: &NavModelConfig) -> TextBatch {
    let l = PROBE_TEXT_TOKENS.min(cfg.max_positions);
    let vocab = cfg.vocab as i64;
    let ids = (0..l as i64)
        .map(|i| {
            if i == 0 {
                101 % vocab
            } else if i as usize == l - 1 {
                102 % vocab
            } else {
                (1000 + 37 * i) % vocab
            }
        })
        .collect();
    TextBatch {
        batch: 1,
        len: l,
        ids,
        mask: vec![true; l],
    }
}

/// The probe's step inputs: map tokens [stop, current (id 0), visited ids
/// 1..=5, ghosts ids 6..=8]; ghost k is seen from view 12 + 3k of the current node.
pub fn probe_step(cfg: &NavModelConfig) -> (PanoBatch, MapBatch) {
    let (v, g) = (PROBE_VIEWS, 1 + PROBE_VISITED + PROBE_GHOSTS);
    let cand_view = |k: usize| 12 + 3 * k;
    let mut nav_types = vec![0i64; v];
    let mut cand = vec![-1i64; v];
    for k in 0..PROBE_GHOSTS {
        nav_types[cand_view(k)] = 1;
        cand[cand_view(k)] = (1 + PROBE_VISITED + k) as i64;
    }
    let mut local_pos = filler((v + 1) * 14, 3);
    for t in 0..v {
        if nav_types[t] != 1 {
            local_pos[(t + 1) * 14 + 7..(t + 2) * 14]
                .iter_mut()
                .for_each(|x| *x = 0.0);
        }
    }
    let pano = PanoBatch {
        batch: 1,
        tokens: v,
        feat_dim: cfg.feat_dim,
        feats: filler(v * cfg.feat_dim, 1),
        loc: filler(v * 7, 2),
        nav_types,
        mask: vec![true; v],
        cand_map_token: cand,
        local_pos,
    };
    let mut kinds = vec![NodeKind::Stop, NodeKind::Current];
    kinds.extend(std::iter::repeat_n(NodeKind::Visited, PROBE_VISITED - 1));
    kinds.extend(std::iter::repeat_n(NodeKind::Ghost, PROBE_GHOSTS));
    let node_ids = (0..g as i64).map(|t| t - 1).collect();
    let ghost_observers = (0..g)
        .map(|t| {
            if t > PROBE_VISITED {
                vec![(0, cand_view(t - PROBE_VISITED - 1))]
            } else {
                vec![]
            }
        })
        .collect();
    let mut pos = filler(g * 7, 4);
    pos[..7].iter_mut().for_each(|x| *x = 0.0);
    let step_ids = (0..g as i64)
        .map(|t| {
            if (1..=PROBE_VISITED as i64).contains(&t) {
                PROBE_VISITED as i64 + 1 - t
            } else {
                0
            }
        })
        .collect();
    let mut dist = vec![0f32; g * g];
    for i in 1..g {
        for j in 1..g {
            dist[i * g + j] = (i as f32 - j as f32).abs() * 2.0 / 30.0;
        }
    }
    let map = MapBatch {
        batch: 1,
        tokens: g,
        kinds,
        node_ids,
        ghost_observers,
        pos,
        step_ids,
        dist,
    };
    (pano, map)
}

/// Seeds the 5 previously visited probe nodes (ids 1..=5) in `state`.
pub fn seed_probe_history(state: &mut EpisodeState, d: usize, device: &Device) {
    for id in 1..PROBE_VISITED as i64 {
        let v = filler(d, 10 + id as u64);
        state.cache_node(
            0,
            id,
            Tensor::<1>::from_data(TensorData::new(v, [d]), device),
        );
    }
}

/// Size and cost figures of a model config, as `cosmo info` prints them.
#[derive(Debug, Clone, Serialize)]
pub struct ModelInfo {
    pub parameters: usize,
    /// The same model with the REVERIE object-grounding head (as configured if it has one).
    pub parameters_with_og_head: usize,
    pub parameters_by_module: BTreeMap<String, usize>,
    pub macs: u64,
    pub macs_by_module: BTreeMap<String, u64>,
    /// Of `macs`, the branches' once-per-episode text parts (CS3, and the
    /// cross-attention keys and values).
    pub macs_text_parts: u64,
}

pub fn parameters_by_module(m: &NavModel) -> BTreeMap<String, usize> {
    let mut p = BTreeMap::new();
    p.insert("text".into(), m.text.num_params());
    p.insert("view_embedding".into(), m.view_embedding.num_params());
    p.insert("node_encoder".into(), m.node_encoder.num_params());
    p.insert(
        "global".into(),
        m.global.num_params()
            + m.global_pos.num_params()
            + m.global_pos_norm.num_params()
            + m.step_embedding.num_params()
            + m.graph_bias.num_params(),
    );
    p.insert(
        "local".into(),
        m.local.num_params() + m.local_pos.num_params() + m.local_pos_norm.num_params(),
    );
    p.insert(
        "heads".into(),
        m.global_head.num_params() + m.local_head.num_params() + m.fuse_head.num_params(),
    );
    if let Some(h) = &m.og_head {
        p.insert("og_head".into(), h.num_params());
    }
    p
}

/// Runs the probe (text pass + one step) with MAC counting on.
pub fn probe_macs(model: &NavModel, cfg: &NavModelConfig, device: &Device) -> MacReport {
    let text = probe_text(cfg);
    let (pano, map) = probe_step(cfg);
    let (res, report) = cost::measure(|| {
        let mut state = model.begin_episode(&text, device)?;
        seed_probe_history(&mut state, cfg.hidden, device);
        model.step(&mut state, &pano, &map)
    });
    res.expect("probe inputs are valid");
    report
}

pub fn model_info(cfg: &NavModelConfig, device: &Device) -> ModelInfo {
    let model = cfg.init(device);
    let by_module = parameters_by_module(&model);
    let parameters = model.num_params();
    let og = if model.og_head.is_some() {
        0
    } else {
        ScoreHeadConfig::new(cfg.hidden, cfg.hidden)
            .init(device)
            .num_params()
    };
    let report = probe_macs(&model, cfg, device);
    let macs_text_parts = report
        .by_module
        .iter()
        .filter(|(k, _)| k.ends_with("_text"))
        .map(|(_, v)| v)
        .sum();
    ModelInfo {
        parameters,
        parameters_with_og_head: parameters + og,
        parameters_by_module: by_module,
        macs: report.total(),
        macs_by_module: report.by_module,
        macs_text_parts,
    }
}

/// A two-step toy episode (batch 1) for tests and benches: `text_len`
/// tokens; `views` views (at least 5) plus `objects` objects per node.
/// Step 1 at node 0 sees ghosts 1 (view 1) and 2 (view 3); step 2 moves to
/// node 1, which sees ghost 2 again (view 2), a new ghost 3 (view 4) and the
/// visited node 0 (view 0, the backtracking candidate).
pub fn toy_episode(
    cfg: &NavModelConfig,
    text_len: usize,
    views: usize,
    objects: usize,
    seed: u64,
) -> (TextBatch, Vec<(PanoBatch, MapBatch)>) {
    assert!(views >= 5, "the toy episode needs 5 views");
    let vocab = cfg.vocab as i64;
    let ids = filler(text_len, seed)
        .iter()
        .map(|x| ((x.abs() * 1e4) as i64) % vocab)
        .collect();
    let text = TextBatch {
        batch: 1,
        len: text_len,
        ids,
        mask: vec![true; text_len],
    };
    let v = views + objects;
    let pano = |cands: &[(usize, i64)], s: u64| {
        let mut nav_types = vec![0i64; v];
        nav_types[views..].iter_mut().for_each(|t| *t = 2);
        let mut cand_map_token = vec![-1i64; v];
        let mut local_pos = filler((v + 1) * 14, s + 3);
        for (view, token) in cands {
            nav_types[*view] = 1;
            cand_map_token[*view] = *token;
        }
        for t in 0..v {
            if nav_types[t] != 1 {
                local_pos[(t + 1) * 14 + 7..(t + 2) * 14]
                    .iter_mut()
                    .for_each(|x| *x = 0.0);
            }
        }
        PanoBatch {
            batch: 1,
            tokens: v,
            feat_dim: cfg.feat_dim,
            feats: filler(v * cfg.feat_dim, s),
            loc: filler(v * 7, s + 1),
            nav_types,
            mask: vec![true; v],
            cand_map_token,
            local_pos,
        }
    };
    let map = |kinds: Vec<NodeKind>, obs: Vec<Vec<(i64, usize)>>, steps: Vec<i64>, s: u64| {
        let g = kinds.len();
        let mut pos = filler(g * 7, s);
        pos[..7].iter_mut().for_each(|x| *x = 0.0);
        let mut dist = filler(g * g, s + 1)
            .iter()
            .map(|x| x.abs())
            .collect::<Vec<_>>();
        for i in 0..g {
            for j in 0..g {
                if i == 0 || j == 0 || i == j {
                    dist[i * g + j] = 0.0;
                } else if j < i {
                    dist[i * g + j] = dist[j * g + i];
                }
            }
        }
        MapBatch {
            batch: 1,
            tokens: g,
            kinds,
            node_ids: (0..g as i64).map(|t| t - 1).collect(),
            ghost_observers: obs,
            pos,
            step_ids: steps,
            dist,
        }
    };
    use NodeKind::*;
    let step1 = (
        pano(&[(1, 2), (3, 3)], seed + 10),
        map(
            vec![Stop, Current, Ghost, Ghost],
            vec![vec![], vec![], vec![(0, 1)], vec![(0, 3)]],
            vec![0, 1, 0, 0],
            seed + 20,
        ),
    );
    let step2 = (
        pano(&[(0, 1), (2, 3), (4, 4)], seed + 30),
        map(
            vec![Stop, Visited, Current, Ghost, Ghost],
            vec![vec![], vec![], vec![], vec![(0, 3), (1, 2)], vec![(1, 4)]],
            vec![0, 1, 2, 0, 0],
            seed + 40,
        ),
    );
    (text, vec![step1, step2])
}
