//! Fuzzing every reader of vln's input files (issue 16, item 5) as property
//! tests: connectivity (graph and MatterSim), annotations (R2R, R2R `_enc`,
//! REVERIE; episodes, instruction items, ground truth and scoring), both
//! prediction formats, BBoxes (merged file and folder) and the HDF5 feature
//! reader. Each target gets arbitrary bytes or text, and structure-aware
//! edits of a valid document (fields deleted, duplicated, retyped, emptied,
//! numbers made NaN / negative / huge, ids swapped for other ids of the
//! document, text truncated or spliced at random bytes).
//!
//! The property everywhere: Ok or Err, never a panic; an Err names the file
//! (and, when the content is wrong, the key); an Ok holds the invariants a
//! caller relies on. `tests/fuzz_corpus/<target>/` is replayed on every run:
//! `ok-*` files are the valid seeds the edits start from, `err-*` files are
//! inputs that once broke a reader and now must give an error naming them.
//!
//! Longer runs: `PROPTEST_CASES=20000 cargo test -p vln --test fuzz_parsers
//! -- --nocapture` (each target prints its case count and outcomes).

mod fuzz_common;

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use fuzz_common::*;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::TestRunner;
use serde_json::Value;
use vln::annotations::{instr_items, parse_episodes, Obj2Vps, Task};
use vln::features::{
    write_object_features, write_view_features, ObjectFeatureStore, ObjectFeatures,
    ViewFeatureStore, FEAT_DIM, LOGIT_DIM, NUM_VIEWS,
};
use vln::graph::{Connectivity, ScanGraph};
use vln::mattersim::SimScan;
use vln::metrics::bbox::goal_indices;
use vln::metrics::ground_truth::GroundTruth;
use vln::metrics::score::{score_predictions, ItemScores};
use vln::preds::{official_json, parse_predictions, predictions_from_json, read_predictions};
use vln::tokenizer::InstrTokenizer;
use vln::Error;

// ---------------------------------------------------------------- harness

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz_corpus")
        .join(target)
}

/// The corpus files of `target`, sorted, as (path, bytes).
fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(corpus_dir(target))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect()
}

fn is_ok_seed(p: &Path) -> bool {
    p.file_name().unwrap().to_str().unwrap().starts_with("ok-")
}

/// The valid JSON documents edits start from: the corpus's `ok-*` files
/// and `extra` real fixture files, each as (name, parsed tree).
fn json_seeds(target: &str, extra: &[&str]) -> Vec<(String, Value)> {
    let mut out: Vec<(String, Value)> = corpus(target)
        .into_iter()
        .filter(|(p, _)| is_ok_seed(p))
        .map(|(p, b)| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, serde_json::from_slice(&b).unwrap())
        })
        .collect();
    for f in extra {
        let p = fixtures().join(f);
        let v = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        out.push((f.to_string(), v));
    }
    assert!(!out.is_empty(), "no seeds for {target}");
    out
}

/// A folder of its own per target (under target/tmp), removed when the
/// target ends; one a crash leaves behind holds the input that crashed.
struct Scratch(PathBuf);

impl Scratch {
    fn new(target: &str) -> Self {
        let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("vln-fuzz-{}-{target}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
    fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// An input built by editing a valid seed: (seed index, tree edits, byte
/// edits of the resulting text).
fn edited(
    seeds: usize,
    max_byte_edits: usize,
) -> impl Strategy<Value = (usize, Vec<Edit>, Vec<ByteEdit>)> {
    (0..seeds, edits(), byte_edits(max_byte_edits))
}

fn edited_json(seeds: &[(String, Value)], (i, e, b): &(usize, Vec<Edit>, Vec<ByteEdit>)) -> String {
    let mut doc = seeds[*i].1.clone();
    apply(&mut doc, e);
    mutate_text(&json_text(&doc), b)
}

/// An Err from reading `file`: it names the file, and a content error names
/// a key and says what was expected.
fn assert_names(e: &Error, file: &Path) {
    let msg = e.to_string();
    assert!(
        msg.contains(&file.display().to_string()),
        "error does not name {}: {msg}",
        file.display()
    );
    match e {
        Error::Invalid { key, msg, .. } => {
            assert!(
                !key.is_empty() && !msg.is_empty(),
                "error without key or message: {e}"
            )
        }
        Error::Json { .. } | Error::Io { .. } => {}
        Error::NotFound { .. } => panic!("a reader error that names no file: {msg}"),
    }
}

fn outcome<T>(r: &vln::Result<T>, file: &Path) -> &'static str {
    match r {
        Ok(_) => "ok",
        Err(e) => {
            assert_names(e, file);
            match e {
                Error::Json { .. } => "err json",
                Error::Io { .. } => "err io",
                _ => "err invalid",
            }
        }
    }
}

// ------------------------------------------------------------ connectivity

fn check_connectivity(file: &Path, text: &str) -> &'static str {
    let graph = ScanGraph::from_json("scanA", file, text);
    let sim = SimScan::from_json("scanA", file, text);
    let label = outcome(&graph, file);
    outcome(&sim, file);
    // The parser ignores unknown fields (and does not range-check numbers
    // in them), so read back only the field the invariants need.
    #[derive(serde::Deserialize)]
    struct Included {
        included: bool,
    }
    let raw: Option<Vec<Included>> = serde_json::from_str(text).ok();
    if let Ok(g) = &graph {
        let raw = raw
            .as_ref()
            .expect("a graph from text that is no JSON array");
        let included = raw.iter().filter(|v| v.included).count();
        assert_eq!(g.len(), included, "nodes = included viewpoints");
        let ids: HashSet<&str> = g.ids().iter().map(String::as_str).collect();
        assert_eq!(ids.len(), g.len(), "viewpoint ids are unique");
        for i in 0..g.len() {
            assert_eq!(g.index_of(g.id(i)), Some(i));
            assert!(g.position(i).iter().all(|x| x.is_finite()));
            assert_eq!(g.distance(i, i), 0.0);
            for &(j, w) in g.neighbours(i) {
                assert!(j < g.len() && j != i && g.is_edge(j, i), "edge {i}-{j}");
                assert!(w.is_finite() && w >= 0.0, "edge {i}-{j} has length {w}");
                assert!(
                    g.distance(i, j) <= w,
                    "shortest path {i}-{j} longer than the edge"
                );
            }
            let cands = g.candidates(i);
            assert_eq!(cands.len(), g.neighbours(i).len());
            for c in cands {
                assert!(g.is_edge(i, c.viewpoint) && c.view_index < NUM_VIEWS);
                assert!(
                    c.heading.is_finite() && c.elevation.is_finite() && c.distance.is_finite(),
                    "candidate {c:?} of {i}"
                );
            }
            for j in 0..g.len() {
                let d = g.distance(i, j);
                assert!(d >= 0.0, "distance {i}-{j} = {d}");
                match g.path(i, j) {
                    Some(p) => {
                        assert!(d.is_finite());
                        assert_eq!((p[0], *p.last().unwrap()), (i, j));
                        assert!(p.windows(2).all(|w| g.is_edge(w[0], w[1])));
                    }
                    None => assert!(d.is_infinite(), "no path {i}-{j} at distance {d}"),
                }
            }
        }
    }
    if let Ok(s) = &sim {
        let raw = raw
            .as_ref()
            .expect("a MatterSim graph from text that is no JSON array");
        assert_eq!(s.len(), raw.len());
        for i in 0..s.len() {
            assert!(
                s.pos[i].iter().all(|x| x.is_finite()),
                "position of {i}: {:?}",
                s.pos[i]
            );
            for &j in &s.adjacent[i] {
                assert!((j as usize) < s.len() && j as usize != i && s.included[j as usize]);
            }
            match s.index(&s.ids[i]) {
                Ok(ix) => assert_eq!(ix as usize, i, "index of {}", s.ids[i]),
                Err(_) => assert!(!s.included[i]),
            }
        }
    }
    label
}

const REAL_CONNECTIVITY: [&str; 2] = [
    "connectivity/8194nk5LbLH_connectivity.json",
    "annotations/dataset/connectivity/8194nk5LbLH_connectivity.json",
];

#[test]
fn fuzz_connectivity_edited() {
    let seeds = json_seeds("connectivity", &REAL_CONNECTIVITY[..1]);
    let file = Path::new("fuzz/scanA_connectivity.json");
    fuzz(
        file!(),
        "connectivity (edited)",
        1000,
        edited(seeds.len(), 2),
        |c| check_connectivity(file, &edited_json(&seeds, c)),
    );
}

#[test]
fn fuzz_connectivity_text() {
    let file = Path::new("fuzz/scanA_connectivity.json");
    let strategy = prop_oneof![any_text(), syntaxish()];
    fuzz(file!(), "connectivity (text)", 500, strategy, |t| {
        check_connectivity(file, t)
    });
}

// ------------------------------------------------------------ annotations

static TOKENIZER: LazyLock<InstrTokenizer> =
    LazyLock::new(|| InstrTokenizer::from_vocab(fixtures().join("bert/vocab.txt")).unwrap());

/// The one-scan world of the corpus (tests/fuzz_corpus/connectivity), as a
/// connectivity folder, with ground truth, BBox goals and predictions that
/// score without error.
struct World {
    conn: Connectivity,
    obj2vps: Obj2Vps,
    gt_r2r: GroundTruth,
    gt_reverie: GroundTruth,
    preds: Vec<vln::preds::Prediction>,
}

static WORLD: LazyLock<World> = LazyLock::new(|| {
    // The folder goes once the scan is loaded (and cached): statics never drop.
    let dir = Scratch::new("world");
    let src = corpus_dir("connectivity").join("ok-scanA_connectivity.json");
    std::fs::copy(src, dir.file("scanA_connectivity.json")).unwrap();
    let conn = Connectivity::new(&dir.0).unwrap();
    conn.preload(["scanA"]).unwrap();
    let obj2vps = Obj2Vps::load(&corpus_dir("bboxes").join("ok-BBoxes.json"), None).unwrap();
    let gt = |task, f: &str| GroundTruth::load(task, &corpus_dir("annotations").join(f)).unwrap();
    let preds = read_predictions(&corpus_dir("predictions").join("ok-official.json")).unwrap();
    World {
        conn,
        obj2vps,
        gt_r2r: gt(Task::R2r, "ok-r2r.json"),
        gt_reverie: gt(Task::Reverie, "ok-reverie.json"),
        preds,
    }
});

/// Scores `preds` against `gt` in the corpus world: every prediction is
/// scored or reported, and scores are numbers in their ranges.
fn check_scores(gt: &GroundTruth, preds: &[vln::preds::Prediction]) {
    let w = &*WORLD;
    let obj2vps = (gt.task == Task::Reverie).then_some(&w.obj2vps);
    let report = score_predictions(gt, &w.conn, obj2vps, preds).unwrap();
    assert_eq!(report.items.len() + report.errors.len(), preds.len());
    assert!(report.unpredicted <= gt.items.len());
    for it in &report.items {
        let (rates, dists): (Vec<f64>, Vec<f64>) = match it.scores {
            ItemScores::R2r(s) => (
                vec![s.sr, s.osr, s.spl, s.ndtw, s.sdtw, s.cls],
                vec![s.ne, s.oe, s.tl, s.steps],
            ),
            ItemScores::Reverie(s) => (
                vec![s.sr, s.osr, s.spl, s.rgs, s.rgspl],
                vec![s.tl, s.steps],
            ),
        };
        assert!(
            rates.iter().all(|r| (0.0..=1.0).contains(r))
                && dists.iter().all(|d| d.is_finite() && *d >= 0.0),
            "scores of {}: {:?}",
            it.instr_id,
            it.scores
        );
    }
    for e in &report.errors {
        assert!(!e.msg.is_empty());
    }
    let means = report.means_json();
    assert!(means.is_object());
}

fn task_of(seed: &str) -> Task {
    if seed.contains("reverie") || seed.contains("REVERIE") {
        Task::Reverie
    } else {
        Task::R2r
    }
}

fn check_annotations(task: Task, file: &Path, text: &str) -> &'static str {
    let eps = parse_episodes(task, file, text);
    let label = outcome(&eps, file);
    if let Ok(eps) = &eps {
        let mut bases = HashSet::new();
        for e in eps {
            assert!(
                bases.insert(e.base_id.clone()),
                "duplicate id {}",
                e.base_id
            );
            assert!(!e.path.is_empty() && e.heading.is_finite());
            assert!(
                e.num_instructions() >= 1,
                "{} has no instruction",
                e.base_id
            );
            if let Some(enc) = &e.encodings {
                assert!(enc.iter().all(|x| x.len() >= 2));
                assert!(e.instructions.is_empty() || e.instructions.len() == enc.len());
            }
        }
        let tok = &*TOKENIZER;
        let obj2vps = (task == Task::Reverie).then_some(&WORLD.obj2vps);
        let items = instr_items(eps, Some(tok), obj2vps, file);
        outcome(&items, file);
        let items = items.expect("every episode that parses gives instruction items");
        assert_eq!(
            items.len(),
            eps.iter().map(|e| e.num_instructions()).sum::<usize>()
        );
        let mut ids = HashSet::new();
        for it in &items {
            assert!(
                ids.insert(it.instr_id.clone()),
                "duplicate instr_id {}",
                it.instr_id
            );
            assert!((2..=tok.max_len()).contains(&it.instr_encoding.len()));
            if task == Task::R2r {
                assert_eq!(it.goals, [it.path.last().unwrap().clone()]);
            }
        }
        // Without a tokenizer only pre-tokenised episodes make items.
        let untok = instr_items(eps, None, None, file);
        outcome(&untok, file);
        assert_eq!(untok.is_ok(), eps.iter().all(|e| e.encodings.is_some()));
    }
    let gt = GroundTruth::from_json(task, file, text);
    outcome(&gt, file);
    if let Ok(gt) = &gt {
        assert_eq!(gt.task, task);
        assert!(gt.items.values().all(|g| !g.path.is_empty()));
        check_scores(gt, &WORLD.preds);
    }
    label
}

const REAL_ANNOTATIONS: [&str; 3] = [
    "annotations/dataset/R2R/R2R_val_unseen.json",
    "annotations/dataset/R2R/R2R_train_enc.json",
    "annotations/dataset/REVERIE/REVERIE_val_unseen.json",
];

#[test]
fn fuzz_annotations_edited() {
    let seeds = json_seeds("annotations", &REAL_ANNOTATIONS);
    fuzz(
        file!(),
        "annotations (edited)",
        1000,
        edited(seeds.len(), 1),
        |c| {
            let task = task_of(&seeds[c.0].0);
            check_annotations(
                task,
                Path::new("fuzz/annotations.json"),
                &edited_json(&seeds, c),
            )
        },
    );
}

#[test]
fn fuzz_annotations_bytes() {
    let dir = Scratch::new("annotations");
    let file = dir.file("R2R_fuzz.json");
    let strategy = (
        any::<bool>(),
        prop_oneof![
            prop::collection::vec(any::<u8>(), 0..400),
            syntaxish().prop_map(String::into_bytes)
        ],
    );
    fuzz(
        file!(),
        "annotations (bytes)",
        500,
        strategy,
        |(reverie, bytes)| {
            let task = if *reverie { Task::Reverie } else { Task::R2r };
            std::fs::write(&file, bytes).unwrap();
            let eps = vln::annotations::load_episodes(task, &file);
            let gt = GroundTruth::load(task, &file);
            outcome(&gt, &file);
            match std::str::from_utf8(bytes) {
                Ok(text) => check_annotations(task, &file, text),
                Err(_) => {
                    assert!(
                        matches!(eps, Err(Error::Io { .. })),
                        "non-UTF-8 file read as {eps:?}"
                    );
                    outcome(&eps, &file)
                }
            }
        },
    );
}

// ------------------------------------------------------------ predictions

fn check_predictions(file: &Path, text: &str) -> &'static str {
    let preds = parse_predictions(file, text);
    let label = outcome(&preds, file);
    if let Ok(preds) = &preds {
        // Written in the official format and read back: the same items.
        let rows: Vec<Value> = preds.iter().map(|p| official_json(p).unwrap()).collect();
        let back = predictions_from_json(Path::new("<rows>"), &rows).unwrap();
        assert_eq!(back.len(), preds.len());
        for (a, b) in preds.iter().zip(&back) {
            assert_eq!(a.instr_id, b.instr_id);
            assert_eq!(a.viewpoints(), b.viewpoints());
            assert_eq!(a.pred_obj_id, b.pred_obj_id, "object id of {}", a.instr_id);
            assert!(b
                .trajectory
                .iter()
                .all(|t| t.heading.is_some_and(f64::is_finite)));
        }
        check_scores(&WORLD.gt_r2r, preds);
        check_scores(&WORLD.gt_reverie, preds);
    }
    label
}

#[test]
fn fuzz_predictions_edited() {
    let seeds = json_seeds("predictions", &[]);
    let file = Path::new("fuzz/preds.json");
    fuzz(
        file!(),
        "predictions (edited)",
        1000,
        edited(seeds.len(), 1),
        |c| check_predictions(file, &edited_json(&seeds, c)),
    );
}

#[test]
fn fuzz_predictions_bytes() {
    let dir = Scratch::new("predictions");
    let file = dir.file("preds.json");
    let strategy = prop_oneof![
        prop::collection::vec(any::<u8>(), 0..400),
        syntaxish().prop_map(String::into_bytes),
        any_text().prop_map(String::into_bytes),
    ];
    fuzz(file!(), "predictions (bytes)", 500, strategy, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        let r = read_predictions(&file);
        match std::str::from_utf8(bytes) {
            Ok(text) => check_predictions(&file, text),
            Err(_) => outcome(&r, &file),
        }
    });
}

// ------------------------------------------------------------ BBoxes

/// `text` as a merged BBoxes.json and as one file of a BBox folder (beside
/// a valid one).
fn check_bboxes(dir: &Scratch, text: &[u8]) -> &'static str {
    let merged = dir.file("BBoxes.json");
    std::fs::write(&merged, text).unwrap();
    let m = Obj2Vps::load(&merged, None);
    let label = outcome(&m, &merged);
    let folder = dir.file("BBox");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::write(
        folder.join("scanA_v0.json"),
        br#"{"v0": {"12": {"visible_pos": [1]}}}"#,
    )
    .unwrap();
    let bad = folder.join("scanA_v2.json");
    std::fs::write(&bad, text).unwrap();
    let f = Obj2Vps::load(&folder, Some(&HashSet::from(["scanA".to_string()])));
    if let Err(e) = &f {
        assert_names(e, &bad);
    }
    let g = WORLD.conn.scan("scanA").unwrap();
    for o in [m.ok(), f.ok()].into_iter().flatten() {
        for obj in ["12", "13", "14"] {
            if let Some(goals) = o.goals("scanA", obj) {
                assert!(
                    !goals.is_empty() && goals.windows(2).all(|w| w[0] < w[1]),
                    "{goals:?}"
                );
                match goal_indices(&g, obj, goals) {
                    Ok(ix) => assert_eq!(ix.len(), goals.len()),
                    Err(msg) => assert!(msg.contains(obj) && msg.contains("scanA"), "{msg}"),
                }
            }
        }
    }
    label
}

#[test]
fn fuzz_bboxes_edited() {
    let seeds = json_seeds("bboxes", &[]);
    let dir = Scratch::new("bboxes-edited");
    fuzz(
        file!(),
        "bboxes (edited)",
        500,
        edited(seeds.len(), 1),
        |c| check_bboxes(&dir, edited_json(&seeds, c).as_bytes()),
    );
}

#[test]
fn fuzz_bboxes_bytes() {
    let dir = Scratch::new("bboxes-bytes");
    let strategy = prop_oneof![
        prop::collection::vec(any::<u8>(), 0..300),
        syntaxish().prop_map(String::into_bytes),
    ];
    fuzz(file!(), "bboxes (bytes)", 300, strategy, |b| {
        check_bboxes(&dir, b)
    });
}

// ------------------------------------------------------------ HDF5 features

/// Valid feature files to mutate: written by vln's own writer (views with
/// and without logits, objects with and without boxes and logits) and
/// h5py's fixtures (other layouts: gzip, float64, object attributes).
static H5_SEEDS: LazyLock<Vec<(String, Vec<u8>)>> = LazyLock::new(|| {
    let dir = Scratch::new("h5-seeds");
    let views = |ncols: usize| -> Vec<u8> {
        let p = dir.file(&format!("views{ncols}.h5"));
        let rows: Vec<f32> = (0..NUM_VIEWS * ncols)
            .map(|i| (i % 7) as f32 * 0.25)
            .collect();
        write_view_features(&p, ncols, [("scanA_v0", &rows), ("scanA_v1", &rows)]).unwrap();
        std::fs::read(&p).unwrap()
    };
    let objects = {
        let p = dir.file("objects.h5");
        let obj = |n: usize, logits: bool, boxes: bool, ids: &[&str]| ObjectFeatures {
            feats: vec![0.5; n * FEAT_DIM],
            logits: logits.then(|| vec![-1.0; n * LOGIT_DIM]),
            directions: (0..n).map(|i| [i as f32, 0.1]).collect(),
            sizes: vec![[30.0, 40.0]; n],
            bboxes: if boxes {
                vec![[1.0, 2.0, 30.0, 40.0]; n]
            } else {
                Vec::new()
            },
            obj_ids: ids.iter().map(|s| s.to_string()).collect(),
        };
        let items = [
            ("scanA_v0", obj(2, false, true, &["12", "13"])),
            ("scanA_v1", obj(1, true, false, &["chair_3"])),
        ];
        write_object_features(&p, items.iter().map(|(k, o)| (*k, o))).unwrap();
        std::fs::read(&p).unwrap()
    };
    let mut out = vec![
        ("views768".to_string(), views(FEAT_DIM)),
        ("views1768".to_string(), views(FEAT_DIM + LOGIT_DIM)),
        ("objects".to_string(), objects),
    ];
    for f in [
        "views_f32.h5",
        "views_f64_gzip.h5",
        "objects.h5",
        "views_bad.h5",
    ] {
        out.push((
            f.to_string(),
            std::fs::read(fixtures().join("features").join(f)).unwrap(),
        ));
    }
    out
});

fn reader_panic(e: &Error) -> bool {
    e.to_string()
        .contains("HDF5 reader failed on malformed data")
}

/// Reads every dataset of `file` as view features: Ok when all read.
fn read_views(file: &Path) -> vln::Result<()> {
    let store = ViewFeatureStore::open_with_cache(file, 0)?;
    let keys: Vec<String> = store.keys().map(str::to_string).collect();
    assert_eq!(keys.len(), store.len());
    for k in &keys {
        let v = store.get_key(k).inspect_err(|e| {
            assert!(
                e.to_string().contains(k.as_str()),
                "error does not name {k}: {e}"
            )
        })?;
        assert_eq!(v.feats.len(), NUM_VIEWS * FEAT_DIM);
        assert!(v
            .logits
            .as_ref()
            .is_none_or(|l| l.len() == NUM_VIEWS * LOGIT_DIM));
        assert!(v.feats.iter().all(|x| x.is_finite()));
    }
    Ok(())
}

/// Reads every dataset of `file` (and one it lacks) as object features.
fn read_objects(file: &Path) -> vln::Result<()> {
    let store = ObjectFeatureStore::open_with(file, 20, 0)?;
    let keys: Vec<String> = store.keys().map(str::to_string).collect();
    for k in keys.iter().map(String::as_str).chain(["scanA_missing"]) {
        let o = store
            .get_key(k)
            .inspect_err(|e| assert!(e.to_string().contains(k), "error does not name {k}: {e}"))?;
        let n = o.obj_ids.len();
        assert!(n <= 20);
        assert_eq!(o.feats.len(), n * FEAT_DIM);
        assert!(o.logits.as_ref().is_none_or(|l| l.len() == n * LOGIT_DIM));
        assert_eq!((o.directions.len(), o.sizes.len()), (n, n));
        assert!(o.bboxes.is_empty() || o.bboxes.len() == n);
        assert!(o.feats.iter().all(|x| x.is_finite()));
    }
    Ok(())
}

/// Reads `file` as both kinds of feature store: "ok" when one of them reads
/// every dataset; errors name the file (and the dataset).
fn check_h5(file: &Path) -> &'static str {
    let (v, o) = (read_views(file), read_objects(file));
    for e in [&v, &o].into_iter().filter_map(|r| r.as_ref().err()) {
        assert_names(e, file);
    }
    match (v, o) {
        (Ok(()), _) | (_, Ok(())) => "ok",
        (Err(a), Err(b)) if reader_panic(&a) || reader_panic(&b) => "err (reader panic caught)",
        (Err(a), _) => match a {
            Error::Invalid { key, .. } if key == "superblock" => "err superblock",
            _ => "err",
        },
    }
}

#[test]
fn fuzz_hdf5_mutated() {
    let seeds = &*H5_SEEDS;
    let dir = Scratch::new("h5");
    let file = dir.file("features.h5");
    let strategy = (0..seeds.len(), prop::collection::vec(byte_edit(), 1..4));
    fuzz(file!(), "hdf5 (mutated)", 600, strategy, |(i, edits)| {
        let mut bytes = seeds[*i].1.clone();
        apply_bytes(&mut bytes, edits);
        std::fs::write(&file, &bytes).unwrap();
        check_h5(&file)
    });
}

#[test]
fn fuzz_hdf5_bytes() {
    let dir = Scratch::new("h5-bytes");
    let file = dir.file("features.h5");
    // With the signature most inputs get past the first check into the reader.
    let strategy = (any::<bool>(), prop::collection::vec(any::<u8>(), 0..2048));
    fuzz(file!(), "hdf5 (bytes)", 300, strategy, |(signed, tail)| {
        let mut bytes = if *signed {
            b"\x89HDF\r\n\x1a\n".to_vec()
        } else {
            Vec::new()
        };
        bytes.extend_from_slice(tail);
        std::fs::write(&file, &bytes).unwrap();
        check_h5(&file)
    });
}

// ------------------------------------------------------------ corpus replay

/// Every corpus file through its reader: `ok-*` must read, `err-*` must be
/// refused with an error naming it; neither may panic.
#[test]
fn corpus_replays() {
    let mut n = 0;
    for target in [
        "connectivity",
        "annotations",
        "predictions",
        "bboxes",
        "hdf5",
    ] {
        for (path, bytes) in corpus(target) {
            let text = || String::from_utf8(bytes.clone()).unwrap();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let label = match target {
                "connectivity" => check_connectivity(&path, &text()),
                "annotations" => check_annotations(task_of(&name), &path, &text()),
                "predictions" => check_predictions(&path, &text()),
                "bboxes" => check_bboxes(&Scratch::new(&format!("replay-{name}")), &bytes),
                _ => check_h5(&path),
            };
            let want_ok = name.starts_with("ok-");
            assert!(
                want_ok == (label == "ok") && (want_ok || name.starts_with("err-")),
                "{target}/{name}: {label}"
            );
            n += 1;
        }
    }
    assert!(n >= 12, "corpus has {n} files");
}

/// The seeds themselves are valid and exercise what they should: the world
/// scores its own predictions without error, and every HDF5 seed written by
/// vln reads back.
#[test]
fn seeds_are_valid() {
    let w = &*WORLD;
    for gt in [&w.gt_r2r, &w.gt_reverie] {
        let obj2vps = (gt.task == Task::Reverie).then_some(&w.obj2vps);
        let r = score_predictions(gt, &w.conn, obj2vps, &w.preds).unwrap();
        assert!(!r.items.is_empty(), "{:?}: {:?}", gt.task, r.errors);
    }
    let dir = Scratch::new("h5-valid");
    for (name, bytes) in H5_SEEDS.iter().filter(|(n, _)| !n.ends_with("_bad.h5")) {
        let f = dir.file(name);
        std::fs::write(&f, bytes).unwrap();
        assert_eq!(check_h5(&f), "ok", "{name}");
    }
    // The edit machinery does change documents.
    let seeds = json_seeds("predictions", &[]);
    let mut runner = TestRunner::deterministic();
    let changed = (0..32)
        .filter(|_| {
            let c = edited(seeds.len(), 0)
                .new_tree(&mut runner)
                .unwrap()
                .current();
            edited_json(&seeds, &c) != json_text(&seeds[c.0].1)
        })
        .count();
    assert!(
        changed > 16,
        "only {changed} of 32 edits changed the document"
    );
}

// ------------------------------------------------------------ regressions
// The crashes and silent wrong results the fuzzers found, as minimal inputs
// (the files are in tests/fuzz_corpus and replayed above too).

fn corpus_file(target: &str, name: &str) -> (PathBuf, String) {
    let p = corpus_dir(target).join(name);
    let text = String::from_utf8_lossy(&std::fs::read(&p).unwrap()).into_owned();
    (p, text)
}

/// Two viewpoints with one id: ScanGraph refused it (both included) but
/// MatterSim's SimScan indexed the id to the later one, silently.
#[test]
fn regression_duplicate_viewpoint_id_is_refused_by_both_graphs() {
    let (p, text) = corpus_file("connectivity", "err-duplicate-id_connectivity.json");
    let want = format!(
        "{}: viewpoint v3 (#3) field image_id: duplicate viewpoint id (also #2): expected unique ids",
        p.display()
    );
    assert_eq!(
        ScanGraph::from_json("scanA", &p, &text)
            .unwrap_err()
            .to_string(),
        want
    );
    assert_eq!(
        SimScan::from_json("scanA", &p, &text)
            .unwrap_err()
            .to_string(),
        want
    );
}

/// A position of 1e300 m: finite, so accepted, but every squared distance
/// overflowed: edges of infinite length, unreachable neighbours, and
/// infinite float32 positions in MatterSim.
#[test]
fn regression_huge_coordinate_is_refused() {
    let (p, text) = corpus_file("connectivity", "err-huge-coordinate_connectivity.json");
    let want = format!(
        "{}: viewpoint v1 (#1) field pose: position coordinate 1e300: expected metres within ±1e6",
        p.display()
    );
    assert_eq!(
        ScanGraph::from_json("scanA", &p, &text)
            .unwrap_err()
            .to_string(),
        want
    );
    assert_eq!(
        SimScan::from_json("scanA", &p, &text)
            .unwrap_err()
            .to_string(),
        want
    );
}

/// A ground-truth path through a viewpoint the graph does not connect (v3
/// is isolated) was scored: SPL and CLS came out NaN, nDTW 0, silently.
#[test]
fn regression_disconnected_reference_path_is_reported_not_scored() {
    let file = Path::new("fuzz/R2R_val.json");
    let gt = r#"[{"scan": "scanA", "path_id": 7, "path": ["v0", "v3", "v2"], "heading": 0.5,
                  "instructions": ["walk"]}]"#;
    let gt = GroundTruth::from_json(Task::R2r, file, gt).unwrap();
    let preds = parse_predictions(
        Path::new("p.json"),
        r#"[{"instr_id": "7_0", "trajectory": [["v0", 0, 0], ["v1", 0, 0], ["v2", 0, 0]]}]"#,
    )
    .unwrap();
    let r = score_predictions(&gt, &WORLD.conn, None, &preds).unwrap();
    assert!(r.items.is_empty(), "scored: {:?}", r.items);
    assert_eq!(
        r.errors[0].msg,
        "ground-truth path goes from v0 to v3, which are not connected in scan scanA (fuzz/R2R_val.json)"
    );
}

/// An empty key in a merged BBoxes.json: refused, but the error read
/// `BBoxes.json: : expected ...`, naming no key.
#[test]
fn regression_empty_bbox_key_is_named() {
    let p = corpus_dir("bboxes").join("err-empty-key.json");
    let e = Obj2Vps::load(&p, None).expect_err("refused");
    assert_eq!(
        e.to_string(),
        format!(
            "{}: key \"\": expected a \"<scan>_<viewpoint>\" key",
            p.display()
        )
    );
}

/// A damaged link name read as an empty dataset key: every error about
/// that dataset then named no key (`file: : HDF5 read failed ...`).
#[test]
fn regression_empty_dataset_name_is_refused_at_open() {
    let p = corpus_dir("hdf5").join("err-empty-dataset-name.h5");
    let e = ViewFeatureStore::open(&p).err().expect("refused");
    assert_eq!(
        e.to_string(),
        format!(
            "{}: /: a root dataset has an empty name: corrupted file",
            p.display()
        )
    );
}

/// A damaged dataspace claiming a (36, ~10^17) table: the reader allocated
/// it up front (4.7e18 bytes) and the process aborted, which no
/// `catch_unwind` stops. The shape is now vetted before any data is read.
#[test]
fn regression_huge_stored_shape_is_refused_before_reading() {
    let p = corpus_dir("hdf5").join("err-huge-shape.h5");
    let store = ViewFeatureStore::open_with_cache(&p, 0).unwrap();
    let keys: Vec<String> = store.keys().map(str::to_string).collect();
    let key = "8194nk5LbLH_c9e8dc09263e4d0da77d16de0ecddd39";
    assert!(keys.iter().any(|k| k == key), "{keys:?}");
    assert_eq!(
        store.get_key(key).expect_err("refused").to_string(),
        format!(
            "{}: {key}: shape (36, 16325548649219816): expected (36, 768) or (36, 1768)",
            p.display()
        )
    );
    let objects = ObjectFeatureStore::open_with(&p, 20, 0).unwrap();
    assert!(objects.get_key(key).is_err());
}
