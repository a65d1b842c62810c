//! The episodes, graphs and features a run trains and evaluates on, in one
//! place: built from a synthetic world generated in-process (the world's
//! connectivity is written to the run folder so the `vln` environment loads
//! it as it loads real scans).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

use rayon::prelude::*;

use vln::env::EpisodeSpec;
use vln::graph::{Connectivity, ScanGraph};
use vln::synth::{self, Split, SynthWorld};

use crate::error::CosmoError;

use super::checkpoint::atomic_write;
use super::vocab::WordVocab;

/// One instruction-following episode.
#[derive(Clone, Debug)]
pub struct NavItem {
    pub instr_id: String,
    pub scan: String,
    /// Ground-truth path (graph indices of `scan`).
    pub path: Vec<usize>,
    pub heading: f64,
    /// `[CLS] .. [SEP]` token ids.
    pub tokens: Vec<u32>,
    /// Goal viewpoints (R2R: the path's end).
    pub goals: Vec<usize>,
}

pub struct NavData {
    pub conn: Connectivity,
    pub graphs: HashMap<String, Arc<ScanGraph>>,
    pub splits: BTreeMap<String, Vec<NavItem>>,
    pub vocab: WordVocab,
    pub feat_dim: usize,
    /// Per scan, per viewpoint: 36 x feat_dim view features (logits stripped).
    features: HashMap<String, Vec<Vec<f32>>>,
}

impl NavData {
    /// Builds the data of a synthetic world (R2R task). The connectivity,
    /// the R2R annotations and `synth.json` are written under `dir` (the
    /// layout of a dataset folder, so the baselines and the evaluator read
    /// them); features stay in memory, as they may have any width.
    pub fn from_synth(world: &SynthWorld, dir: &Path, max_len: usize) -> Result<Self, CosmoError> {
        let conn_dir = dir.join("connectivity");
        for (h, house) in world.houses.iter().enumerate() {
            let text = synth::write::connectivity_json(world, h).to_string();
            atomic_write(
                &conn_dir.join(format!("{}_connectivity.json", house.scan)),
                text.as_bytes(),
            )?;
        }
        let vocab = WordVocab::build(
            world
                .r2r_split(Split::Train)
                .flat_map(|it| it.instructions.iter().map(String::as_str)),
        );
        // DUET's preprocessed layout: the token ids ride along as `instr_encodings`.
        for sp in synth::SPLITS {
            let mut v = synth::write::r2r_json(world, sp);
            for item in v.as_array_mut().into_iter().flatten() {
                let enc: Vec<Vec<u32>> = item["instructions"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|t| vocab.encode(t.as_str().unwrap_or(""), max_len))
                    .collect();
                item["instr_encodings"] = serde_json::json!(enc);
            }
            atomic_write(
                &dir.join("R2R").join(format!("R2R_{}.json", sp.name())),
                v.to_string().as_bytes(),
            )?;
        }
        atomic_write(
            &dir.join("synth.json"),
            synth::write::config_json(&world.config)
                .to_string()
                .as_bytes(),
        )?;
        let conn = Connectivity::new(&conn_dir).map_err(vln_err)?;
        let mut graphs = HashMap::new();
        for house in &world.houses {
            graphs.insert(house.scan.clone(), conn.scan(&house.scan).map_err(vln_err)?);
        }
        let mut splits = BTreeMap::new();
        for split in [Split::Train, Split::ValSeen, Split::ValUnseen] {
            let mut items = Vec::new();
            for it in world.r2r_split(split) {
                let scan = world.houses[it.house].scan.clone();
                for (j, instr) in it.instructions.iter().enumerate() {
                    items.push(NavItem {
                        instr_id: format!("{}_{j}", it.path_id),
                        scan: scan.clone(),
                        path: it.path.clone(),
                        heading: it.heading,
                        tokens: vocab.encode(instr, max_len),
                        goals: vec![*it.path.last().expect("paths are non-empty")],
                    });
                }
            }
            splits.insert(split.name().to_string(), items);
        }
        let f = world.config.feature_dim;
        let features: HashMap<String, Vec<Vec<f32>>> = world
            .houses
            .par_iter()
            .enumerate()
            .map(|(h, house)| {
                let rows = world.config.feature_dim + world.config.logit_dim;
                let per_vp = (0..house.n())
                    .map(|vp| {
                        let all = world.view_features(h, vp);
                        all.chunks(rows)
                            .flat_map(|r| r[..f].iter().copied())
                            .collect()
                    })
                    .collect();
                (house.scan.clone(), per_vp)
            })
            .collect();
        Ok(NavData {
            conn,
            graphs,
            splits,
            vocab,
            feat_dim: f,
            features,
        })
    }

    pub fn split(&self, name: &str) -> Result<&[NavItem], CosmoError> {
        self.splits
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| CosmoError::Config {
                file: "<data>".into(),
                key: "split".into(),
                detail: format!(
                    "unknown split `{name}` (have {:?})",
                    self.splits.keys().collect::<Vec<_>>()
                ),
            })
    }

    /// 36 x feat_dim features of a viewpoint.
    pub fn view_features(&self, scan: &str, vp: usize) -> &[f32] {
        &self.features[scan][vp]
    }

    pub fn spec(&self, item: &NavItem) -> EpisodeSpec {
        let g = &self.graphs[&item.scan];
        EpisodeSpec {
            instr_id: item.instr_id.clone(),
            scan: item.scan.clone(),
            start: g.id(item.path[0]).to_string(),
            heading: item.heading,
            path: item.path.iter().map(|&v| g.id(v).to_string()).collect(),
            goals: item.goals.iter().map(|&v| g.id(v).to_string()).collect(),
        }
    }
}

pub fn vln_err(e: vln::Error) -> CosmoError {
    CosmoError::Load {
        file: "<vln>".into(),
        detail: e.to_string(),
    }
}
