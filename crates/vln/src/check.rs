//! Dataset-folder validation behind `cosmo data check`.
//!
//! # Dataset folder layout (DUET-like)
//!
//! ```text
//! DIR/
//!   connectivity/
//!     scans.txt                          one scan id per line
//!     <scan>_connectivity.json           Matterport3D navigation graph
//!   R2R/
//!     R2R_{train,val_seen,val_unseen,test}.json        raw R2R, or
//!     R2R_{train,val_seen,val_unseen,test}_enc.json    DUET's variant (instr_encodings)
//!   REVERIE/
//!     REVERIE_{train,val_seen,val_unseen,test}.json    REVERIE v2
//!     BBox/<scan>_<vp>.json              per-viewpoint object boxes, and/or
//!     BBoxes.json                        DUET's merged boxes keyed "<scan>_<vp>"
//!   features/
//!     views.hdf5                         view features: dataset "<scan>_<vp>",
//!                                        (36, 768) or (36, 1768) f32/f64
//!     objects.hdf5                       REVERIE object features: dataset
//!                                        "<scan>_<vp>", (n_obj, 768[+1000]),
//!                                        attrs directions, sizes, bboxes, obj_ids
//! ```
//!
//! DUET's own feature file names are accepted when `views.hdf5` /
//! `objects.hdf5` are absent: `pth_vit_base_patch16_224_imagenet.hdf5` (views)
//! and `obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5` (objects).
//! A split file that is absent is reported, not fatal: a folder may hold only
//! the splits a run needs.
//!
//! `connectivity/` may also sit at `matterport/connectivity/` (the layout of
//! the project's shared real-data folder).

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::annotations::{
    annotation_file, bbox_source, load_episodes, task_dir, Episode, Obj2Vps, Task, SPLITS,
};
use crate::features::{feature_key, ObjectFeatureStore, ViewFeatureStore};
use crate::graph::Connectivity;
use crate::tokenizer::InstrTokenizer;

/// View-feature file names looked for under `DIR/features/`, in order.
pub const VIEW_FILES: [&str; 2] = ["views.hdf5", "pth_vit_base_patch16_224_imagenet.hdf5"];
/// Object-feature file names looked for under `DIR/features/`, in order.
pub const OBJECT_FILES: [&str; 2] = [
    "objects.hdf5",
    "obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5",
];

fn first_file(dir: &Path, names: &[&str]) -> Option<PathBuf> {
    names
        .iter()
        .map(|n| dir.join("features").join(n))
        .find(|p| p.is_file())
}

/// The view-feature file of a dataset folder, if any.
pub fn view_feature_file(dir: &Path) -> Option<PathBuf> {
    first_file(dir, &VIEW_FILES)
}

/// The object-feature file of a dataset folder, if any.
pub fn object_feature_file(dir: &Path) -> Option<PathBuf> {
    first_file(dir, &OBJECT_FILES)
}

/// The connectivity directory of a dataset folder, if any.
pub fn connectivity_dir(dir: &Path) -> Option<PathBuf> {
    [
        dir.join("connectivity"),
        dir.join("matterport").join("connectivity"),
    ]
    .into_iter()
    .find(|p| p.is_dir())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Ok,
    Warning,
    Error,
}

/// One line of the report: `area` is the file or folder concerned.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    pub level: Level,
    pub area: String,
    pub msg: String,
}

#[derive(Debug, Clone)]
pub struct CheckOptions {
    pub task: Task,
    /// Splits to check (file-name spelling); absent files are warnings.
    pub splits: Vec<String>,
    /// BERT vocab.txt or tokenizer.json, to prove raw instructions tokenise.
    pub vocab: Option<PathBuf>,
    /// How many feature datasets to decode fully (all keys are always
    /// checked for presence). `usize::MAX` decodes everything.
    pub decode: usize,
}

impl CheckOptions {
    pub fn new(task: Task) -> Self {
        CheckOptions {
            task,
            splits: SPLITS.iter().map(|s| s.to_string()).collect(),
            vocab: None,
            decode: 50,
        }
    }
}

#[derive(Debug, Clone)]
pub struct CheckReport {
    pub dir: PathBuf,
    pub task: Task,
    pub findings: Vec<Finding>,
}

impl CheckReport {
    pub fn errors(&self) -> usize {
        self.findings
            .iter()
            .filter(|f| f.level == Level::Error)
            .count()
    }

    pub fn warnings(&self) -> usize {
        self.findings
            .iter()
            .filter(|f| f.level == Level::Warning)
            .count()
    }

    /// True when nothing a run needs is missing or broken.
    pub fn is_ok(&self) -> bool {
        self.errors() == 0
    }

    /// Findings about `area` (a file or folder name, matched as a suffix).
    pub fn about(&self, area: &str) -> Vec<&Finding> {
        self.findings
            .iter()
            .filter(|f| f.area.ends_with(area))
            .collect()
    }

    pub fn render(&self) -> String {
        let mut s = format!(
            "dataset check ({}) of {}\n",
            task_dir(self.task),
            self.dir.display()
        );
        for f in &self.findings {
            let tag = match f.level {
                Level::Ok => "ok   ",
                Level::Warning => "warn ",
                Level::Error => "ERROR",
            };
            let _ = writeln!(s, "  {tag} {}: {}", f.area, f.msg);
        }
        let _ = writeln!(
            s,
            "{} error(s), {} warning(s)",
            self.errors(),
            self.warnings()
        );
        s
    }
}

/// "n of m, e.g. a, b, c" for a list of offending keys.
fn examples(items: &BTreeSet<String>) -> String {
    let shown: Vec<&str> = items.iter().take(3).map(String::as_str).collect();
    let more = if items.len() > 3 { ", ..." } else { "" };
    format!("{}{more}", shown.join(", "))
}

struct Checker {
    dir: PathBuf,
    findings: Vec<Finding>,
}

impl Checker {
    fn push(&mut self, level: Level, area: impl AsRef<Path>, msg: impl Into<String>) {
        let area = area.as_ref();
        let area = area
            .strip_prefix(&self.dir)
            .unwrap_or(area)
            .display()
            .to_string();
        self.findings.push(Finding {
            level,
            area,
            msg: msg.into(),
        });
    }
}

/// Validates a dataset folder for `opts.task`: annotations against
/// connectivity, features and (REVERIE) BBoxes. Never fails: every problem
/// becomes a finding, so one run lists everything that is missing.
pub fn check_dataset(dir: &Path, opts: &CheckOptions) -> CheckReport {
    let mut c = Checker {
        dir: dir.to_path_buf(),
        findings: Vec::new(),
    };
    if !dir.is_dir() {
        c.push(Level::Error, dir, "not a directory");
        return CheckReport {
            dir: dir.to_path_buf(),
            task: opts.task,
            findings: c.findings,
        };
    }
    let conn = check_connectivity(&mut c, dir);
    let episodes = check_annotations(&mut c, dir, opts, conn.as_ref());
    let used = used_viewpoints(conn.as_ref(), &episodes);
    check_views(&mut c, dir, opts, &used);
    if opts.task == Task::Reverie {
        check_reverie(&mut c, dir, &episodes);
    }
    CheckReport {
        dir: dir.to_path_buf(),
        task: opts.task,
        findings: c.findings,
    }
}

fn check_connectivity(c: &mut Checker, dir: &Path) -> Option<Connectivity> {
    let Some(cdir) = connectivity_dir(dir) else {
        c.push(
            Level::Error,
            dir.join("connectivity"),
            "missing: no navigation graphs (<scan>_connectivity.json)",
        );
        return None;
    };
    let conn = match Connectivity::new(&cdir) {
        Ok(conn) => conn,
        Err(e) => {
            c.push(Level::Error, &cdir, e.to_string());
            return None;
        }
    };
    let files: BTreeSet<String> = conn.scans().unwrap_or_default().into_iter().collect();
    let listed = cdir.join("scans.txt");
    match std::fs::read_to_string(&listed) {
        Ok(text) => {
            let scans: BTreeSet<String> = text.split_whitespace().map(str::to_string).collect();
            let missing: BTreeSet<String> = scans.difference(&files).cloned().collect();
            if missing.is_empty() {
                c.push(
                    Level::Ok,
                    &listed,
                    format!("{} scans, all with a connectivity file", scans.len()),
                );
            } else {
                c.push(
                    Level::Error,
                    &listed,
                    format!(
                        "{} of {} listed scans have no connectivity file: {}",
                        missing.len(),
                        scans.len(),
                        examples(&missing)
                    ),
                );
            }
        }
        Err(_) => c.push(
            Level::Warning,
            &listed,
            format!("missing; {} connectivity files found", files.len()),
        ),
    }
    Some(conn)
}

fn check_annotations(
    c: &mut Checker,
    dir: &Path,
    opts: &CheckOptions,
    conn: Option<&Connectivity>,
) -> Vec<(String, Vec<Episode>)> {
    let name = task_dir(opts.task);
    let mut out = Vec::new();
    let mut need_tokens = false;
    for split in &opts.splits {
        let Some(file) = annotation_file(dir, opts.task, split) else {
            c.push(
                Level::Warning,
                dir.join(name).join(format!("{name}_{split}.json")),
                "missing (split skipped)",
            );
            continue;
        };
        let eps = match load_episodes(opts.task, &file) {
            Ok(eps) => eps,
            Err(e) => {
                c.push(Level::Error, &file, e.to_string());
                continue;
            }
        };
        let n_instr: usize = eps.iter().map(Episode::num_instructions).sum();
        let encoded = eps.iter().all(|e| e.encodings.is_some());
        need_tokens |= !encoded;
        let form = if encoded {
            "with instr_encodings"
        } else {
            "raw text"
        };
        c.push(
            Level::Ok,
            &file,
            format!("{} episodes, {n_instr} instructions ({form})", eps.len()),
        );
        if let Some(conn) = conn {
            check_paths(c, &file, conn, &eps);
        }
        out.push((split.clone(), eps));
    }
    if out.is_empty() {
        c.push(
            Level::Error,
            dir.join(name),
            format!("no {name} annotation file for splits {:?}", opts.splits),
        );
    }
    match (&opts.vocab, need_tokens) {
        (Some(v), _) => match InstrTokenizer::from_file(v) {
            Ok(t) => c.push(Level::Ok, v, format!("tokenizer loads ({} tokens)", t.vocab_size())),
            Err(e) => c.push(Level::Error, v, e.to_string()),
        },
        (None, true) => c.push(
            Level::Warning,
            dir.join(name),
            "instructions are raw text: training needs a vocabulary (pass --vocab bert/vocab.txt to check it)",
        ),
        (None, false) => {}
    }
    out
}

/// Every episode's scan must have a graph and every path viewpoint must be
/// a node of it; consecutive path viewpoints should be graph edges.
fn check_paths(c: &mut Checker, file: &Path, conn: &Connectivity, eps: &[Episode]) {
    let mut bad_scans: BTreeMap<String, String> = BTreeMap::new();
    let (mut unknown_vps, mut non_edges) = (BTreeSet::new(), BTreeSet::new());
    for e in eps {
        if bad_scans.contains_key(&e.scan) {
            continue;
        }
        let g = match conn.scan(&e.scan) {
            Ok(g) => g,
            Err(err) => {
                bad_scans.insert(e.scan.clone(), err.to_string());
                continue;
            }
        };
        let idx: Vec<Option<usize>> = e.path.iter().map(|vp| g.index_of(vp)).collect();
        for (vp, i) in e.path.iter().zip(&idx) {
            if i.is_none() {
                unknown_vps.insert(format!("{}_{vp} (id {})", e.scan, e.base_id));
            }
        }
        for w in idx.windows(2) {
            if let [Some(a), Some(b)] = w {
                if a != b && !g.is_edge(*a, *b) {
                    non_edges.insert(e.base_id.clone());
                }
            }
        }
    }
    if !bad_scans.is_empty() {
        let first = bad_scans
            .iter()
            .next()
            .map(|(s, m)| format!("{s}: {m}"))
            .unwrap_or_default();
        c.push(
            Level::Error,
            file,
            format!(
                "{} scans without a usable graph, e.g. {first}",
                bad_scans.len()
            ),
        );
    }
    if !unknown_vps.is_empty() {
        c.push(
            Level::Error,
            file,
            format!(
                "{} path viewpoints not in their scan's graph: {}",
                unknown_vps.len(),
                examples(&unknown_vps)
            ),
        );
    }
    if !non_edges.is_empty() {
        c.push(
            Level::Warning,
            file,
            format!(
                "{} paths step between non-adjacent viewpoints: {}",
                non_edges.len(),
                examples(&non_edges)
            ),
        );
    }
}

/// All (scan, viewpoint) nodes of the scans the annotations use: an agent
/// can stand on any of them, so each needs view features.
fn used_viewpoints(
    conn: Option<&Connectivity>,
    episodes: &[(String, Vec<Episode>)],
) -> BTreeSet<(String, String)> {
    let Some(conn) = conn else {
        return BTreeSet::new();
    };
    let scans: BTreeSet<&str> = episodes
        .iter()
        .flat_map(|(_, e)| e.iter().map(|e| e.scan.as_str()))
        .collect();
    let mut out = BTreeSet::new();
    for s in scans {
        if let Ok(g) = conn.scan(s) {
            out.extend(g.ids().iter().map(|vp| (s.to_string(), vp.clone())));
        }
    }
    out
}

fn check_views(
    c: &mut Checker,
    dir: &Path,
    opts: &CheckOptions,
    used: &BTreeSet<(String, String)>,
) {
    let Some(file) = view_feature_file(dir) else {
        c.push(
            Level::Error,
            dir.join("features").join(VIEW_FILES[0]),
            format!("missing (also looked for {})", VIEW_FILES[1]),
        );
        return;
    };
    let store = match ViewFeatureStore::open_with_cache(&file, 0) {
        Ok(s) => s,
        Err(e) => {
            c.push(Level::Error, &file, e.to_string());
            return;
        }
    };
    let missing: BTreeSet<String> = used
        .iter()
        .filter(|(s, v)| !store.contains(s, v))
        .map(|(s, v)| feature_key(s, v))
        .collect();
    if !missing.is_empty() {
        c.push(
            Level::Error,
            &file,
            format!(
                "{} of {} viewpoints of the annotated scans have no dataset: {}",
                missing.len(),
                used.len(),
                examples(&missing)
            ),
        );
    }
    let mut keys: Vec<String> = used
        .iter()
        .map(|(s, v)| feature_key(s, v))
        .filter(|k| !missing.contains(k))
        .collect();
    if keys.is_empty() {
        keys = store.keys().map(str::to_string).collect();
        keys.sort();
    }
    let (mut bad, mut logits, mut decoded) = (Vec::new(), 0, 0);
    for k in keys.iter().take(opts.decode) {
        decoded += 1;
        match store.get_key(k) {
            Ok(f) => logits += f.logits.is_some() as usize,
            Err(e) => bad.push(e.to_string()),
        }
    }
    if !bad.is_empty() {
        c.push(
            Level::Error,
            &file,
            format!(
                "{} of {decoded} decoded datasets are unusable, e.g. {}",
                bad.len(),
                bad[0]
            ),
        );
    }
    c.push(
        Level::Ok,
        &file,
        format!(
            "{} datasets; {decoded} decoded, {} with ImageNet logits (MRC {})",
            store.len(),
            logits,
            if logits == decoded && decoded > 0 {
                "possible"
            } else {
                "needs logits"
            }
        ),
    );
}

fn check_reverie(c: &mut Checker, dir: &Path, episodes: &[(String, Vec<Episode>)]) {
    let Some(src) = bbox_source(dir) else {
        c.push(
            Level::Error,
            dir.join("REVERIE").join("BBox"),
            "missing (and no REVERIE/BBoxes.json): goal viewpoints unknown",
        );
        return;
    };
    let scans: HashSet<String> = episodes
        .iter()
        .flat_map(|(_, e)| e.iter().map(|e| e.scan.clone()))
        .collect();
    let obj2vps = match Obj2Vps::load(&src, Some(&scans)) {
        Ok(m) => m,
        Err(e) => {
            c.push(Level::Error, &src, e.to_string());
            return;
        }
    };
    c.push(
        Level::Ok,
        &src,
        format!(
            "{} (scan, object) goal sets for the annotated scans",
            obj2vps.len()
        ),
    );
    let objects = match object_feature_file(dir) {
        None => {
            c.push(
                Level::Error,
                dir.join("features").join(OBJECT_FILES[0]),
                format!("missing (also looked for {})", OBJECT_FILES[1]),
            );
            None
        }
        Some(f) => match ObjectFeatureStore::open_with(&f, usize::MAX, 4096) {
            Ok(s) => Some(s),
            Err(e) => {
                c.push(Level::Error, &f, e.to_string());
                None
            }
        },
    };
    for (split, eps) in episodes {
        let area = dir.join("REVERIE").join(format!("REVERIE_{split}.json"));
        let (mut no_goal, mut end_off, mut not_in_feats, mut bad) = (
            BTreeSet::new(),
            BTreeSet::new(),
            BTreeSet::new(),
            Vec::new(),
        );
        for e in eps {
            let Some(obj) = &e.obj_id else { continue };
            let goals = obj2vps.goals(&e.scan, obj).unwrap_or_default();
            if goals.is_empty() {
                no_goal.insert(e.base_id.clone());
                continue;
            }
            if !goals.contains(e.path.last().expect("non-empty path")) {
                end_off.insert(e.base_id.clone());
            }
            if let Some(store) = &objects {
                // DUET's grounding label needs the target among the objects
                // seen from at least one goal viewpoint.
                let mut found = false;
                for vp in goals.iter().filter(|vp| store.contains(&e.scan, vp)) {
                    match store.get(&e.scan, vp) {
                        Ok(o) => found |= o.obj_ids.iter().any(|id| id == obj),
                        Err(err) => bad.push(err.to_string()),
                    }
                    if found {
                        break;
                    }
                }
                if !found {
                    not_in_feats.insert(e.base_id.clone());
                }
            }
        }
        if !no_goal.is_empty() {
            c.push(
                Level::Error,
                &area,
                format!(
                    "{} targets visible from no viewpoint in the BBoxes: {}",
                    no_goal.len(),
                    examples(&no_goal)
                ),
            );
        }
        if !end_off.is_empty() {
            c.push(
                Level::Warning,
                &area,
                format!(
                    "{} paths end where the BBoxes do not show the target: {}",
                    end_off.len(),
                    examples(&end_off)
                ),
            );
        }
        if let Some(store) = &objects {
            if !not_in_feats.is_empty() {
                c.push(
                    Level::Warning,
                    store.path(),
                    format!(
                        "{split}: {} targets absent from the object features at every goal viewpoint: {}",
                        not_in_feats.len(),
                        examples(&not_in_feats)
                    ),
                );
            }
            if !bad.is_empty() {
                c.push(
                    Level::Error,
                    store.path(),
                    format!("{} unusable object datasets, e.g. {}", bad.len(), bad[0]),
                );
            }
        }
    }
    if let Some(store) = &objects {
        c.push(
            Level::Ok,
            store.path(),
            format!("{} viewpoints with objects", store.len()),
        );
    }
}
