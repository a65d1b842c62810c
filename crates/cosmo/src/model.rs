//! The navigation model (COSMO or DUET by config): text once per episode,
//! then per step the view embedding, node encoder with per-node caching, the
//! global and local branches, and the fused action scores.

use std::collections::HashMap;

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation;
use vln::batch::{MapBatch, NodeKind, PanoBatch, PanoOrder, TextBatch};

use crate::blocks::attention::{additive_mask, layer_norm};
use crate::branch::{Branch, StageText, TextContext};
use crate::config::{GhostMode, NavModelConfig};
use crate::embed::{ViewEmbedding, ViewEmbeddingConfig};
use crate::error::CosmoError;
use crate::heads::{fuse, ScoreHead, ScoreHeadConfig};
use crate::node::{NodeEncoder, NodeEncoderConfig};
use crate::ops::{self, MASKED};
use crate::par::Par;
use crate::text::{TextEncoder, TextEncoderConfig};

#[derive(Module, Debug)]
pub struct NavModel {
    pub text: TextEncoder,
    pub view_embedding: ViewEmbedding,
    pub node_encoder: NodeEncoder,
    pub global_pos: Linear,
    pub global_pos_norm: LayerNorm,
    pub step_embedding: Embedding,
    /// GASA's one scalar pair: bias = w * dist + b, shared by all global self-attention.
    pub graph_bias: Linear,
    pub global: Branch,
    pub local_pos: Linear,
    pub local_pos_norm: LayerNorm,
    pub local: Branch,
    pub global_head: ScoreHead,
    pub local_head: ScoreHead,
    pub fuse_head: ScoreHead,
    pub og_head: Option<ScoreHead>,
    pub ghost_encode: bool,
    /// The token order its panoramas are built in ([`vln::batch::step_inputs`]).
    #[module(skip)]
    pub pano_order: PanoOrder,
}

impl NavModelConfig {
    pub fn init(&self, device: &Device) -> NavModel {
        let d = self.hidden;
        let head = |i| {
            ScoreHeadConfig::new(i, d)
                .with_ln_eps(self.ln_eps)
                .init(device)
        };
        NavModel {
            text: TextEncoderConfig::new()
                .with_vocab(self.vocab)
                .with_d_model(d)
                .with_layers(self.text_layers)
                .with_heads(self.heads)
                .with_d_ffn(self.ffn)
                .with_max_positions(self.max_positions)
                .with_type_vocab(self.type_vocab)
                .with_ln_eps(self.ln_eps)
                .with_dropout(self.dropout)
                .init(device),
            view_embedding: ViewEmbeddingConfig::new(self.feat_dim, d)
                .with_ln_eps(self.ln_eps)
                .with_dropout(self.dropout)
                .init(device),
            node_encoder: NodeEncoderConfig::new(d, self.heads, self.ffn)
                .with_layers(self.node_layers)
                .with_pre_ln(self.node_pre_ln)
                .with_final_ln(self.node_final_ln)
                .with_ln_eps(self.ln_eps)
                .with_dropout(self.dropout)
                .init(device),
            global_pos: LinearConfig::new(7, d).init(device),
            global_pos_norm: layer_norm(d, self.ln_eps, device),
            step_embedding: EmbeddingConfig::new(self.max_steps, d).init(device),
            graph_bias: LinearConfig::new(1, 1).init(device),
            global: self.branch(&self.global_stages).init(device),
            local_pos: LinearConfig::new(14, d).init(device),
            local_pos_norm: layer_norm(d, self.ln_eps, device),
            local: self.branch(&self.local_stages).init(device),
            global_head: head(d),
            local_head: head(d),
            fuse_head: head(2 * d),
            og_head: self.og_head.then(|| head(d)),
            ghost_encode: self.ghost == GhostMode::Encode,
            pano_order: self.pano_order,
        }
    }
}

/// The parts of a navigation model that fine-tuning may take from
/// pretraining (`finetune.from_pretrain`): the text encoder; the panorama
/// encoding (view embedding and node encoder, COSMO's RSS); the graph
/// (position and step embeddings, the graph bias, the global and local
/// branches with CS3); the score heads (SAP's, and OG's for REVERIE).
pub const PARTS: [&str; 4] = ["text", "panorama", "graph", "heads"];

impl NavModel {
    /// This model with the parts that `keep` (names of [`PARTS`]) leaves out
    /// taken from `other`.
    pub fn with_parts_of(self, other: NavModel, keep: &[String]) -> NavModel {
        fn pick<T>(keep: bool, mine: T, theirs: T) -> T {
            if keep {
                mine
            } else {
                theirs
            }
        }
        let kept = |part: &str| keep.iter().any(|k| k == part);
        let (text, pano, graph, heads) =
            (kept("text"), kept("panorama"), kept("graph"), kept("heads"));
        NavModel {
            text: pick(text, self.text, other.text),
            view_embedding: pick(pano, self.view_embedding, other.view_embedding),
            node_encoder: pick(pano, self.node_encoder, other.node_encoder),
            global_pos: pick(graph, self.global_pos, other.global_pos),
            global_pos_norm: pick(graph, self.global_pos_norm, other.global_pos_norm),
            step_embedding: pick(graph, self.step_embedding, other.step_embedding),
            graph_bias: pick(graph, self.graph_bias, other.graph_bias),
            global: pick(graph, self.global, other.global),
            local_pos: pick(graph, self.local_pos, other.local_pos),
            local_pos_norm: pick(graph, self.local_pos_norm, other.local_pos_norm),
            local: pick(graph, self.local, other.local),
            global_head: pick(heads, self.global_head, other.global_head),
            local_head: pick(heads, self.local_head, other.local_head),
            fuse_head: pick(heads, self.fuse_head, other.fuse_head),
            og_head: pick(heads, self.og_head, other.og_head),
            ghost_encode: self.ghost_encode,
            pano_order: self.pano_order,
        }
    }
}

/// What the model carries across the steps of a batch of episodes: the text
/// encoding, the branches' text parts, and the node / observation caches.
/// Under autodiff the cached tensors keep their graph, so a teacher-forced
/// episode is one graph and one backward. A clone shares the tensors (they
/// are reference-counted) and copies the indices.
#[derive(Clone)]
pub struct EpisodeState {
    pub batch: usize,
    pub text: Tensor<3>,
    pub text_mask: Tensor<2, Bool>,
    /// Each branch's once-per-episode text parts, one per stage.
    pub global_text: Vec<StageText>,
    pub local_text: Vec<StageText>,
    /// Blocks of observation rows [rows, D] (view embeddings for COSMO's
    /// ghost encoding, panorama-encoder outputs for DUET's).
    obs_blocks: Vec<Tensor<2>>,
    obs_rows: usize,
    obs_index: HashMap<(usize, i64, usize), usize>,
    /// Blocks of pooled node vectors [rows, D].
    node_blocks: Vec<Tensor<2>>,
    node_rows: usize,
    node_index: HashMap<(usize, i64), usize>,
}

impl EpisodeState {
    /// Caches `vector` `[D]` as node `id`'s pooled vector in row `b` (as if it
    /// had been encoded when current); used to seed probes and tests.
    pub fn cache_node(&mut self, b: usize, id: i64, vector: Tensor<1>) {
        let d = vector.dims()[0];
        self.node_blocks.push(vector.reshape([1, d]));
        self.node_index.insert((b, id), self.node_rows);
        self.node_rows += 1;
    }

    /// Whether node `id` of row `b` has a cached vector.
    pub fn has_node(&self, b: usize, id: i64) -> bool {
        self.node_index.contains_key(&(b, id))
    }
}

/// Scores of one step. All masked entries hold [`ops::MASKED`].
#[derive(Clone, Debug)]
pub struct StepOutput {
    /// Fused action scores over the map tokens `[B,G]` (0 = stop).
    pub fused: Tensor<2>,
    /// Which map tokens can be chosen: stop and unvisited (ghost) nodes.
    pub fused_mask: Tensor<2, Bool>,
    /// w-weighted global scores `[B,G]` (masked as `fused`).
    pub global: Tensor<2>,
    /// (1 - w)-weighted local scores `[B,1+V]` over `[stop]` + pano tokens,
    /// masked except stop and candidate views.
    pub local: Tensor<2>,
    /// Object-grounding scores `[B,V]` over the pano tokens, masked except
    /// objects (when the model has the OG head).
    pub objects: Option<Tensor<2>>,
    /// Local-branch outputs `[B,1+V,D]` over `[stop]` + pano tokens (the
    /// pretraining heads read the views' rows, e.g. MRC).
    pub local_tokens: Tensor<3>,
}

fn bool_tensor(v: &[bool], shape: [usize; 2], device: &Device) -> Tensor<2, Bool> {
    Tensor::<1, Bool>::from_data(TensorData::new(v.to_vec(), [v.len()]), device).reshape(shape)
}

fn int_tensor<const D: usize>(v: Vec<i64>, shape: [usize; D], device: &Device) -> Tensor<D, Int> {
    Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), device).reshape(shape)
}

fn float_tensor<const D: usize>(v: &[f32], shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), device).reshape(shape)
}

impl NavModel {
    /// How this model's steps use the threads ([`Par`]).
    fn par(&self) -> Par {
        Par::for_weights(self.global_pos.weight.val())
    }

    fn d(&self) -> usize {
        self.global_pos.weight.dims()[1]
    }

    /// Encodes the instructions and the branches' text parts (once per episode).
    pub fn begin_episode(
        &self,
        text: &TextBatch,
        device: &Device,
    ) -> Result<EpisodeState, CosmoError> {
        text.validate()?;
        let (b, l) = (text.batch, text.len);
        let mask = bool_tensor(&text.mask, [b, l], device);
        let par = self.par();
        let (enc, global_text, local_text) = if par.side_by_side() && b >= 2 {
            // Rows are independent: each half of the batch on its own thread.
            let h = b / 2;
            let half = |r0: usize, r1: usize| {
                let rows = r0 * l..r1 * l;
                self.encode_text_parts(
                    Par::OFF,
                    int_tensor(text.ids[rows.clone()].to_vec(), [r1 - r0, l], device),
                    &bool_tensor(&text.mask[rows], [r1 - r0, l], device),
                )
            };
            let ((e0, g0, l0), (e1, g1, l1)) = par.join(|| half(0, h), || half(h, b));
            (
                Tensor::cat(vec![e0, e1], 0),
                StageText::cat_rows(g0, g1),
                StageText::cat_rows(l0, l1),
            )
        } else {
            let ids = int_tensor(text.ids.clone(), [b, l], device);
            par.serial(|| self.encode_text_parts(par, ids, &mask))
        };
        Ok(EpisodeState {
            batch: b,
            text: enc,
            text_mask: mask,
            global_text,
            local_text,
            obs_blocks: Vec::new(),
            obs_rows: 0,
            obs_index: HashMap::new(),
            node_blocks: Vec::new(),
            node_rows: 0,
            node_index: HashMap::new(),
        })
    }

    /// The text encoder, then the two branches' text parts (side by side).
    fn encode_text_parts(
        &self,
        par: Par,
        ids: Tensor<2, Int>,
        mask: &Tensor<2, Bool>,
    ) -> (Tensor<3>, Vec<StageText>, Vec<StageText>) {
        let enc = self.text.forward(ids, mask);
        let (global_text, local_text) = par.join(
            || {
                let _s = crate::cost::scope("global");
                self.global.encode_text(enc.clone(), mask)
            },
            || {
                let _s = crate::cost::scope("local");
                self.local.encode_text(enc.clone(), mask)
            },
        );
        (enc, global_text, local_text)
    }

    /// One navigation step: scores for every map token (and objects).
    pub fn step(
        &self,
        state: &mut EpisodeState,
        pano: &PanoBatch,
        map: &MapBatch,
    ) -> Result<StepOutput, CosmoError> {
        pano.validate()?;
        map.validate()?;
        if pano.batch != state.batch || map.batch != state.batch {
            return Err(CosmoError::Input {
                field: "batch",
                detail: format!(
                    "episode has {} rows, pano {}, map {}",
                    state.batch, pano.batch, map.batch
                ),
            });
        }
        let device = state.text.device();
        let par = self.par();
        par.serial(|| self.step_on(par, state, pano, map, &device))
    }

    fn step_on(
        &self,
        par: Par,
        state: &mut EpisodeState,
        pano: &PanoBatch,
        map: &MapBatch,
        device: &Device,
    ) -> Result<StepOutput, CosmoError> {
        let (b, v, g, d) = (state.batch, pano.tokens, map.tokens, self.d());
        let device = device.clone();

        // Current panorama: view embedding and node encoder.
        let feats = float_tensor(&pano.feats, [b, v, pano.feat_dim], &device);
        let loc = float_tensor(&pano.loc, [b, v, 7], &device);
        let nav = int_tensor(pano.nav_types.clone(), [b, v], &device);
        let pano_mask = bool_tensor(&pano.mask, [b, v], &device);
        let views = self.view_embedding.forward(feats, loc, nav);
        let current_ids: Vec<i64> = (0..b)
            .map(|r| map.node_ids[r * g + map.current_token(r)])
            .collect();
        // This step's observations are cached before the ghosts read them.
        let cache_obs = |state: &mut EpisodeState, obs: Tensor<3>| {
            for r in 0..b {
                for t in 0..v {
                    if pano.mask[r * v + t] {
                        state
                            .obs_index
                            .insert((r, current_ids[r], t), state.obs_rows + r * v + t);
                    }
                }
            }
            state.obs_blocks.push(obs.reshape([b * v, d]));
            state.obs_rows += b * v;
        };
        let encode_current = || {
            let _s = crate::cost::scope("node_encoder");
            self.node_encoder.forward(views.clone(), &pano_mask)
        };
        let ((encoded, pooled), ghosts) = if self.ghost_encode {
            // COSMO observes view embeddings: the ghosts need not wait for
            // the current node's encoding.
            cache_obs(state, views.clone());
            let state: &EpisodeState = state;
            par.join(encode_current, || self.ghost_vectors(state, map, &device))
        } else {
            let (encoded, pooled) = encode_current();
            cache_obs(state, encoded.clone());
            let ghosts = self.ghost_vectors(state, map, &device);
            ((encoded, pooled), ghosts)
        };
        let ghosts = ghosts?;
        for (r, id) in current_ids.iter().enumerate() {
            state.node_index.insert((r, *id), state.node_rows + r);
        }
        state.node_blocks.push(pooled);
        state.node_rows += b;

        // Map token matrix: zeros for stop / pad, cached vectors, ghost vectors.
        let n_ghost = ghosts.as_ref().map_or(0, |t| t.dims()[0]);
        let mut sources = vec![Tensor::<2>::zeros([1, d], &device)];
        sources.extend(state.node_blocks.iter().cloned());
        if let Some(gv) = ghosts {
            sources.push(gv);
        }
        let sources = Tensor::cat(sources, 0);
        let mut token_src = vec![0i64; b * g];
        let mut ghost_ord = 0usize;
        for r in 0..b {
            for t in 0..g {
                let i = r * g + t;
                token_src[i] = match map.kinds[i] {
                    NodeKind::Stop | NodeKind::Pad => 0,
                    NodeKind::Visited | NodeKind::Current => {
                        let row = state.node_index.get(&(r, map.node_ids[i])).ok_or_else(|| CosmoError::Input {
                            field: "map.kinds",
                            detail: format!(
                                "row {r} token {t}: visited node {} was never current in this episode",
                                map.node_ids[i]
                            ),
                        })?;
                        1 + *row as i64
                    }
                    NodeKind::Ghost => {
                        ghost_ord += 1;
                        (state.node_rows + ghost_ord) as i64
                    }
                };
            }
        }
        debug_assert_eq!(ghost_ord, n_ghost);
        let map_x = sources
            .select(0, int_tensor(token_src, [b * g], &device))
            .reshape([b, g, d]);

        // Global branch over [stop] + map nodes.
        let map_mask_v: Vec<bool> = map.kinds.iter().map(|k| *k != NodeKind::Pad).collect();
        let map_mask = bool_tensor(&map_mask_v, [b, g], &device);
        let text_mask_add = additive_mask(&state.text_mask);
        let local_mask_add = text_mask_add.clone();
        let state: &EpisodeState = state;
        let global = || {
            let _s = crate::cost::scope("global");
            let pos = float_tensor(&map.pos, [b, g, 7], &device);
            let steps = int_tensor(map.step_ids.clone(), [b, g], &device);
            let x = map_x
                + self.step_embedding.forward(steps)
                + ops::layer_norm(&self.global_pos_norm, ops::linear(&self.global_pos, pos));
            let dist = float_tensor(&map.dist, [b, g, g, 1], &device);
            let bias = self.graph_bias.forward(dist).reshape([b, g, g]);
            let ctx = TextContext {
                text: state.text.clone(),
                mask: &state.text_mask,
                mask_add: text_mask_add.clone(),
                stages: &state.global_text,
            };
            self.global.forward(x, &map_mask, Some(bias), &ctx)
        };

        // Local branch over [stop] + current-node tokens.
        let local = || {
            let _s = crate::cost::scope("local");
            let pos = float_tensor(&pano.local_pos, [b, v + 1, 14], &device);
            let tokens = Tensor::cat(vec![Tensor::<3>::zeros([b, 1, d], &device), encoded], 1);
            let x =
                tokens + ops::layer_norm(&self.local_pos_norm, ops::linear(&self.local_pos, pos));
            let mut lm = Vec::with_capacity(b * (v + 1));
            for r in 0..b {
                lm.push(true);
                lm.extend_from_slice(&pano.mask[r * v..(r + 1) * v]);
            }
            let local_mask = bool_tensor(&lm, [b, v + 1], &device);
            let ctx = TextContext {
                text: state.text.clone(),
                mask: &state.text_mask,
                mask_add: local_mask_add,
                stages: &state.local_text,
            };
            self.local.forward(x, &local_mask, None, &ctx)
        };
        let (global_x, local_x) = par.join(global, local);

        let _s = crate::cost::scope("heads");
        Ok(self.heads(global_x, local_x, pano, map, &device))
    }

    /// A teacher-forced episode: the text once, then each step's inputs in
    /// order (the caller decides the actions, e.g. the expert's). Under an
    /// autodiff device the outputs share one graph, so a loss summed over
    /// steps needs one backward.
    pub fn forward_episode(
        &self,
        text: &TextBatch,
        steps: &[(PanoBatch, MapBatch)],
        device: &Device,
    ) -> Result<Vec<StepOutput>, CosmoError> {
        let mut state = self.begin_episode(text, device)?;
        steps
            .iter()
            .map(|(p, m)| self.step(&mut state, p, m))
            .collect()
    }

    /// Ghost node vectors [n_ghost, D] in (row, token) order, or None.
    fn ghost_vectors(
        &self,
        state: &EpisodeState,
        map: &MapBatch,
        device: &Device,
    ) -> Result<Option<Tensor<2>>, CosmoError> {
        let g = map.tokens;
        let mut lists = Vec::new();
        for (i, k) in map.kinds.iter().enumerate() {
            if *k != NodeKind::Ghost {
                continue;
            }
            let r = i / g;
            let rows: Result<Vec<usize>, CosmoError> = map.ghost_observers[i]
                .iter()
                .map(|(id, view)| {
                    state
                        .obs_index
                        .get(&(r, *id, *view))
                        .copied()
                        .ok_or_else(|| CosmoError::Input {
                            field: "map.ghost_observers",
                            detail: format!(
                                "row {r} token {}: observer node {id} view {view} was never observed as current",
                                i % g
                            ),
                        })
                })
                .collect();
            lists.push(rows?);
        }
        if lists.is_empty() {
            return Ok(None);
        }
        let (n, m, d) = (
            lists.len(),
            lists.iter().map(Vec::len).max().unwrap_or(1),
            self.d(),
        );
        let mut idx = vec![0i64; n * m];
        let mut mask = vec![false; n * m];
        for (j, rows) in lists.iter().enumerate() {
            for (k, row) in rows.iter().enumerate() {
                idx[j * m + k] = *row as i64;
                mask[j * m + k] = true;
            }
        }
        let all = Tensor::cat(state.obs_blocks.clone(), 0);
        let tokens = all
            .select(0, int_tensor(idx, [n * m], device))
            .reshape([n, m, d]);
        let mask = bool_tensor(&mask, [n, m], device);
        let _s = crate::cost::scope("node_encoder");
        Ok(Some(if self.ghost_encode {
            self.node_encoder.forward(tokens, &mask).1
        } else {
            ops::masked_mean(tokens, mask)
        }))
    }

    fn heads(
        &self,
        global_x: Tensor<3>,
        local_x: Tensor<3>,
        pano: &PanoBatch,
        map: &MapBatch,
        device: &Device,
    ) -> StepOutput {
        let [b, g, d] = global_x.dims();
        let v = pano.tokens;
        let global_scores = self.global_head.forward(global_x.clone());
        let local_scores = self.local_head.forward(local_x.clone());
        let stops = Tensor::cat(
            vec![global_x.narrow(1, 0, 1), local_x.clone().narrow(1, 0, 1)],
            2,
        )
        .reshape([b, 1, 2 * d]);
        let w = activation::sigmoid(self.fuse_head.forward(stops)); // [B,1]

        // Routing of local scores onto map tokens (DUET's backtracking rule).
        let mut routing = vec![0f32; b * (v + 1) * g];
        let mut fused_valid = vec![false; b * g];
        let mut local_valid = vec![false; b * (v + 1)];
        for r in 0..b {
            let kinds = &map.kinds[r * g..(r + 1) * g];
            let at = |l: usize, t: usize| (r * (v + 1) + l) * g + t;
            routing[at(0, 0)] = 1.0;
            local_valid[r * (v + 1)] = true;
            let mut is_cand = vec![false; g];
            let mut visited_cands = Vec::new();
            for t in 0..v {
                let i = r * v + t;
                if !pano.mask[i] || pano.nav_types[i] != 1 || pano.cand_map_token[i] < 1 {
                    continue;
                }
                local_valid[r * (v + 1) + 1 + t] = true;
                let node = pano.cand_map_token[i] as usize;
                if node < g && kinds[node] == NodeKind::Ghost {
                    is_cand[node] = true;
                    routing[at(1 + t, node)] = 1.0;
                } else {
                    visited_cands.push(1 + t);
                }
            }
            for (t, k) in kinds.iter().enumerate() {
                fused_valid[r * g + t] = t == 0 || *k == NodeKind::Ghost;
                if *k == NodeKind::Ghost && !is_cand[t] {
                    for l in &visited_cands {
                        routing[at(*l, t)] = 1.0;
                    }
                }
            }
        }
        let routing = float_tensor(&routing, [b, v + 1, g], device);
        let fused_mask = bool_tensor(&fused_valid, [b, g], device);
        let local_mask = bool_tensor(&local_valid, [b, v + 1], device);
        let fused = fuse(
            global_scores.clone(),
            local_scores.clone(),
            w.clone(),
            routing,
            fused_mask.clone(),
        );
        let global = (global_scores * w.clone()).mask_fill(fused_mask.clone().bool_not(), MASKED);
        let local = (local_scores * (w.neg() + 1.0)).mask_fill(local_mask.bool_not(), MASKED);
        let objects = self.og_head.as_ref().map(|h| {
            let obj: Vec<bool> = (0..b * v)
                .map(|i| pano.mask[i] && pano.nav_types[i] == 2)
                .collect();
            let obj = bool_tensor(&obj, [b, v], device);
            h.forward(local_x.clone().narrow(1, 1, v))
                .mask_fill(obj.bool_not(), MASKED)
        });
        StepOutput {
            fused,
            fused_mask,
            global,
            local,
            objects,
            local_tokens: local_x,
        }
    }
}
