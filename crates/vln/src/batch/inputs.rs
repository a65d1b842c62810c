//! Host-side model inputs for one navigation step of a batch of episodes, in
//! plain vectors (row-major, batch first). Conventions shared by all:
//! - every sequence keeps its valid tokens first and padding after them, and
//!   masks say which are valid (true); padding values are ignored;
//! - features follow DUET (DESIGN §5).

/// A batch that breaks the conventions above: the field and what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("model input `{field}`: {detail}")]
pub struct InputError {
    pub field: &'static str,
    pub detail: String,
}

/// Instructions, `[CLS] wordpieces [SEP]` then padding, once per episode.
#[derive(Clone, Debug, PartialEq)]
pub struct TextBatch {
    pub batch: usize,
    /// Padded length L (at most the encoder's 512 positions).
    pub len: usize,
    /// [batch * len] WordPiece ids (bert-base-uncased vocabulary).
    pub ids: Vec<i64>,
    /// [batch * len] true for real tokens; a prefix of each row.
    pub mask: Vec<bool>,
}

/// The current node's panorama for each episode.
///
/// Tokens: the node's 36 views in a [`super::PanoOrder`] (by default view-index
/// order, token t = view t), then its objects (REVERIE), then padding.
#[derive(Clone, Debug, PartialEq)]
pub struct PanoBatch {
    pub batch: usize,
    /// Padded token count V.
    pub tokens: usize,
    /// Feature width F (768 for ViT-B/16 features; logits, if any, stripped).
    pub feat_dim: usize,
    /// [batch * V * F] view / object features.
    pub feats: Vec<f32>,
    /// [batch * V * 7] location features relative to the agent's current
    /// heading h and elevation e: views `[sin h, cos h, sin e, cos e, 1, 1, 1]`,
    /// objects `[sin h, cos h, sin e, cos e, bh/480, bw/640, bh*bw/(480*640)]`.
    pub loc: Vec<f32>,
    /// [batch * V] 0 = other view, 1 = navigable candidate view, 2 = object.
    pub nav_types: Vec<i64>,
    /// [batch * V] valid tokens.
    pub mask: Vec<bool>,
    /// [batch * V] for candidate views, the index (1..G) of the map token of
    /// the neighbour it leads to in this step's [`MapBatch`]; -1 otherwise.
    pub cand_map_token: Vec<i64>,
    /// [batch * (V + 1) * 14] position features of the local tokens; row 0 is
    /// the `[stop]` token and row 1 + t is token t. Columns 0..7: the current
    /// node's 7-d position feature relative to the episode's start node (same
    /// in every row); columns 7..14: for candidate views the neighbour's 7-d
    /// position feature relative to the current node, zeros in other rows.
    pub local_pos: Vec<f32>,
}

/// Kind of a map token.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeKind {
    /// Token 0 of every map.
    Stop,
    /// Visited earlier, not the current node (its cached vector is reused).
    Visited,
    /// The node the agent stands on (encoded from this step's panorama).
    Current,
    /// Seen as a candidate from a visited node but never visited.
    Ghost,
    /// Padding after the valid tokens.
    Pad,
}

/// The topological map for each episode.
///
/// Tokens: `[stop]`, then the map's nodes in any order (DUET: visited then
/// ghosts), then padding. Each valid row has exactly one `Current` token.
#[derive(Clone, Debug, PartialEq)]
pub struct MapBatch {
    pub batch: usize,
    /// Padded token count G (including `[stop]`).
    pub tokens: usize,
    /// [batch * G] token kinds (token 0 `Stop`, padding `Pad`).
    pub kinds: Vec<NodeKind>,
    /// [batch * G] the caller's id for each node, stable for the whole
    /// episode and unique within it (e.g. the order in which nodes entered the
    /// map); -1 for stop and padding. Caches are keyed by (row, id).
    pub node_ids: Vec<i64>,
    /// [batch * G] for ghost tokens, every observation of the node: (id of the
    /// visited node that saw it, the pano token there of the candidate view
    /// pointing at it); empty for other tokens. Those nodes must have been `Current` at an
    /// earlier (or this) step of the episode.
    pub ghost_observers: Vec<Vec<(i64, usize)>>,
    /// [batch * G * 7] position feature relative to the current node:
    /// `[sin dh, cos dh, sin de, cos de, euclid/30, graph_dist/30, graph_steps/10]`;
    /// zeros for stop.
    pub pos: Vec<f32>,
    /// [batch * G] step embedding ids (< max_steps): the step (1-based) at which
    /// a visited / current node was last visited, 0 for stop and ghosts.
    pub step_ids: Vec<i64>,
    /// [batch * G * G] pairwise shortest-path distances between map nodes in
    /// metres / 30 (DUET's scaling); 0 in the stop row and column.
    pub dist: Vec<f32>,
}

fn check_len<T>(field: &'static str, v: &[T], want: usize) -> Result<(), InputError> {
    if v.len() != want {
        return Err(InputError {
            field,
            detail: format!("expected {want} values, got {}", v.len()),
        });
    }
    Ok(())
}

fn check_prefix(field: &'static str, mask: &[bool], row: usize) -> Result<(), InputError> {
    for (b, r) in mask.chunks(row.max(1)).enumerate() {
        let n = r.iter().take_while(|m| **m).count();
        if r[n..].iter().any(|m| *m) {
            return Err(InputError {
                field,
                detail: format!("row {b}: valid tokens must come before padding"),
            });
        }
    }
    Ok(())
}

impl TextBatch {
    pub fn validate(&self) -> Result<(), InputError> {
        check_len("text.ids", &self.ids, self.batch * self.len)?;
        check_len("text.mask", &self.mask, self.batch * self.len)?;
        check_prefix("text.mask", &self.mask, self.len)?;
        if self
            .mask
            .chunks(self.len.max(1))
            .any(|r| !r.first().copied().unwrap_or(false))
        {
            return Err(InputError {
                field: "text.mask",
                detail: "every instruction needs at least one token".into(),
            });
        }
        Ok(())
    }
}

impl PanoBatch {
    pub fn validate(&self) -> Result<(), InputError> {
        let (b, v) = (self.batch, self.tokens);
        check_len("pano.feats", &self.feats, b * v * self.feat_dim)?;
        check_len("pano.loc", &self.loc, b * v * 7)?;
        check_len("pano.nav_types", &self.nav_types, b * v)?;
        check_len("pano.mask", &self.mask, b * v)?;
        check_len("pano.cand_map_token", &self.cand_map_token, b * v)?;
        check_len("pano.local_pos", &self.local_pos, b * (v + 1) * 14)?;
        check_prefix("pano.mask", &self.mask, v)?;
        if let Some(t) = self.nav_types.iter().find(|t| !(0..=2).contains(*t)) {
            return Err(InputError {
                field: "pano.nav_types",
                detail: format!("expected 0, 1 or 2, got {t}"),
            });
        }
        Ok(())
    }
}

impl MapBatch {
    pub fn validate(&self) -> Result<(), InputError> {
        let (b, g) = (self.batch, self.tokens);
        check_len("map.kinds", &self.kinds, b * g)?;
        check_len("map.node_ids", &self.node_ids, b * g)?;
        check_len("map.ghost_observers", &self.ghost_observers, b * g)?;
        check_len("map.pos", &self.pos, b * g * 7)?;
        check_len("map.step_ids", &self.step_ids, b * g)?;
        check_len("map.dist", &self.dist, b * g * g)?;
        let valid: Vec<bool> = self.kinds.iter().map(|k| *k != NodeKind::Pad).collect();
        check_prefix("map.kinds", &valid, g)?;
        for (row, kinds) in self.kinds.chunks(g.max(1)).enumerate() {
            if kinds.first() != Some(&NodeKind::Stop) || kinds[1..].contains(&NodeKind::Stop) {
                return Err(InputError {
                    field: "map.kinds",
                    detail: format!("row {row}: token 0 and only token 0 must be Stop"),
                });
            }
            if kinds.iter().filter(|k| **k == NodeKind::Current).count() != 1 {
                return Err(InputError {
                    field: "map.kinds",
                    detail: format!("row {row}: expected exactly one Current node"),
                });
            }
            for (t, k) in kinds.iter().enumerate() {
                let i = row * g + t;
                let id = self.node_ids[i];
                let real = matches!(k, NodeKind::Visited | NodeKind::Current | NodeKind::Ghost);
                if real && id < 0 {
                    return Err(InputError {
                        field: "map.node_ids",
                        detail: format!("row {row} token {t}: nodes need an id >= 0"),
                    });
                }
                if (*k == NodeKind::Ghost) == self.ghost_observers[i].is_empty() {
                    return Err(InputError {
                        field: "map.ghost_observers",
                        detail: format!("row {row} token {t}: ghost nodes, and only they, need at least one observer"),
                    });
                }
            }
        }
        Ok(())
    }

    /// The map token of the current node in row `b`.
    pub fn current_token(&self, b: usize) -> usize {
        let g = self.tokens;
        self.kinds[b * g..(b + 1) * g]
            .iter()
            .position(|k| *k == NodeKind::Current)
            .expect("validated: one Current node")
    }
}

/// Pads each row of a [batch * old * width] vector to [batch * new * width] with `fill`.
fn pad_rows<T: Clone>(
    v: &[T],
    batch: usize,
    old: usize,
    new: usize,
    width: usize,
    fill: T,
) -> Vec<T> {
    let mut out = Vec::with_capacity(batch * new * width);
    for r in 0..batch {
        out.extend_from_slice(&v[r * old * width..(r + 1) * old * width]);
        out.extend(std::iter::repeat_n(fill.clone(), (new - old) * width));
    }
    out
}

fn stack<T: Clone>(parts: impl Iterator<Item = Vec<T>>) -> Vec<T> {
    parts.flatten().collect()
}

impl TextBatch {
    /// The same batch padded to `len` tokens (id 0, masked).
    pub fn padded_to(&self, len: usize) -> Self {
        assert!(
            len >= self.len,
            "cannot pad {} tokens down to {len}",
            self.len
        );
        Self {
            batch: self.batch,
            len,
            ids: pad_rows(&self.ids, self.batch, self.len, len, 1, 0),
            mask: pad_rows(&self.mask, self.batch, self.len, len, 1, false),
        }
    }

    /// Rows of several batches in one, padded to the longest.
    pub fn concat(parts: &[Self]) -> Self {
        let len = parts.iter().map(|p| p.len).max().unwrap_or(0);
        let padded: Vec<Self> = parts.iter().map(|p| p.padded_to(len)).collect();
        Self {
            batch: parts.iter().map(|p| p.batch).sum(),
            len,
            ids: stack(padded.iter().map(|p| p.ids.clone())),
            mask: stack(padded.iter().map(|p| p.mask.clone())),
        }
    }
}

impl PanoBatch {
    /// The same batch padded to `tokens` tokens (zeros, masked).
    pub fn padded_to(&self, tokens: usize) -> Self {
        let (b, v) = (self.batch, self.tokens);
        assert!(tokens >= v, "cannot pad {v} tokens down to {tokens}");
        let mut local_pos = Vec::with_capacity(b * (tokens + 1) * 14);
        for r in 0..b {
            local_pos.extend_from_slice(&self.local_pos[r * (v + 1) * 14..(r + 1) * (v + 1) * 14]);
            local_pos.extend(std::iter::repeat_n(0.0, (tokens - v) * 14));
        }
        Self {
            batch: b,
            tokens,
            feat_dim: self.feat_dim,
            feats: pad_rows(&self.feats, b, v, tokens, self.feat_dim, 0.0),
            loc: pad_rows(&self.loc, b, v, tokens, 7, 0.0),
            nav_types: pad_rows(&self.nav_types, b, v, tokens, 1, 0),
            mask: pad_rows(&self.mask, b, v, tokens, 1, false),
            cand_map_token: pad_rows(&self.cand_map_token, b, v, tokens, 1, -1),
            local_pos,
        }
    }

    pub fn concat(parts: &[Self]) -> Self {
        let tokens = parts.iter().map(|p| p.tokens).max().unwrap_or(0);
        let padded: Vec<Self> = parts.iter().map(|p| p.padded_to(tokens)).collect();
        Self {
            batch: parts.iter().map(|p| p.batch).sum(),
            tokens,
            feat_dim: parts.first().map_or(0, |p| p.feat_dim),
            feats: stack(padded.iter().map(|p| p.feats.clone())),
            loc: stack(padded.iter().map(|p| p.loc.clone())),
            nav_types: stack(padded.iter().map(|p| p.nav_types.clone())),
            mask: stack(padded.iter().map(|p| p.mask.clone())),
            cand_map_token: stack(padded.iter().map(|p| p.cand_map_token.clone())),
            local_pos: stack(padded.iter().map(|p| p.local_pos.clone())),
        }
    }
}

impl MapBatch {
    /// The same batch padded to `tokens` tokens (`Pad`, zeros).
    pub fn padded_to(&self, tokens: usize) -> Self {
        let (b, g) = (self.batch, self.tokens);
        assert!(tokens >= g, "cannot pad {g} tokens down to {tokens}");
        let mut dist = Vec::with_capacity(b * tokens * tokens);
        for r in 0..b {
            for i in 0..tokens {
                for j in 0..tokens {
                    dist.push(if i < g && j < g {
                        self.dist[(r * g + i) * g + j]
                    } else {
                        0.0
                    });
                }
            }
        }
        Self {
            batch: b,
            tokens,
            kinds: pad_rows(&self.kinds, b, g, tokens, 1, NodeKind::Pad),
            node_ids: pad_rows(&self.node_ids, b, g, tokens, 1, -1),
            ghost_observers: pad_rows(&self.ghost_observers, b, g, tokens, 1, Vec::new()),
            pos: pad_rows(&self.pos, b, g, tokens, 7, 0.0),
            step_ids: pad_rows(&self.step_ids, b, g, tokens, 1, 0),
            dist,
        }
    }

    pub fn concat(parts: &[Self]) -> Self {
        let tokens = parts.iter().map(|p| p.tokens).max().unwrap_or(0);
        let padded: Vec<Self> = parts.iter().map(|p| p.padded_to(tokens)).collect();
        Self {
            batch: parts.iter().map(|p| p.batch).sum(),
            tokens,
            kinds: stack(padded.iter().map(|p| p.kinds.clone())),
            node_ids: stack(padded.iter().map(|p| p.node_ids.clone())),
            ghost_observers: stack(padded.iter().map(|p| p.ghost_observers.clone())),
            pos: stack(padded.iter().map(|p| p.pos.clone())),
            step_ids: stack(padded.iter().map(|p| p.step_ids.clone())),
            dist: stack(padded.iter().map(|p| p.dist.clone())),
        }
    }
}
