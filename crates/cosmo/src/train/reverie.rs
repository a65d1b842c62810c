//! REVERIE specifics: the synthetic world's REVERIE data (episodes with
//! target objects and their goal viewpoints, per-viewpoint object rows),
//! and the training draws: DUET's multi-endpoint resampling in
//! fine-tuning, the annotated path in pretraining.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

use rayon::prelude::*;
use serde_json::{Map, Value};

use vln::synth::{self, Split, SynthWorld};

use crate::error::CosmoError;

use super::checkpoint::atomic_write;
use super::data::{
    write_encoded_annotations, write_synth_world, NavData, NavItem, ObjTarget, VpObjects,
};
use super::rng::Rng;
use super::vocab::WordVocab;

/// The REVERIE side of [`NavData::from_synth_task`].
pub fn from_synth(world: &SynthWorld, dir: &Path, max_len: usize) -> Result<NavData, CosmoError> {
    let (conn, graphs) = write_synth_world(world, dir)?;
    let vocab = WordVocab::build(
        world
            .reverie_split(Split::Train)
            .flat_map(|it| it.instructions.iter().map(String::as_str)),
    );
    let rev_dir = dir.join("REVERIE");
    let mut split_files = BTreeMap::new();
    for sp in synth::SPLITS {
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
    for split in [Split::Train, Split::ValSeen, Split::ValUnseen] {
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
    split_files.retain(|k, _| splits.contains_key(k));
    NavData::synth_parts(conn, graphs, splits, split_files, vocab, world, objects)
}

/// A synthetic viewpoint's object rows with the logits cut off.
pub fn synth_objects(world: &SynthWorld, house: usize, vp: usize, feat_dim: usize) -> VpObjects {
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

/// DUET's multi-endpoint resampling: the episode's ground truth becomes the
/// shortest path from its start to one of the target's goal viewpoints,
/// drawn uniformly with `rng`, and the expert steers to that endpoint only.
/// Items without a target (or without a reachable goal) stay as they are.
pub fn resample_endpoint(data: &NavData, item: &NavItem, rng: &mut Rng) -> NavItem {
    let Some(t) = &item.target else {
        return item.clone();
    };
    let g = &data.graphs[&item.scan];
    let start = item.path[0];
    let reachable: Vec<usize> = t
        .goals
        .iter()
        .copied()
        .filter(|&v| g.distance(start, v).is_finite())
        .collect();
    if reachable.is_empty() {
        return item.clone();
    }
    let end = reachable[rng.below(reachable.len())];
    let mut out = item.clone();
    out.path = g.path(start, end).expect("reachable");
    out.goals = vec![end];
    out
}

/// The batch a fine-tuning step trains on: REVERIE items resampled with
/// the step's ENDPOINT stream (a pure function of the step, so resume
/// stays exact); R2R items unchanged.
pub fn finetune_draw(data: &NavData, items: &[&NavItem], seed: u64, step: u64) -> Vec<NavItem> {
    let mut rng = Rng::stream(seed, super::rng::purpose::ENDPOINT, step);
    items
        .iter()
        .map(|it| resample_endpoint(data, it, &mut rng))
        .collect()
}

/// Pretraining follows the annotated path: the expert steers to its end.
pub fn along_path(item: &NavItem) -> NavItem {
    let mut out = item.clone();
    if out.target.is_some() {
        out.goals = vec![*item.path.last().expect("paths are non-empty")];
    }
    out
}
