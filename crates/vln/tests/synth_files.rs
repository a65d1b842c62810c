//! A written synthetic folder read back by the project's real loaders,
//! scored by the real evaluator, and the baselines run on it.

use std::path::PathBuf;
use std::sync::OnceLock;

use vln::annotations::{bbox_source, load_split, Obj2Vps, Task};
use vln::baselines::{run_baseline, Policy};
use vln::features::{ObjectFeatureStore, ViewFeatureStore};
use vln::graph::Connectivity;
use vln::metrics::ground_truth::GroundTruth;
use vln::metrics::score::score_predictions;
use vln::preds::{Prediction, TrajPoint};
use vln::synth::stats::{dataset_stats, DataPaths};
use vln::synth::write::write_world;
use vln::synth::{generate, Split, SynthConfig, SynthWorld};
use vln::tokenizer::InstrTokenizer;

fn cfg() -> SynthConfig {
    SynthConfig {
        seed: 11,
        houses: 8,
        logit_dim: 0,
        train_paths: 6,
        val_seen_paths: 2,
        unseen_paths: 12,
        ..SynthConfig::default()
    }
}

/// One world written once for all tests of this file.
fn folder() -> &'static (SynthWorld, PathBuf) {
    static F: OnceLock<(SynthWorld, PathBuf)> = OnceLock::new();
    F.get_or_init(|| {
        let w = generate(&cfg());
        // A fixed name: each run replaces the previous run's folder instead of piling up.
        let dir = std::env::temp_dir().join("cosmo_synth_files_test");
        let _ = std::fs::remove_dir_all(&dir);
        let vocab =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/bert/vocab.txt");
        let tok = InstrTokenizer::from_vocab(&vocab).expect("fixture vocab");
        write_world(&w, &dir, Some(&tok)).expect("write_world");
        (w, dir)
    })
}

#[test]
fn connectivity_loader_reads_the_houses() {
    let (w, dir) = folder();
    let conn = Connectivity::new(dir.join("connectivity")).unwrap();
    let mut scans = conn.scans().unwrap();
    let mut want: Vec<String> = w.houses.iter().map(|h| h.scan.clone()).collect();
    scans.sort();
    want.sort();
    assert_eq!(scans, want);
    let listed = std::fs::read_to_string(dir.join("connectivity/scans.txt")).unwrap();
    assert_eq!(listed.lines().count(), w.houses.len());
    for h in &w.houses {
        let g = conn.scan(&h.scan).unwrap();
        assert_eq!(g.len(), h.n());
        for (i, v) in h.viewpoints.iter().enumerate() {
            let gi = g.require(&v.id).unwrap();
            let p = g.position(gi);
            assert!((0..3).all(|k| (p[k] - v.pos[k]).abs() < 1e-9));
            let mut nb: Vec<&str> = g.neighbours(gi).iter().map(|&(j, _)| g.id(j)).collect();
            let mut want: Vec<&str> = h.adj[i]
                .iter()
                .map(|&j| h.viewpoints[j].id.as_str())
                .collect();
            nb.sort();
            want.sort();
            assert_eq!(nb, want, "{} {}", h.scan, v.id);
        }
    }
}

#[test]
fn annotation_loaders_read_every_split() {
    let (w, dir) = folder();
    let o2v = Obj2Vps::load(&bbox_source(dir).unwrap(), None).unwrap();
    for (task, items) in [(Task::R2r, &w.r2r), (Task::Reverie, &w.reverie)] {
        for s in [Split::Train, Split::ValSeen, Split::ValUnseen, Split::Test] {
            let d = load_split(dir, task, s.name(), None, Some(&o2v)).unwrap();
            let n = items
                .iter()
                .filter(|i| i.split == s)
                .map(|i| i.instructions.len())
                .sum::<usize>();
            assert_eq!(d.items.len(), n, "{task:?} {}", s.name());
            assert!(
                d.items
                    .iter()
                    .all(|i| i.instr_encoding.len() > 5 && i.instr_encoding[0] == 101),
                "[CLS] first"
            );
            if s == Split::Test {
                assert!(
                    d.episodes.iter().all(|e| e.path.len() == 1),
                    "test files hold only the start"
                );
            }
        }
    }
    // REVERIE goal sets from the BBox files are exactly where the target is visible.
    let d = load_split(dir, Task::Reverie, "val_unseen", None, Some(&o2v)).unwrap();
    for item in &d.items {
        let h = w.house(&item.scan).unwrap();
        let obj: u32 = item.obj_id.as_ref().unwrap().parse().unwrap();
        let o = h.objects.iter().position(|x| x.id == obj).unwrap();
        let mut want: Vec<&str> = vln::synth::paths::obj2vps(h)[o]
            .iter()
            .map(|&v| h.viewpoints[v].id.as_str())
            .collect();
        let mut got: Vec<&str> = item.goals.iter().map(String::as_str).collect();
        want.sort();
        got.sort();
        assert_eq!(got, want);
        assert!(item.goals.contains(item.path.last().unwrap()));
    }
}

#[test]
fn feature_stores_read_what_was_generated() {
    let (w, dir) = folder();
    let views = ViewFeatureStore::open(dir.join("features/views.hdf5")).unwrap();
    assert_eq!(views.len(), w.houses.iter().map(|h| h.n()).sum::<usize>());
    let objects = ObjectFeatureStore::open(dir.join("features/objects.hdf5")).unwrap();
    for (hi, h) in w.houses.iter().enumerate().take(3) {
        for v in (0..h.n()).step_by(7) {
            let want = w.view_features(hi, v);
            let got = views.get(&h.scan, &h.viewpoints[v].id).unwrap();
            for ix in [0, 13, 35] {
                assert_eq!(got.view(ix), &want[ix * 768..(ix + 1) * 768]);
            }
            let rows = w.object_features(hi, v);
            if rows.obj_ids.is_empty() {
                continue;
            }
            let o = objects.get(&h.scan, &h.viewpoints[v].id).unwrap();
            let ids: Vec<String> = rows.obj_ids.iter().map(|i| i.to_string()).collect();
            assert_eq!(o.obj_ids, ids);
            assert_eq!(o.object(0), &rows.feats[..768]);
        }
    }
}

#[test]
fn evaluator_scores_ground_truth_paths_perfectly() {
    let (_, dir) = folder();
    let conn = Connectivity::new(dir.join("connectivity")).unwrap();
    let file = dir.join("R2R/R2R_val_unseen.json");
    let gt = GroundTruth::load(Task::R2r, &file).unwrap();
    let d = load_split(dir, Task::R2r, "val_unseen", None, None).unwrap();
    let preds: Vec<Prediction> = d
        .items
        .iter()
        .map(|i| Prediction {
            instr_id: i.instr_id.clone(),
            trajectory: i
                .path
                .iter()
                .map(|v| TrajPoint {
                    viewpoint: v.clone(),
                    heading: Some(0.0),
                    elevation: Some(0.0),
                })
                .collect(),
            pred_obj_id: None,
        })
        .collect();
    let r = score_predictions(&gt, &conn, None, &preds).unwrap();
    assert!(r.errors.is_empty());
    let m = r.means_json();
    assert_eq!(m["sr"].as_f64().unwrap(), 100.0);
    assert!((m["spl"].as_f64().unwrap() - 100.0).abs() < 1e-9);
}

#[test]
fn baselines_are_low_and_the_oracle_is_high() {
    let (_, dir) = folder();
    let sr = |task, p| {
        run_baseline(dir, task, "val_unseen", p, 0, None)
            .unwrap()
            .report
            .means_json()["sr"]
            .as_f64()
            .unwrap()
    };
    let random = sr(Task::R2r, Policy::Random);
    let forward = sr(Task::R2r, Policy::Forward);
    let oracle = sr(Task::R2r, Policy::Oracle);
    assert!(random < 25.0, "random SR {random}");
    assert!(forward < 30.0, "forward SR {forward}");
    assert!(oracle > 90.0, "oracle SR {oracle}");
    let r = run_baseline(dir, Task::Reverie, "val_unseen", Policy::Oracle, 0, None)
        .unwrap()
        .report
        .means_json();
    assert!(
        r["sr"].as_f64().unwrap() > 90.0 && r["rgs"].as_f64().unwrap() > 90.0,
        "{r}"
    );
}

#[test]
fn statistics_read_the_folder() {
    let (w, dir) = folder();
    let s = dataset_stats(&DataPaths::folder(dir)).unwrap();
    assert_eq!(s.scans, w.houses.len());
    let paths = w.r2r.iter().filter(|i| i.split != Split::Test).count();
    assert_eq!(s.r2r.paths, paths);
    assert!((4.0..=6.0).contains(&s.r2r.edges.min) && s.r2r.edges.max <= 6.0);
    assert!((3.3..=4.7).contains(&s.degree), "degree {}", s.degree);
}

#[test]
fn folder_readme_and_config_round_trip() {
    let (w, dir) = folder();
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    assert!(readme.contains("--seed 11"));
    assert_eq!(vln::synth::write::read_config(dir).unwrap(), w.config);
    for f in vln::synth::write::expected_files(&w.config) {
        assert!(dir.join(&f).is_file(), "{} missing", f.display());
    }
    // No augmented paths, no train_aug file (an empty one would read as a split).
    assert!(!dir.join("R2R/R2R_train_aug.json").exists());
}

#[test]
fn odd_feature_widths_are_refused_with_a_clear_error() {
    let w = generate(&SynthConfig {
        houses: 1,
        feature_dim: 64,
        train_paths: 1,
        val_seen_paths: 0,
        ..SynthConfig::default()
    });
    let dir = std::env::temp_dir().join(format!("cosmo_synth_odd_{}", std::process::id()));
    let e = write_world(&w, &dir, None).unwrap_err().to_string();
    assert!(e.contains("feature_dim") && e.contains("768"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Real data: the statistics of the real files (printed for the README).
#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn real_statistics_match_r2r_published_figures() {
    let data = PathBuf::from(std::env::var("COSMO_DATA").expect("COSMO_DATA"));
    let s = dataset_stats(&DataPaths::shared(&data)).unwrap();
    assert_eq!(s.scans, 90);
    assert!((s.degree - 4.06).abs() < 0.05, "{}", s.degree);
    assert!((s.edge_m - 2.27).abs() < 0.05, "{}", s.edge_m);
    assert!(
        (s.r2r.metres.mean - 9.9).abs() < 0.5,
        "{}",
        s.r2r.metres.mean
    );
}

#[test]
fn dataset_check_accepts_the_folder_unchanged() {
    use vln::check::{check_dataset, CheckOptions};
    let (_, dir) = folder();
    for task in [Task::R2r, Task::Reverie] {
        let mut opts = CheckOptions::new(task);
        opts.decode = usize::MAX;
        let r = check_dataset(dir, &opts);
        assert!(r.is_ok() && r.warnings() == 0, "{}", r.render());
    }
}

#[test]
fn statistics_refuse_malformed_items() {
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/annotations/dataset/connectivity");
    let dir = std::env::temp_dir().join(format!("cosmo_stats_bad_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("R2R")).unwrap();
    let paths = DataPaths {
        connectivity: fixture,
        ..DataPaths::folder(&dir)
    };
    let file = dir.join("R2R/R2R_train.json");
    let vp = "c9e8dc09263e4d0da77d16de0ecddd39";
    for (items, want) in [
        (
            r#"[{"scan": "8194nk5LbLH", "path": [], "instructions": ["go"]}]"#.to_string(),
            "[0].path: expected a non-empty list of viewpoint ids",
        ),
        (
            format!(r#"[{{"scan": "8194nk5LbLH", "path": ["{vp}", 7], "instructions": ["go"]}}]"#),
            "[0].path: expected a non-empty list of viewpoint ids",
        ),
        (
            format!(r#"[{{"scan": "8194nk5LbLH", "path": ["{vp}"], "instructions": [3]}}]"#),
            "[0].instructions: expected a list of instruction texts",
        ),
        (
            r#"{"scan": "8194nk5LbLH"}"#.to_string(),
            "top level: expected an array of annotation items",
        ),
    ] {
        std::fs::write(&file, &items).unwrap();
        let e = dataset_stats(&paths).unwrap_err().to_string();
        assert_eq!(e, format!("{}: {want}", file.display()), "{items}");
    }
    // The same file with a well-formed item reads.
    std::fs::write(
        &file,
        format!(r#"[{{"scan": "8194nk5LbLH", "path": ["{vp}"], "instructions": ["go on"]}}]"#),
    )
    .unwrap();
    let s = dataset_stats(&paths).unwrap();
    assert_eq!((s.r2r.paths, s.r2r.words.mean), (1, 2.0));
    std::fs::remove_dir_all(&dir).unwrap();
}
