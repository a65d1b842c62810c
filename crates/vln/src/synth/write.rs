//! Writes a [`SynthWorld`] as a dataset folder in the real formats (see
//! `crate::check` for the layout). Every file is written to a temporary
//! sibling and renamed into place.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde_json::{json, Value};

use super::render::{seen_objects, ObjectRows};
use super::{Split, SynthConfig, SynthItem, SynthWorld, SPLITS};
use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use crate::features::{self, feature_key, write_object_features, write_view_features};
use crate::tokenizer::InstrTokenizer;

/// What [`write_world`] wrote.
#[derive(Clone, Debug, Default)]
pub struct WriteSummary {
    pub scans: usize,
    pub viewpoints: usize,
    pub r2r: Vec<(Split, usize)>,
    pub reverie: Vec<(Split, usize)>,
    pub bbox_files: usize,
    pub view_datasets: usize,
    pub object_datasets: usize,
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text = serde_json::to_vec(v).map_err(|e| Error::json(path, e))?;
    write_atomic(path, &text)
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

/// The connectivity JSON of a house: identity rotation, camera position in
/// the translation column, line of sight in `visible`, edges in `unobstructed`.
pub fn connectivity_json(world: &SynthWorld, h: usize) -> Value {
    let house = &world.houses[h];
    let n = house.n();
    Value::Array(
        (0..n)
            .map(|i| {
                let v = &house.viewpoints[i];
                let [x, y, z] = v.pos;
                json!({
                    "image_id": v.id,
                    "pose": [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0],
                    "included": true,
                    "visible": (0..n).map(|j| house.visible(i, j)).collect::<Vec<_>>(),
                    "unobstructed": (0..n).map(|j| house.adj[i].contains(&j)).collect::<Vec<_>>(),
                    "height": v.height,
                })
            })
            .collect(),
    )
}

fn ids(world: &SynthWorld, it: &SynthItem) -> Vec<String> {
    let house = &world.houses[it.house];
    let path: &[usize] = if it.split == Split::Test {
        &it.path[..1]
    } else {
        &it.path
    };
    path.iter()
        .map(|&v| house.viewpoints[v].id.clone())
        .collect()
}

pub fn r2r_json(world: &SynthWorld, split: Split) -> Value {
    Value::Array(
        world
            .r2r_split(split)
            .map(|it| {
                let scan = &world.houses[it.house].scan;
                let mut o = json!({
                    "scan": scan, "path_id": it.path_id, "path": ids(world, it),
                    "heading": it.heading, "instructions": it.instructions,
                });
                if split != Split::Test {
                    o["distance"] = json!(it.distance);
                }
                o
            })
            .collect(),
    )
}

pub fn reverie_json(world: &SynthWorld, split: Split) -> Value {
    Value::Array(
        world
            .reverie_split(split)
            .map(|it| {
                let house = &world.houses[it.house];
                let obj = house.objects[it.target.expect("REVERIE items have targets")].id;
                if split == Split::Test {
                    // REVERIE's test file hides the target and the path id.
                    json!({"id": it.path_id.to_string(), "scan": house.scan, "path": ids(world, it),
                           "heading": it.heading, "instructions": it.instructions})
                } else {
                    json!({"id": format!("{}_{obj}", it.path_id), "path_id": it.path_id, "scan": house.scan,
                           "path": ids(world, it), "heading": it.heading, "objId": obj,
                           "instructions": it.instructions})
                }
            })
            .collect(),
    )
}

/// `{vp: {objId: {name, visible_pos, bbox2d}}}` for one viewpoint.
pub fn bbox_json(world: &SynthWorld, h: usize, vp: usize) -> Value {
    let house = &world.houses[h];
    let mut objs = serde_json::Map::new();
    for s in seen_objects(house, vp) {
        let o = &house.objects[s.obj];
        objs.insert(
            o.id.to_string(),
            json!({
                "name": super::objects::CATEGORIES[o.category].name,
                "visible_pos": s.views.iter().map(|v| v.0).collect::<Vec<_>>(),
                "bbox2d": s.views.iter().map(|v| v.1.map(|x| x as i64)).collect::<Vec<_>>(),
            }),
        );
    }
    let mut m = serde_json::Map::new();
    m.insert(house.viewpoints[vp].id.clone(), Value::Object(objs));
    Value::Object(m)
}

fn to_store_rows(world: &SynthWorld, rows: ObjectRows) -> features::ObjectFeatures {
    let fd = world.embeddings.feature_dim;
    let ld = world.embeddings.logit_dim;
    let row = fd + ld;
    let (mut feats, mut logits) = (Vec::new(), Vec::new());
    for r in rows.feats.chunks_exact(row) {
        feats.extend_from_slice(&r[..fd]);
        logits.extend_from_slice(&r[fd..]);
    }
    features::ObjectFeatures {
        feats,
        logits: (ld > 0).then_some(logits),
        directions: rows.directions,
        sizes: rows.sizes,
        bboxes: rows.bboxes,
        obj_ids: rows.obj_ids.iter().map(|i| i.to_string()).collect(),
    }
}

/// `synth.json`: the generator settings, so the semantic world (rooms,
/// objects) behind a folder can be regenerated exactly.
pub fn config_json(c: &SynthConfig) -> Value {
    json!({
        "seed": c.seed, "houses": c.houses, "feature_dim": c.feature_dim, "logit_dim": c.logit_dim,
        "train_paths": c.train_paths, "val_seen_paths": c.val_seen_paths, "unseen_paths": c.unseen_paths,
        "instructions_per_path": c.instructions_per_path, "unseen_fraction": c.unseen_fraction,
        "aug_houses": c.aug_houses, "aug_paths": c.aug_paths,
    })
}

/// Reads `DIR/synth.json` back into a config.
pub fn read_config(dir: &Path) -> Result<SynthConfig> {
    let path = dir.join("synth.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| Error::json(&path, e))?;
    let int = |k: &str| -> Result<u64> {
        v.get(k)
            .and_then(Value::as_u64)
            .ok_or_else(|| Error::invalid(&path, k, "expected a non-negative integer"))
    };
    // Folders written before augmentation existed have none.
    let optional = |k: &str| if v.get(k).is_some() { int(k) } else { Ok(0) };
    Ok(SynthConfig {
        seed: int("seed")?,
        houses: int("houses")? as usize,
        feature_dim: int("feature_dim")? as usize,
        logit_dim: int("logit_dim")? as usize,
        train_paths: int("train_paths")? as usize,
        val_seen_paths: int("val_seen_paths")? as usize,
        unseen_paths: int("unseen_paths")? as usize,
        instructions_per_path: int("instructions_per_path")? as usize,
        unseen_fraction: v
            .get("unseen_fraction")
            .and_then(Value::as_f64)
            .ok_or_else(|| Error::invalid(&path, "unseen_fraction", "expected a number"))?,
        aug_houses: optional("aug_houses")? as usize,
        aug_paths: optional("aug_paths")? as usize,
    })
}

/// Adds `instr_encodings` to every item of an annotation array.
fn encode(items: &mut Value, tok: Option<&InstrTokenizer>, at: &Path) -> Result<()> {
    let (Some(tok), Some(list)) = (tok, items.as_array_mut()) else {
        return Ok(());
    };
    list.par_iter_mut().try_for_each(|it| {
        let texts: Vec<&str> = it["instructions"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
            .collect();
        let enc = tok
            .encode_batch(&texts)
            .map_err(|e| Error::invalid(at, "instr_encodings", e.to_string()))?;
        it["instr_encodings"] = json!(enc);
        Ok(())
    })
}

/// The folder's README: what was generated, with the seed and the counts.
fn readme(world: &SynthWorld, s: &WriteSummary) -> String {
    let c = &world.config;
    let aug = if c.aug_paths > 0 {
        format!(" --aug-paths {} --aug-houses {}", c.aug_paths, c.aug_houses)
    } else {
        String::new()
    };
    let mut t = format!(
        "# Synthetic VLN world\n\nGenerated by `cosmo synth --houses {} --seed {} --feature-dim {}{aug}` \
         (logit width {}). Houses are procedurally generated (rooms along hallways on one or two \
         floors, ~2 m viewpoint grids, doors, objects with colour/material/size); view features are \
         composed from fixed concept embeddings plus noise; instructions are generated from the \
         path geometry and the objects along it.\n\n",
        c.houses, c.seed, c.feature_dim, c.logit_dim
    );
    t += &format!("- scans: {} ({} viewpoints)\n", s.scans, s.viewpoints);
    let hs = |sp: Split| world.house_split.iter().filter(|&&x| x == sp).count();
    t += &format!(
        "- houses: {} train (also val_seen), {} val_unseen, {} test, {} train_aug only\n",
        hs(Split::Train),
        hs(Split::ValUnseen),
        hs(Split::Test),
        hs(Split::TrainAug)
    );
    for (name, list) in [("R2R", &s.r2r), ("REVERIE", &s.reverie)] {
        let parts: Vec<String> = list
            .iter()
            .map(|(sp, n)| format!("{} {n}", sp.name()))
            .collect();
        t += &format!(
            "- {name} paths: {} ({} instructions each)\n",
            parts.join(", "),
            c.instructions_per_path
        );
    }
    t += &format!(
        "- REVERIE/BBox: {} files; features/views.hdf5: {} datasets; features/objects.hdf5: {} datasets\n",
        s.bbox_files, s.view_datasets, s.object_datasets
    );
    t
}

/// What an output folder for [`write_world`] holds: writing into a used
/// folder would mix two worlds, so callers refuse it without `--force`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutDir {
    /// Missing or empty.
    Free,
    /// Exists and is not a folder.
    NotAFolder,
    /// A folder with something in it.
    Used,
}

pub fn out_dir_state(out: &Path) -> OutDir {
    if out.exists() && !out.is_dir() {
        OutDir::NotAFolder
    } else if std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_some()) {
        OutDir::Used
    } else {
        OutDir::Free
    }
}

/// Writes the whole folder. Feature files follow DUET's layout, which fixes
/// the width at 768 (+1000 logits); other widths are for in-process use.
///
/// With a tokenizer, every item also carries DUET's `instr_encodings`
/// (`[CLS] wordpieces [SEP]` BERT ids), so loaders need no vocabulary.
pub fn write_world(
    world: &SynthWorld,
    dir: &Path,
    tok: Option<&InstrTokenizer>,
) -> Result<WriteSummary> {
    let (fd, ld) = (world.embeddings.feature_dim, world.embeddings.logit_dim);
    if fd != features::FEAT_DIM || !(ld == 0 || ld == features::LOGIT_DIM) {
        return Err(Error::invalid(
            dir.join("features"),
            "feature_dim",
            format!(
                "{fd}+{ld}: feature files hold {} columns, optionally followed by {} logits; other widths are available in-process only",
                features::FEAT_DIM,
                features::LOGIT_DIM
            ),
        ));
    }
    let conn = dir.join("connectivity");
    let bbox_dir = dir.join("REVERIE").join("BBox");
    for d in [&conn, &dir.join("R2R"), &bbox_dir, &dir.join("features")] {
        mkdir(d)?;
    }
    let mut s = WriteSummary {
        scans: world.houses.len(),
        ..Default::default()
    };
    (0..world.houses.len()).into_par_iter().try_for_each(|h| {
        let house = &world.houses[h];
        write_json(
            &conn.join(format!("{}_connectivity.json", house.scan)),
            &connectivity_json(world, h),
        )?;
        (0..house.n()).try_for_each(|v| {
            write_json(
                &bbox_dir.join(format!("{}_{}.json", house.scan, house.viewpoints[v].id)),
                &bbox_json(world, h, v),
            )
        })
    })?;
    s.viewpoints = world.houses.iter().map(|h| h.n()).sum();
    s.bbox_files = s.viewpoints;
    let scans: String = world
        .houses
        .iter()
        .map(|h| format!("{}\n", h.scan))
        .collect();
    write_atomic(&conn.join("scans.txt"), scans.as_bytes())?;
    for sp in written_splits(&world.config) {
        let mut r = r2r_json(world, sp);
        encode(&mut r, tok, &dir.join("R2R"))?;
        s.r2r.push((sp, r.as_array().map_or(0, Vec::len)));
        write_json(&dir.join("R2R").join(format!("R2R_{}.json", sp.name())), &r)?;
        let mut r = reverie_json(world, sp);
        encode(&mut r, tok, &dir.join("REVERIE"))?;
        s.reverie.push((sp, r.as_array().map_or(0, Vec::len)));
        write_json(
            &dir.join("REVERIE")
                .join(format!("REVERIE_{}.json", sp.name())),
            &r,
        )?;
    }
    let keys: Vec<(usize, usize)> = world
        .houses
        .iter()
        .enumerate()
        .flat_map(|(h, house)| (0..house.n()).map(move |v| (h, v)))
        .collect();
    let views: Vec<(String, Vec<f32>)> = keys
        .par_iter()
        .map(|&(h, v)| {
            (
                feature_key(&world.houses[h].scan, &world.houses[h].viewpoints[v].id),
                world.view_features(h, v),
            )
        })
        .collect();
    s.view_datasets =
        write_view_features(&dir.join("features").join("views.hdf5"), fd + ld, views)?;
    let objs: Vec<(String, features::ObjectFeatures)> = keys
        .par_iter()
        .map(|&(h, v)| {
            let key = feature_key(&world.houses[h].scan, &world.houses[h].viewpoints[v].id);
            (key, to_store_rows(world, world.object_features(h, v)))
        })
        .collect();
    s.object_datasets = objs.iter().filter(|o| !o.1.is_empty()).count();
    write_object_features(
        &dir.join("features").join("objects.hdf5"),
        objs.iter().map(|(k, o)| (k, o)),
    )?;
    write_json(&dir.join("synth.json"), &config_json(&world.config))?;
    write_atomic(&dir.join("README.md"), readme(world, &s).as_bytes())?;
    Ok(s)
}

/// The splits a world's annotation files hold: `train_aug` only when the
/// world has augmented paths (an empty file would read as a split).
pub fn written_splits(c: &SynthConfig) -> impl Iterator<Item = Split> {
    let aug = c.aug_paths > 0;
    SPLITS
        .into_iter()
        .filter(move |sp| aug || *sp != Split::TrainAug)
}

/// The files [`write_world`] produces for a world of `c`, relative to the folder.
pub fn expected_files(c: &SynthConfig) -> Vec<PathBuf> {
    let mut v = vec![
        PathBuf::from("connectivity/scans.txt"),
        "features/views.hdf5".into(),
        "features/objects.hdf5".into(),
    ];
    for sp in written_splits(c) {
        v.push(format!("R2R/R2R_{}.json", sp.name()).into());
        v.push(format!("REVERIE/REVERIE_{}.json", sp.name()).into());
    }
    v.push("README.md".into());
    v.push("synth.json".into());
    v
}
