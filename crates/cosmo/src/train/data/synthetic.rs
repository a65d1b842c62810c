//! [`NavData::from_synth`] and [`NavData::from_synth_task`]: a synthetic
//! world generated in-process, its connectivity and annotations written to
//! the run folder (so the `vln` environment loads them as it loads real
//! scans), word-vocabulary ids, view (and REVERIE object) features kept in
//! memory at any width.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use serde_json::{Map, Value};

use vln::graph::{Connectivity, ScanGraph};
use vln::synth::{self, Split, SynthWorld};

use crate::error::CosmoError;

use crate::train::checkpoint::atomic_write;
use crate::train::runconfig::Task;
use crate::train::vocab::{Specials, Vocab, WordVocab};

use super::{vln_err, Features, NavData, NavItem, ObjTarget, Objects, VpObjects};

/// The splits whose words make the vocabulary: the training data.
const TRAINING: [Split; 2] = [Split::Train, Split::TrainAug];

/// The splits a run loads: those of files (`super::RUN_SPLITS`), and
/// train_aug when the world has it.
fn run_splits(world: &SynthWorld) -> impl Iterator<Item = Split> {
    synth::write::written_splits(&world.config).filter(|sp| *sp != Split::Test)
}

impl NavData {
    /// Builds the data of a synthetic world (R2R task). The connectivity,
    /// the R2R annotations and `synth.json` are written under `dir` (the
    /// layout of a dataset folder, so the baselines and the evaluator read
    /// them); features stay in memory, as they may have any width.
    pub fn from_synth(world: &SynthWorld, dir: &Path, max_len: usize) -> Result<Self, CosmoError> {
        Self::from_synth_task(world, dir, max_len, Task::R2r)
    }

    /// [`NavData::from_synth`] for either task. REVERIE writes
    /// `REVERIE/REVERIE_<split>.json` and a merged `REVERIE/BBoxes.json`
    /// (what the evaluator and `cosmo baseline --task reverie` read), and
    /// keeps every viewpoint's object rows in memory.
    pub fn from_synth_task(
        world: &SynthWorld,
        dir: &Path,
        max_len: usize,
        task: Task,
    ) -> Result<Self, CosmoError> {
        if task == Task::Reverie {
            return reverie(world, dir, max_len);
        }
        let scans = write_synth_world(world, dir)?;
        let vocab = WordVocab::build(
            TRAINING
                .iter()
                .flat_map(|&sp| world.r2r_split(sp))
                .flat_map(|it| it.instructions.iter().map(String::as_str)),
        );
        let mut split_files = BTreeMap::new();
        for sp in synth::write::written_splits(&world.config) {
            let file = dir.join("R2R").join(format!("R2R_{}.json", sp.name()));
            write_encoded_annotations(synth::write::r2r_json(world, sp), &vocab, max_len, &file)?;
            split_files.insert(sp.name().to_string(), file);
        }
        let mut splits = BTreeMap::new();
        for split in run_splits(world) {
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
                        target: None,
                        detour: None,
                    });
                }
            }
            splits.insert(split.name().to_string(), items);
        }
        assemble(scans, splits, split_files, vocab, world, Task::R2r, None)
    }
}

/// The REVERIE side of [`NavData::from_synth_task`].
fn reverie(world: &SynthWorld, dir: &Path, max_len: usize) -> Result<NavData, CosmoError> {
    let scans = write_synth_world(world, dir)?;
    let vocab = WordVocab::build(
        TRAINING
            .iter()
            .flat_map(|&sp| world.reverie_split(sp))
            .flat_map(|it| it.instructions.iter().map(String::as_str)),
    );
    let rev_dir = dir.join("REVERIE");
    let mut split_files = BTreeMap::new();
    for sp in synth::write::written_splits(&world.config) {
        let file = rev_dir.join(format!("REVERIE_{}.json", sp.name()));
        write_encoded_annotations(
            synth::write::reverie_json(world, sp),
            &vocab,
            max_len,
            &file,
        )?;
        split_files.insert(sp.name().to_string(), file);
    }
    // One merged BBox file (DUET's `BBoxes.json` layout) rather than one file
    // per viewpoint: the evaluator reads either.
    let mut bboxes = Map::new();
    for (h, house) in world.houses.iter().enumerate() {
        for vp in 0..house.n() {
            if let Value::Object(m) = synth::write::bbox_json(world, h, vp) {
                for (vp_id, objs) in m {
                    bboxes.insert(format!("{}_{vp_id}", house.scan), objs);
                }
            }
        }
    }
    atomic_write(
        &rev_dir.join("BBoxes.json"),
        Value::Object(bboxes).to_string().as_bytes(),
    )?;
    // obj2vps per house, computed once (it scans every viewpoint).
    let obj2vps: Vec<Vec<Vec<usize>>> =
        world.houses.par_iter().map(synth::paths::obj2vps).collect();
    let mut splits = BTreeMap::new();
    for split in run_splits(world) {
        let mut items = Vec::new();
        for it in world.reverie_split(split) {
            let house = &world.houses[it.house];
            let obj = it.target.expect("REVERIE items have targets");
            let obj_id = house.objects[obj].id.to_string();
            let goals = obj2vps[it.house][obj].clone();
            for (j, instr) in it.instructions.iter().enumerate() {
                items.push(NavItem {
                    // As the annotation files: id "<path_id>_<objId>", then "_<j>".
                    instr_id: format!("{}_{obj_id}_{j}", it.path_id),
                    scan: house.scan.clone(),
                    path: it.path.clone(),
                    heading: it.heading,
                    tokens: vocab.encode(instr, max_len),
                    goals: goals.clone(),
                    target: Some(ObjTarget {
                        obj_id: obj_id.clone(),
                        goals: goals.clone(),
                    }),
                    detour: None,
                });
            }
        }
        splits.insert(split.name().to_string(), items);
    }
    let f = world.config.feature_dim;
    let objects: HashMap<String, Vec<Arc<VpObjects>>> = world
        .houses
        .par_iter()
        .enumerate()
        .map(|(h, house)| {
            let per_vp = (0..house.n())
                .map(|vp| Arc::new(synth_objects(world, h, vp, f)))
                .collect();
            (house.scan.clone(), per_vp)
        })
        .collect();
    let objects = Some(Objects::Memory(objects));
    assemble(
        scans,
        splits,
        split_files,
        vocab,
        world,
        Task::Reverie,
        objects,
    )
}

/// A synthetic viewpoint's object rows with the logits cut off.
fn synth_objects(world: &SynthWorld, house: usize, vp: usize, feat_dim: usize) -> VpObjects {
    let rows = world.object_features(house, vp);
    let width = world.config.feature_dim + world.config.logit_dim;
    VpObjects {
        feats: rows
            .feats
            .chunks_exact(width)
            .flat_map(|r| r[..feat_dim].iter().copied())
            .collect(),
        directions: rows.directions,
        sizes: rows.sizes,
        obj_ids: rows.obj_ids.iter().map(u32::to_string).collect(),
    }
}

/// The connectivity and graphs [`write_synth_world`] wrote and loaded.
type Scans = (Connectivity, HashMap<String, Arc<ScanGraph>>);

/// Assembles synthetic data whose files the builders above wrote (the
/// annotation files of splits without episodes are dropped): word
/// vocabulary, view features in memory, and (REVERIE) object rows.
fn assemble(
    (conn, graphs): Scans,
    splits: BTreeMap<String, Vec<NavItem>>,
    mut split_files: BTreeMap<String, PathBuf>,
    vocab: WordVocab,
    world: &SynthWorld,
    task: Task,
    objects: Option<Objects>,
) -> Result<NavData, CosmoError> {
    split_files.retain(|k, _| splits.contains_key(k));
    NavData {
        conn,
        graphs,
        splits,
        split_files,
        vocab: Vocab::Words(vocab),
        specials: Specials::WORDS,
        feat_dim: world.config.feature_dim,
        task,
        features: synth_view_features(world),
        objects,
    }
    .with_train()
}

/// Writes a synthetic world's connectivity files and `synth.json` under
/// `dir` and loads the graphs back from those files, as real scans load.
fn write_synth_world(world: &SynthWorld, dir: &Path) -> Result<Scans, CosmoError> {
    let conn_dir = dir.join("connectivity");
    for (h, house) in world.houses.iter().enumerate() {
        let text = synth::write::connectivity_json(world, h).to_string();
        atomic_write(
            &conn_dir.join(format!("{}_connectivity.json", house.scan)),
            text.as_bytes(),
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
    Ok((conn, graphs))
}

/// Writes an annotation array with every instruction's word-vocabulary ids
/// added as `instr_encodings` (DUET's preprocessed layout).
fn write_encoded_annotations(
    mut items: serde_json::Value,
    vocab: &WordVocab,
    max_len: usize,
    path: &Path,
) -> Result<(), CosmoError> {
    for item in items.as_array_mut().into_iter().flatten() {
        let enc: Vec<Vec<u32>> = item["instructions"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|t| vocab.encode(t.as_str().unwrap_or(""), max_len))
            .collect();
        item["instr_encodings"] = serde_json::json!(enc);
    }
    atomic_write(path, items.to_string().as_bytes())
}

/// Every viewpoint's 36 x feature_dim view rows of a synthetic world, and
/// its 36 x logit_dim class logits apart.
fn synth_view_features(world: &SynthWorld) -> Features {
    let f = world.config.feature_dim;
    let rows = world.config.feature_dim + world.config.logit_dim;
    type PerVp = Vec<Arc<[f32]>>;
    let per_scan: Vec<(String, PerVp, PerVp)> = world
        .houses
        .par_iter()
        .enumerate()
        .map(|(h, house)| {
            let (feats, logits) = (0..house.n())
                .map(|vp| {
                    let all = world.view_features(h, vp);
                    let cut = |cols: std::ops::Range<usize>| -> Arc<[f32]> {
                        all.chunks(rows)
                            .flat_map(|r| r[cols.clone()].iter().copied())
                            .collect::<Vec<f32>>()
                            .into()
                    };
                    (cut(0..f), cut(f..rows))
                })
                .unzip();
            (house.scan.clone(), feats, logits)
        })
        .collect();
    let logit_dim = world.config.logit_dim;
    let mut feats = HashMap::new();
    let mut logits = HashMap::new();
    for (scan, f, l) in per_scan {
        if logit_dim > 0 {
            logits.insert(scan.clone(), l);
        }
        feats.insert(scan, f);
    }
    Features::Memory {
        feats,
        logits,
        logit_dim,
    }
}
