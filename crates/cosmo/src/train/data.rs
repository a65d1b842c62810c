//! The episodes, graphs and features a run trains and evaluates on, in one
//! place, from either source:
//!
//! - [`NavData::from_synth`]: a synthetic world generated in-process (its
//!   connectivity and annotations are written to the run folder so the `vln`
//!   environment loads them as it loads real scans); word-vocabulary ids,
//!   features in memory (any width). Built in the `synthetic` submodule.
//! - [`NavData::from_files`]: a dataset folder in DUET's layout
//!   (`connectivity/`, `R2R/R2R_<split>[_enc].json`, `features/views.hdf5`;
//!   REVERIE: `REVERIE/`, its BBoxes and `features/objects.hdf5`),
//!   as researchers have it and as `cosmo synth` writes it; BERT ids,
//!   features read lazily from the HDF5 file through a bounded cache.

use std::collections::{BTreeMap, HashMap};
use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use vln::annotations::{annotation_file, instr_items, load_episodes, Task as AnnTask};
use vln::batch::VpObjects;
use vln::env::EpisodeSpec;
use vln::features::{
    ObjectFeatureStore, ObjectFeatures, ViewFeatureStore, ViewFeatures, FEAT_DIM, LOGIT_DIM,
    MAX_OBJECTS, NUM_VIEWS,
};
use vln::graph::{Connectivity, ScanGraph};
use vln::tokenizer::InstrTokenizer;

use crate::error::{CosmoError, RUN_CONFIG};

use super::runconfig::{Task, DEFAULT_FEATURE_CACHE};
use super::vocab::{Specials, Vocab, BERT_VOCAB};

mod synthetic;

/// The splits a run may use, in the order they are looked for.
pub const RUN_SPLITS: [&str; 3] = ["train", "val_seen", "val_unseen"];

/// Where the view features live.
enum Features {
    /// Per scan, per viewpoint: 36 x feat_dim values, and 36 x logit_dim
    /// class logits kept apart (empty when logit_dim is 0).
    Memory {
        feats: HashMap<String, Vec<Arc<[f32]>>>,
        logits: HashMap<String, Vec<Arc<[f32]>>>,
        logit_dim: usize,
    },
    /// A DUET-layout HDF5 file read lazily; the first `dim` feature columns
    /// are used; `logit_dim` is 1000 when the file carries ImageNet logits.
    Store {
        store: ViewFeatureStore,
        dim: usize,
        logit_dim: usize,
    },
}

/// One viewpoint's 36 x feat_dim features; cheap to clone (shared, never copied
/// unless a file's 768 columns are cut to a narrower `data.feature_dim`).
#[derive(Clone, Debug)]
pub enum ViewRef {
    Shared(Arc<[f32]>),
    Store(Arc<ViewFeatures>),
}

impl Deref for ViewRef {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match self {
            ViewRef::Shared(a) => a,
            ViewRef::Store(v) => &v.feats,
        }
    }
}

/// What [`NavData::from_files`] needs beyond the folder (the `[data]` keys).
#[derive(Clone, Debug, Default)]
pub struct FilesOptions {
    /// Longest instruction in tokens (`[CLS]` and `[SEP]` included).
    pub max_len: usize,
    /// BERT `vocab.txt` or `tokenizer.json`: tokenises instructions that
    /// carry no `instr_encodings`, and fixes the vocabulary size and specials.
    pub vocab: Option<PathBuf>,
    /// View-feature file relative to the folder (default `features/views.hdf5`).
    pub view_features: Option<PathBuf>,
    /// Feature columns used (default: all 768; logits never).
    pub feature_dim: Option<usize>,
    /// When given, the model's `feat_dim`, checked against the file.
    pub model_feat_dim: Option<usize>,
    /// Viewpoints kept decoded per feature file (0: none; default
    /// `runconfig::DEFAULT_FEATURE_CACHE`).
    pub feature_cache: Option<usize>,
    /// Splits read beyond [`RUN_SPLITS`], each required: those a phase
    /// trains on (`pretrain.splits`, `finetune.splits`), e.g. `train_aug`
    /// from `R2R_train_aug[_enc].json`.
    pub extra_splits: Vec<String>,
}

/// The default view-feature file of a dataset folder.
pub const DEFAULT_VIEW_FEATURES: &str = "features/views.hdf5";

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
    /// Goal viewpoints the expert steers to (R2R: the path's end; REVERIE
    /// as loaded: the target's goals, narrowed to one per training draw).
    pub goals: Vec<usize>,
    /// REVERIE: the object to find.
    pub target: Option<ObjTarget>,
    /// A training draw's off-path viewpoint (graph index) that a
    /// teacher-forced rollout walks to before it follows the expert (SAP's
    /// detours, see [`super::pretrain::with_detour`]); None as loaded.
    pub detour: Option<usize>,
}

/// The target object of a REVERIE episode.
#[derive(Clone, Debug)]
pub struct ObjTarget {
    pub obj_id: String,
    /// Every viewpoint from which the object is visible (REVERIE's goals,
    /// obj2vps); kept whole when training narrows `NavItem::goals`.
    pub goals: Vec<usize>,
}

/// Cuts a stored viewpoint's objects to the first `dim` feature columns
/// (logits stripped, as the views').
pub fn objects_from_store(o: &ObjectFeatures, dim: usize) -> VpObjects {
    let width = if o.is_empty() {
        dim
    } else {
        o.feats.len() / o.len()
    };
    VpObjects {
        feats: o
            .feats
            .chunks_exact(width.max(1))
            .flat_map(|r| r[..dim.min(r.len())].iter().copied())
            .collect(),
        directions: o.directions.clone(),
        sizes: o.sizes.clone(),
        obj_ids: o.obj_ids.clone(),
    }
}

/// Where the object features live (REVERIE only).
enum Objects {
    Memory(HashMap<String, Vec<Arc<VpObjects>>>),
    Store {
        store: ObjectFeatureStore,
        dim: usize,
    },
}

pub struct NavData {
    pub conn: Connectivity,
    pub graphs: HashMap<String, Arc<ScanGraph>>,
    pub splits: BTreeMap<String, Vec<NavItem>>,
    /// The annotation file each split was read from (synthetic data: the
    /// file written under the world folder).
    pub split_files: BTreeMap<String, PathBuf>,
    pub vocab: Vocab,
    /// The special ids of `vocab` (padding, MLM masking).
    pub specials: Specials,
    pub feat_dim: usize,
    /// Which annotations the splits hold (REVERIE items carry targets and
    /// the data carries object features).
    pub task: Task,
    features: Features,
    objects: Option<Objects>,
}

impl NavData {
    /// Reads a dataset folder in DUET's layout (R2R task): the graphs of
    /// `connectivity/`, the splits train (required), val_seen and val_unseen
    /// (when present) of `R2R/`, and the view features of
    /// `features/views.hdf5` (or `opts.view_features`). Every missing piece
    /// is an error naming the path and what was expected.
    pub fn from_files(dir: &Path, opts: &FilesOptions) -> Result<Self, CosmoError> {
        Self::from_files_task(dir, opts, Task::R2r)
    }

    /// [`NavData::from_files`] for either task. REVERIE reads
    /// `REVERIE/REVERIE_<split>[_enc].json`, the goal viewpoints of each
    /// target from `REVERIE/BBoxes.json` or `REVERIE/BBox/`, and object
    /// features from `features/objects.hdf5` (DUET's object file name too).
    pub fn from_files_task(
        dir: &Path,
        opts: &FilesOptions,
        task: Task,
    ) -> Result<Self, CosmoError> {
        let ann = match task {
            Task::R2r => AnnTask::R2r,
            Task::Reverie => AnnTask::Reverie,
        };
        let ann_dir = vln::annotations::task_dir(ann);
        let cache = opts.feature_cache.unwrap_or(DEFAULT_FEATURE_CACHE);
        let load = |file: &Path, detail: String| CosmoError::Load {
            file: file.display().to_string(),
            detail,
        };
        if !dir.is_dir() {
            return Err(load(
                dir,
                "data.dir: expected a dataset folder (connectivity/, R2R/, features/views.hdf5)"
                    .into(),
            ));
        }
        let conn_dir = dir.join("connectivity");
        if !conn_dir.is_dir() {
            return Err(load(
                &conn_dir,
                "missing: expected a directory of <scan>_connectivity.json files".into(),
            ));
        }
        let conn = Connectivity::new(&conn_dir).map_err(vln_err)?;
        let tok = match &opts.vocab {
            None => None,
            Some(p) => Some(
                InstrTokenizer::from_file(p)
                    .and_then(|t| t.with_max_len(opts.max_len.max(2)))
                    .map_err(|e| CosmoError::Config {
                        file: p.display().to_string(),
                        key: "data.vocab".into(),
                        detail: e.to_string(),
                    })?,
            ),
        };
        let (specials, vocab_size) = match &tok {
            Some(t) => (Specials::of_tokenizer(t), t.vocab_size()),
            None => (Specials::BERT, BERT_VOCAB),
        };
        let obj2vps = match task {
            Task::R2r => None,
            Task::Reverie => {
                let src = vln::annotations::bbox_source(dir).ok_or_else(|| {
                    load(
                        &dir.join("REVERIE").join("BBoxes.json"),
                        "missing: REVERIE needs BBox annotations (REVERIE/BBoxes.json or REVERIE/BBox/) for the goal viewpoints".into(),
                    )
                })?;
                Some(vln::metrics::bbox::Obj2Vps::load(&src, None).map_err(vln_err)?)
            }
        };
        let mut graphs: HashMap<String, Arc<ScanGraph>> = HashMap::new();
        let mut splits = BTreeMap::new();
        let mut split_files = BTreeMap::new();
        let wanted = RUN_SPLITS
            .iter()
            .copied()
            .chain(opts.extra_splits.iter().map(String::as_str));
        for split in wanted {
            if splits.contains_key(split) {
                continue;
            }
            let Some(file) = annotation_file(dir, ann, split) else {
                // Only the validation splits may be absent.
                let optional = split != "train" && RUN_SPLITS.contains(&split);
                if !optional {
                    return Err(load(
                        &dir.join(ann_dir).join(format!("{ann_dir}_{split}.json")),
                        format!("missing: the {split} split's annotations are required, a phase trains on them (also looked for {ann_dir}_{split}_enc.json)"),
                    ));
                }
                continue;
            };
            let episodes = load_episodes(ann, &file).map_err(vln_err)?;
            if tok.is_none() && episodes.iter().any(|e| e.encodings.is_none()) {
                return Err(CosmoError::Config {
                    file: file.display().to_string(),
                    key: "data.vocab".into(),
                    detail: "items without `instr_encodings` need a vocabulary to tokenise their instructions: set data.vocab to BERT's vocab.txt or tokenizer.json".into(),
                });
            }
            let raw =
                instr_items(&episodes, tok.as_ref(), obj2vps.as_ref(), &file).map_err(vln_err)?;
            let mut items = Vec::with_capacity(raw.len());
            for it in raw {
                let g = match graphs.get(&it.scan) {
                    Some(g) => g.clone(),
                    None => {
                        let g = conn.scan(&it.scan).map_err(|e| {
                            load(
                                &conn.file_of(&it.scan),
                                format!(
                                    "connectivity of scan {} (used by {}): {e}",
                                    it.scan,
                                    file.display()
                                ),
                            )
                        })?;
                        graphs.insert(it.scan.clone(), g.clone());
                        g
                    }
                };
                let index = |vp: &String| {
                    g.index_of(vp).ok_or_else(|| {
                        load(
                            &file,
                            format!(
                                "{}: viewpoint {vp} is not in scan {}'s connectivity",
                                it.instr_id, it.scan
                            ),
                        )
                    })
                };
                let path = it.path.iter().map(index).collect::<Result<Vec<_>, _>>()?;
                let mut goals = it.goals.iter().map(index).collect::<Result<Vec<_>, _>>()?;
                let target = match (task, &it.obj_id) {
                    (Task::Reverie, Some(o)) => Some(ObjTarget {
                        obj_id: o.clone(),
                        goals: goals.clone(),
                    }),
                    _ => None,
                };
                // A target seen from nowhere (or test items): the expert
                // falls back to the annotated end.
                if goals.is_empty() {
                    goals.push(*path.last().expect("paths are non-empty"));
                }
                let tokens = truncate(it.instr_encoding, opts.max_len);
                if let Some(&bad) = tokens.iter().find(|&&t| t as usize >= vocab_size) {
                    return Err(CosmoError::Config {
                        file: file.display().to_string(),
                        key: "instr_encodings".into(),
                        detail: format!(
                            "{}: token id {bad} is outside the vocabulary ({vocab_size} ids{})",
                            it.instr_id,
                            if tok.is_some() {
                                ""
                            } else {
                                ", bert-base-uncased; set data.vocab for another"
                            }
                        ),
                    });
                }
                items.push(NavItem {
                    instr_id: it.instr_id,
                    scan: it.scan,
                    path,
                    heading: it.heading,
                    tokens,
                    goals,
                    target,
                    detour: None,
                });
            }
            splits.insert(split.to_string(), items);
            split_files.insert(split.to_string(), file);
        }
        let feat_path = dir.join(
            opts.view_features
                .as_deref()
                .unwrap_or(Path::new(DEFAULT_VIEW_FEATURES)),
        );
        if !feat_path.is_file() {
            return Err(load(
                &feat_path,
                format!("missing view features: expected an HDF5 file with one ({NUM_VIEWS}, {FEAT_DIM}) or ({NUM_VIEWS}, {}) dataset per viewpoint (set data.view_features for another name)", FEAT_DIM + LOGIT_DIM),
            ));
        }
        let store = ViewFeatureStore::open_with_cache(&feat_path, cache).map_err(vln_err)?;
        // Every viewpoint of every annotated scan must have features.
        let mut scans: Vec<&String> = graphs.keys().collect();
        scans.sort();
        let missing: Vec<String> = scans
            .iter()
            .flat_map(|s| {
                let g = &graphs[*s];
                g.ids()
                    .iter()
                    .filter(|vp| !store.contains(s, vp))
                    .map(|vp| vln::features::feature_key(s, vp))
                    .collect::<Vec<_>>()
            })
            .collect();
        if let Some(first) = missing.first() {
            return Err(load(
                &feat_path,
                format!(
                    "no view features for {} viewpoint(s) of the annotated scans, e.g. dataset {first}",
                    missing.len()
                ),
            ));
        }
        // The file's width, from one table (all share it in DUET's files).
        let width = match scans.first() {
            Some(s) => {
                let v = store.get(s, graphs[*s].id(0)).map_err(vln_err)?;
                FEAT_DIM + v.logits.as_ref().map_or(0, |_| LOGIT_DIM)
            }
            None => FEAT_DIM,
        };
        let columns = if width == FEAT_DIM {
            format!("{width} columns per view")
        } else {
            format!("{width} columns per view: {FEAT_DIM} features + {LOGIT_DIM} ImageNet logits")
        };
        let dim = opts.feature_dim.unwrap_or(FEAT_DIM);
        if dim == 0 || dim > FEAT_DIM {
            return Err(CosmoError::Config {
                file: feat_path.display().to_string(),
                key: "data.feature_dim".into(),
                detail: format!(
                    "{dim}: the file has {columns}; use 1..={FEAT_DIM} (the first columns are taken)"
                ),
            });
        }
        if let Some(m) = opts.model_feat_dim {
            if m != dim {
                return Err(CosmoError::Config {
                    file: feat_path.display().to_string(),
                    key: "model.feat_dim".into(),
                    detail: format!(
                        "model.feat_dim = {m} but the features give {dim} (the file has {columns}{}): set model.feat_dim = {dim}{}",
                        if opts.feature_dim.is_some() { ", data.feature_dim" } else { "" },
                        if m < FEAT_DIM { format!(" or data.feature_dim = {m} to take the first {m} columns") } else { String::new() }
                    ),
                });
            }
        }
        let objects = match task {
            Task::R2r => None,
            Task::Reverie => {
                let path = vln::check::OBJECT_FILES
                    .iter()
                    .map(|n| dir.join("features").join(n))
                    .find(|p| p.is_file())
                    .ok_or_else(|| {
                        load(
                            &dir.join("features").join(vln::check::OBJECT_FILES[0]),
                            "missing object features: REVERIE needs an HDF5 file with one dataset per viewpoint (objects.hdf5, as `cosmo synth` writes, or DUET's obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5)".into(),
                        )
                    })?;
                let store =
                    ObjectFeatureStore::open_with(&path, MAX_OBJECTS, cache).map_err(vln_err)?;
                Some(Objects::Store { store, dim })
            }
        };
        NavData {
            conn,
            graphs,
            splits,
            split_files,
            vocab: Vocab::WordPiece { size: vocab_size },
            specials,
            feat_dim: dim,
            task,
            features: Features::Store {
                store,
                dim,
                logit_dim: width - FEAT_DIM,
            },
            objects,
        }
        .with_train()
    }

    /// The data, refused when its train split holds no episodes (training
    /// draws every batch from it).
    fn with_train(self) -> Result<Self, CosmoError> {
        if self.splits.get("train").is_some_and(|t| !t.is_empty()) {
            return Ok(self);
        }
        Err(CosmoError::Config {
            file: self.split_file("train"),
            key: "train".into(),
            detail: "the train split holds no episodes: training draws its batches from it".into(),
        })
    }

    /// The annotation file of `split`, for messages.
    fn split_file(&self, split: &str) -> String {
        self.split_files
            .get(split)
            .map_or_else(|| "<data>".into(), |f| f.display().to_string())
    }

    /// The episodes of a split to validate on, refused when the data has no
    /// such split or it holds no episodes (means over nothing are NaN, and
    /// no checkpoint would be selected); `key` says where the name came
    /// from (`finetune.eval_splits`, a command's `split`).
    pub fn eval_split(&self, name: &str, key: &str) -> Result<&[NavItem], CosmoError> {
        let items = self.named_split(name, key)?;
        if items.is_empty() {
            return Err(CosmoError::Config {
                file: self.split_file(name),
                key: key.into(),
                detail: format!("the {name} split holds no episodes: nothing to validate on"),
            });
        }
        Ok(items)
    }

    /// Every split of `finetune.eval_splits` is there and holds episodes:
    /// checked when the data is loaded, not at the first validation.
    pub fn check_eval_splits(&self, names: &[String]) -> Result<(), CosmoError> {
        for name in names {
            self.eval_split(name, "finetune.eval_splits")?;
        }
        Ok(())
    }

    /// The split `name` that config key `key` names, refused when the data
    /// has no such split.
    fn named_split(&self, name: &str, key: &str) -> Result<&[NavItem], CosmoError> {
        let hint = match name {
            "train_aug" => "; a synthetic world has it when data.synth.aug_paths > 0",
            _ => "",
        };
        self.splits
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| CosmoError::Config {
                file: RUN_CONFIG.into(),
                key: key.into(),
                detail: format!(
                    "`{name}` is not in the data (have {:?}){hint}",
                    self.splits.keys().collect::<Vec<_>>()
                ),
            })
    }

    /// The pool a phase draws its batches from: the episodes of `names`
    /// (`key` says which config key listed them), in that order.
    pub fn train_pool(&self, names: &[String], key: &str) -> Result<Vec<&NavItem>, CosmoError> {
        let mut pool = Vec::new();
        for name in names {
            pool.extend(self.named_split(name, key)?.iter());
        }
        if pool.is_empty() {
            return Err(CosmoError::Config {
                file: RUN_CONFIG.into(),
                key: key.into(),
                detail: format!("{names:?} hold no episodes to train on"),
            });
        }
        Ok(pool)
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

    /// 36 x feat_dim features of viewpoint `vp` (graph index) of `scan`.
    pub fn view_features(&self, scan: &str, vp: usize) -> Result<ViewRef, CosmoError> {
        match &self.features {
            Features::Memory { feats: m, .. } => m
                .get(scan)
                .and_then(|v| v.get(vp))
                .map(|a| ViewRef::Shared(a.clone()))
                .ok_or_else(|| CosmoError::Load {
                    file: "<synthetic world>".into(),
                    detail: format!("no view features for scan {scan} viewpoint #{vp}"),
                }),
            Features::Store { store, dim, .. } => {
                let g = self.graphs.get(scan).ok_or_else(|| CosmoError::Load {
                    file: store.path().display().to_string(),
                    detail: format!("scan {scan} is in no loaded split"),
                })?;
                let v = store.get(scan, g.id(vp)).map_err(|e| CosmoError::Load {
                    file: store.path().display().to_string(),
                    detail: e.to_string(),
                })?;
                Ok(if *dim == FEAT_DIM {
                    ViewRef::Store(v)
                } else {
                    ViewRef::Shared(
                        v.feats
                            .chunks_exact(FEAT_DIM)
                            .flat_map(|r| r[..*dim].iter().copied())
                            .collect::<Vec<f32>>()
                            .into(),
                    )
                })
            }
        }
    }

    /// The objects of viewpoint `vp` of `scan`: `None` for R2R data (no
    /// object tokens), possibly empty for REVERIE.
    pub fn objects(&self, scan: &str, vp: usize) -> Result<Option<Arc<VpObjects>>, CosmoError> {
        match &self.objects {
            None => Ok(None),
            Some(Objects::Memory(m)) => m
                .get(scan)
                .and_then(|v| v.get(vp))
                .cloned()
                .map(Some)
                .ok_or_else(|| CosmoError::Load {
                    file: "<synthetic world>".into(),
                    detail: format!("no object features for scan {scan} viewpoint #{vp}"),
                }),
            Some(Objects::Store { store, dim }) => {
                let load = |detail: String| CosmoError::Load {
                    file: store.path().display().to_string(),
                    detail,
                };
                let g = self
                    .graphs
                    .get(scan)
                    .ok_or_else(|| load(format!("scan {scan} is in no loaded split")))?;
                // Viewpoints without a dataset simply see no objects.
                if !store.contains(scan, g.id(vp)) {
                    return Ok(Some(Arc::new(VpObjects::default())));
                }
                let o = store.get(scan, g.id(vp)).map_err(|e| load(e.to_string()))?;
                Ok(Some(Arc::new(objects_from_store(&o, *dim))))
            }
        }
    }

    /// The view-feature file, for data read from a folder.
    pub fn feature_file(&self) -> Option<&Path> {
        match &self.features {
            Features::Memory { .. } => None,
            Features::Store { store, .. } => Some(store.path()),
        }
    }

    /// Gives every episode of `split` the instruction of the episode half
    /// the split away (its tokens; paths, goals and targets stay): the
    /// unimodal ablation of Thomason et al. (2019). An agent that follows
    /// the language loses most of its success under it.
    pub fn swap_instructions(&mut self, split: &str) -> Result<(), CosmoError> {
        self.split(split)?;
        let items = self.splits.get_mut(split).expect("checked above");
        let n = items.len();
        let tokens: Vec<Vec<u32>> = items.iter().map(|it| it.tokens.clone()).collect();
        for (k, it) in items.iter_mut().enumerate() {
            it.tokens = tokens[(k + n / 2) % n].clone();
        }
        Ok(())
    }

    /// Width of the views' class logits (0: none; MRC needs them).
    pub fn logit_dim(&self) -> usize {
        match &self.features {
            Features::Memory { logit_dim, .. } | Features::Store { logit_dim, .. } => *logit_dim,
        }
    }

    /// 36 x [`Self::logit_dim`] class logits of viewpoint `vp` of `scan`
    /// (MRC targets); an error when the features carry none.
    pub fn view_logits(&self, scan: &str, vp: usize) -> Result<ViewRef, CosmoError> {
        let missing = |file: String| CosmoError::Load {
            file,
            detail: format!(
                "no class logits for scan {scan} viewpoint #{vp} (MRC needs features with logits)"
            ),
        };
        match &self.features {
            Features::Memory { logits, .. } => logits
                .get(scan)
                .and_then(|v| v.get(vp))
                .map(|a| ViewRef::Shared(a.clone()))
                .ok_or_else(|| missing("<synthetic world>".into())),
            Features::Store { store, .. } => {
                let file = store.path().display().to_string();
                let g = self.graphs.get(scan).ok_or_else(|| missing(file.clone()))?;
                let v = store.get(scan, g.id(vp)).map_err(|e| CosmoError::Load {
                    file: file.clone(),
                    detail: e.to_string(),
                })?;
                v.logits
                    .clone()
                    .map(|l| ViewRef::Shared(l.into()))
                    .ok_or_else(|| missing(file))
            }
        }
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

/// Cuts ids to `max_len`, keeping the trailing [SEP] (as HF truncation does).
fn truncate(mut ids: Vec<u32>, max_len: usize) -> Vec<u32> {
    let max_len = max_len.max(2);
    if ids.len() > max_len {
        let last = *ids.last().expect("non-empty");
        ids.truncate(max_len);
        ids[max_len - 1] = last;
    }
    ids
}

pub fn vln_err(e: vln::Error) -> CosmoError {
    CosmoError::Load {
        file: "<vln>".into(),
        detail: e.to_string(),
    }
}
