//! `check_dataset` on the one-scan fixture folder, intact and with pieces
//! removed or damaged: each defect must be reported against the right file.

use std::path::{Path, PathBuf};

use vln::annotations::Task;
use vln::check::{check_dataset, CheckOptions, Level};
use vln::features::{write_view_features, ViewFeatureStore};

const SCAN: &str = "8194nk5LbLH";

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/annotations/dataset")
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
            let mut perm = std::fs::metadata(&dst).unwrap().permissions();
            #[allow(clippy::permissions_set_readonly_false)]
            perm.set_readonly(false);
            std::fs::set_permissions(&dst, perm).unwrap();
        }
    }
}

/// A writable copy of the fixture folder.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vln-check-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    copy_dir(&fixture(), &dir);
    dir
}

fn errors_about(r: &vln::check::CheckReport, area: &str) -> Vec<String> {
    r.about(area)
        .into_iter()
        .filter(|f| f.level == Level::Error)
        .map(|f| f.msg.clone())
        .collect()
}

#[test]
fn intact_fixture_passes_both_tasks() {
    for task in [Task::R2r, Task::Reverie] {
        let r = check_dataset(&fixture(), &CheckOptions::new(task));
        assert!(r.is_ok(), "{}", r.render());
        // Splits the fixture lacks are warnings, not errors.
        assert!(r
            .findings
            .iter()
            .any(|f| f.level == Level::Warning && f.msg.contains("missing (split skipped)")));
    }
    let mut opts = CheckOptions::new(Task::R2r);
    opts.vocab = Some(fixture().join("../../bert/vocab.txt"));
    let r = check_dataset(&fixture(), &opts);
    assert!(
        r.findings
            .iter()
            .any(|f| f.area.ends_with("vocab.txt") && f.level == Level::Ok),
        "{}",
        r.render()
    );
    let text = r.render();
    assert!(
        text.contains("R2R_val_unseen.json: 15 episodes, 45 instructions (raw text)"),
        "{text}"
    );
    assert!(
        text.contains("R2R_train_enc.json: 15 episodes, 45 instructions (with instr_encodings)"),
        "{text}"
    );
}

#[test]
fn missing_view_features_are_listed_by_key() {
    let dir = scratch("views");
    let file = dir.join("features/views.hdf5");
    // Rewrite the file without its first viewpoint.
    let store = ViewFeatureStore::open(&file).unwrap();
    let mut keys: Vec<String> = store.keys().map(str::to_string).collect();
    keys.sort();
    let dropped = keys.remove(0);
    let rows: Vec<(String, Vec<f32>)> = keys
        .iter()
        .map(|k| (k.clone(), store.get_key(k).unwrap().feats.clone()))
        .collect();
    drop(store);
    write_view_features(&file, 768, rows.iter().map(|(k, v)| (k, v))).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::R2r));
    let errs = errors_about(&r, "features/views.hdf5");
    assert_eq!(errs.len(), 1, "{}", r.render());
    assert!(
        errs[0].contains(&format!("1 of {} viewpoints", keys.len() + 1))
            && errs[0].contains(&dropped),
        "{}",
        errs[0]
    );

    std::fs::remove_file(&file).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::R2r));
    assert!(
        errors_about(&r, "features/views.hdf5")[0].contains("missing"),
        "{}",
        r.render()
    );
}

#[test]
fn damaged_feature_file_is_an_error_naming_it() {
    let dir = scratch("damaged");
    let file = dir.join("features/views.hdf5");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 3]).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::R2r));
    assert!(!r.is_ok());
    assert!(
        !errors_about(&r, "features/views.hdf5").is_empty(),
        "{}",
        r.render()
    );
}

#[test]
fn missing_graph_and_unknown_viewpoints_are_reported() {
    let dir = scratch("graph");
    // An episode on a viewpoint the graph does not have.
    let ann = dir.join("R2R/R2R_val_unseen.json");
    let mut eps: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ann).unwrap()).unwrap();
    eps[0]["path"][1] = "ffffffffffffffffffffffffffffffff".into();
    std::fs::write(&ann, eps.to_string()).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::R2r));
    let errs = errors_about(&r, "R2R_val_unseen.json");
    assert!(
        errs.iter().any(
            |m| m.contains("1 path viewpoints not in their scan's graph") && m.contains("ffffffff")
        ),
        "{}",
        r.render()
    );

    std::fs::remove_file(dir.join(format!("connectivity/{SCAN}_connectivity.json"))).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::R2r));
    assert!(
        errors_about(&r, "scans.txt")[0].contains(SCAN),
        "{}",
        r.render()
    );
    assert!(
        errors_about(&r, "R2R_val_unseen.json")
            .iter()
            .any(|m| m.contains("without a usable graph")),
        "{}",
        r.render()
    );
}

#[test]
fn reverie_needs_bboxes_and_object_features() {
    let dir = scratch("reverie");
    std::fs::remove_file(dir.join("features/objects.hdf5")).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::Reverie));
    assert!(
        errors_about(&r, "features/objects.hdf5")[0].contains("missing"),
        "{}",
        r.render()
    );
    // R2R does not need them.
    assert!(check_dataset(&dir, &CheckOptions::new(Task::R2r)).is_ok());

    std::fs::remove_dir_all(dir.join("REVERIE/BBox")).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::Reverie));
    assert!(
        errors_about(&r, "REVERIE/BBox")[0].contains("goal viewpoints unknown"),
        "{}",
        r.render()
    );
}

#[test]
fn no_annotations_at_all_is_an_error() {
    let dir = scratch("empty");
    std::fs::remove_dir_all(dir.join("R2R")).unwrap();
    let r = check_dataset(&dir, &CheckOptions::new(Task::R2r));
    assert!(
        errors_about(&r, "R2R")[0].contains("no R2R annotation file"),
        "{}",
        r.render()
    );
}
