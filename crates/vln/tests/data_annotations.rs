//! Annotation loading on a one-scan dataset folder copied from the real data
//! (tests/fixtures/annotations/dataset) and, when COSMO_DATA is set, on every
//! real annotation file.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use serde_json::Value;
use vln::annotations::{
    annotation_file, bbox_source, instr_items, load_episodes, load_split, parse_episodes, Obj2Vps,
    Task, SPLITS,
};
use vln::tokenizer::InstrTokenizer;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

fn dataset() -> PathBuf {
    root().join("annotations/dataset")
}

fn tok() -> InstrTokenizer {
    InstrTokenizer::from_vocab(root().join("bert/vocab.txt")).unwrap()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Goal viewpoints straight from the BBox JSON: where the object has a
/// non-empty visible_pos.
fn goals_from_bbox_dir(dir: &Path) -> HashMap<(String, String), BTreeSet<String>> {
    let mut out: HashMap<_, BTreeSet<String>> = HashMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let scan = p
            .file_stem()
            .unwrap()
            .to_str()
            .unwrap()
            .split('_')
            .next()
            .unwrap()
            .to_string();
        for (vp, objs) in json(&p).as_object().unwrap() {
            for (obj, o) in objs.as_object().unwrap() {
                if !o["visible_pos"].as_array().unwrap().is_empty() {
                    out.entry((scan.clone(), obj.clone()))
                        .or_default()
                        .insert(vp.clone());
                }
            }
        }
    }
    out
}

#[test]
fn r2r_items_have_ids_paths_and_hf_encodings() {
    let dir = dataset();
    let tok = tok();
    let raw = load_split(&dir, Task::R2r, "val_unseen", Some(&tok), None).unwrap();
    let file = json(&dir.join("R2R/R2R_val_unseen.json"));
    let file = file.as_array().unwrap();
    assert_eq!(raw.episodes.len(), file.len());
    let n_instr: usize = file
        .iter()
        .map(|e| e["instructions"].as_array().unwrap().len())
        .sum();
    assert_eq!(raw.items.len(), n_instr);
    for (e, f) in raw.episodes.iter().zip(file) {
        assert_eq!(e.base_id, f["path_id"].to_string());
        assert_eq!(e.distance, f["distance"].as_f64());
        assert_eq!(e.heading, f["heading"].as_f64().unwrap());
    }
    let first = &raw.items[0];
    let f0 = &file[0];
    assert_eq!(first.instr_id, format!("{}_0", f0["path_id"]));
    assert_eq!(first.instruction, f0["instructions"][0].as_str().unwrap());
    assert_eq!(
        first.goals,
        [f0["path"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .as_str()
            .unwrap()]
    );
    // DUET's _enc file of the same episodes, encoded by HF's BertTokenizer.
    let enc = load_split(&dir, Task::R2r, "train", None, None).unwrap();
    assert!(enc.file.ends_with("R2R_train_enc.json"));
    assert_eq!(enc.items.len(), raw.items.len());
    for (a, b) in raw.items.iter().zip(&enc.items) {
        assert_eq!(a.instr_id, b.instr_id);
        assert_eq!(a.instr_encoding, b.instr_encoding, "{}", a.instr_id);
        assert_eq!(a.instruction, b.instruction);
    }
}

#[test]
fn reverie_goal_sets_from_bbox_files() {
    let dir = dataset();
    let bbox = bbox_source(&dir).unwrap();
    assert!(bbox.ends_with("REVERIE/BBox"));
    let obj2vps = Obj2Vps::load(&bbox, None).unwrap();
    let data = load_split(
        &dir,
        Task::Reverie,
        "val_unseen",
        Some(&tok()),
        Some(&obj2vps),
    )
    .unwrap();
    let oracle = goals_from_bbox_dir(&bbox);
    assert!(!data.items.is_empty());
    for it in &data.items {
        let obj = it.obj_id.as_ref().unwrap();
        let base = it.instr_id.rsplit_once('_').unwrap().0;
        assert_eq!(
            base,
            format!(
                "{}_{}",
                data.episodes
                    .iter()
                    .find(|e| e.base_id == base)
                    .unwrap()
                    .path_id
                    .as_ref()
                    .unwrap(),
                obj
            )
        );
        let want = &oracle[&(it.scan.clone(), obj.clone())];
        assert_eq!(
            it.goals.iter().cloned().collect::<BTreeSet<_>>(),
            *want,
            "{}",
            it.instr_id
        );
        // REVERIE paths end where the target is visible.
        assert!(want.contains(it.path.last().unwrap()), "{}", it.instr_id);
    }
    // The merged BBoxes.json form gives the same goal sets.
    let tmp = std::env::temp_dir().join(format!("vln-bboxes-{}.json", std::process::id()));
    let mut merged = serde_json::Map::new();
    for e in std::fs::read_dir(&bbox).unwrap() {
        let p = e.unwrap().path();
        let scan = p
            .file_stem()
            .unwrap()
            .to_str()
            .unwrap()
            .split('_')
            .next()
            .unwrap()
            .to_string();
        for (vp, objs) in json(&p).as_object().unwrap() {
            merged.insert(format!("{scan}_{vp}"), objs.clone());
        }
    }
    std::fs::write(&tmp, Value::Object(merged).to_string()).unwrap();
    let m = Obj2Vps::load(&tmp, None).unwrap();
    for it in &data.items {
        assert_eq!(
            m.goals(&it.scan, it.obj_id.as_ref().unwrap()),
            obj2vps.goals(&it.scan, it.obj_id.as_ref().unwrap())
        );
    }
    std::fs::remove_file(&tmp).unwrap();
}

#[test]
fn bad_annotations_name_file_and_key() {
    let f = Path::new("R2R_x.json");
    let e = parse_episodes(
        Task::R2r,
        f,
        r#"[{"path_id": 7, "scan": "s", "path": ["a"], "instructions": ["go"]}]"#,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("R2R_x.json") && e.contains("path_id 7 field heading"),
        "{e}"
    );
    let e = parse_episodes(
        Task::Reverie,
        f,
        r#"[{"path_id": 7, "scan": "s", "path": ["a"], "heading": 0, "instructions": ["go"]}]"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("item #0 field id"), "{e}");
    let e = parse_episodes(
        Task::R2r,
        f,
        r#"[{"path_id": 7, "scan": "s", "path": [], "heading": 0, "instructions": ["go"]}]"#,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("field path") && e.contains("at least one viewpoint"),
        "{e}"
    );
    let two = r#"[{"path_id": 7, "scan": "s", "path": ["a"], "heading": 0, "instructions": ["go"]},
                  {"path_id": "7", "scan": "s", "path": ["a"], "heading": 0, "instructions": ["go"]}]"#;
    assert!(parse_episodes(Task::R2r, f, two)
        .unwrap_err()
        .to_string()
        .contains("duplicate id"));
    assert!(matches!(
        parse_episodes(Task::R2r, f, "{").unwrap_err(),
        vln::Error::Json { .. }
    ));
    // No encodings and no tokenizer: a clear error rather than empty ids.
    let eps = parse_episodes(
        Task::R2r,
        f,
        r#"[{"path_id": 7, "scan": "s", "path": ["a"], "heading": 0, "instructions": ["go"]}]"#,
    )
    .unwrap();
    assert!(instr_items(&eps, None, None, f)
        .unwrap_err()
        .to_string()
        .contains("no tokenizer"));
    // Stored encodings without [CLS] and [SEP] (an empty instruction).
    let e = parse_episodes(
        Task::R2r,
        f,
        r#"[{"path_id": 7, "scan": "s", "path": ["a"], "heading": 0, "instructions": ["go", ""], "instr_encodings": [[101, 2175, 102], []]}]"#,
    )
    .unwrap_err()
    .to_string();
    assert_eq!(
        e,
        "R2R_x.json: path_id 7 field instr_encodings[1]: 0 ids: expected [CLS] .. [SEP], at least 2"
    );
    let e = load_split(&dataset(), Task::R2r, "val_seen", None, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("R2R_val_seen.json") && e.contains("missing annotation file"),
        "{e}"
    );
}

#[test]
fn stored_encodings_are_cut_to_max_len_keeping_sep() {
    let f = Path::new("R2R_enc.json");
    let long: Vec<u32> = std::iter::once(101)
        .chain(std::iter::repeat_n(2000, 300))
        .chain([102])
        .collect();
    let text = serde_json::json!([{"path_id": 1, "scan": "s", "path": ["a"], "heading": 0.0,
        "instructions": ["x"], "instr_encodings": [long]}])
    .to_string();
    let eps = parse_episodes(Task::R2r, f, &text).unwrap();
    let items = instr_items(&eps, None, None, f).unwrap();
    assert_eq!(items[0].instr_encoding.len(), 200);
    assert_eq!(
        (items[0].instr_encoding[0], items[0].instr_encoding[199]),
        (101, 102)
    );
}

/// COSMO_DATA, a relative path taken from the workspace root (where CI runs
/// `COSMO_DATA=../shared/data cargo test`), not from this crate's directory.
fn real_data() -> PathBuf {
    let p = PathBuf::from(
        std::env::var("COSMO_DATA").expect("COSMO_DATA must point at ../shared/data"),
    );
    if p.is_relative() {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
    } else {
        p
    }
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn every_real_annotation_file_loads_with_readme_counts() {
    let data = real_data();
    let tok = InstrTokenizer::from_vocab(data.join("bert/vocab.txt")).unwrap();
    let obj2vps = Obj2Vps::load(&data.join("REVERIE/BBox"), None).unwrap();
    let want: HashMap<(&str, &str), usize> = [
        (("R2R", "train"), 14_039),
        (("R2R", "val_seen"), 1_021),
        (("R2R", "val_unseen"), 2_349),
        (("R2R", "test"), 4_173),
        (("REVERIE", "train"), 10_290),
        (("REVERIE", "val_seen"), 1_384),
        (("REVERIE", "val_unseen"), 3_433),
        (("REVERIE", "test"), 6_144),
    ]
    .into();
    for (task, name) in [(Task::R2r, "R2R"), (Task::Reverie, "REVERIE")] {
        for split in SPLITS {
            let file = annotation_file(&data, task, split).unwrap();
            let items = instr_items(
                &load_episodes(task, &file).unwrap(),
                Some(&tok),
                Some(&obj2vps),
                &file,
            )
            .unwrap();
            assert_eq!(items.len(), want[&(name, split)], "{name} {split}");
            let ids: std::collections::HashSet<_> = items.iter().map(|i| &i.instr_id).collect();
            assert_eq!(ids.len(), items.len(), "{name} {split}: unique instr_ids");
            let mut end_outside_goals = BTreeSet::new();
            for it in &items {
                let e = &it.instr_encoding;
                assert!(
                    e.len() >= 2 && e.len() <= 200 && e[0] == 101 && *e.last().unwrap() == 102,
                    "{}",
                    it.instr_id
                );
                if task == Task::Reverie && split != "test" {
                    assert!(!it.goals.is_empty(), "{name} {split} {}", it.instr_id);
                    if !it.goals.contains(it.path.last().unwrap()) {
                        end_outside_goals
                            .insert(it.instr_id.rsplit_once('_').unwrap().0.to_string());
                    }
                }
            }
            // A quirk of the real data (counted independently with Python):
            // a few REVERIE paths end where the BBoxes do not show the target.
            let quirk = match (name, split) {
                ("REVERIE", "train") => 33,
                ("REVERIE", "val_seen") => 3,
                _ => 0,
            };
            assert_eq!(end_outside_goals.len(), quirk, "{name} {split}");
        }
    }
}
