//! Checks on the full real data (COSMO_DATA=../shared/data): every
//! ground-truth path is a connected walk, the shortest agent scores
//! SR = SPL = 100 on R2R val_unseen, candidates on all 90 scans.

use std::path::PathBuf;

use nav_common::{check_scan_candidates, real_data};
use vln::graph::Connectivity;
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::score_predictions;
use vln::preds::{read_predictions, Prediction, TrajPoint};

mod nav_common;

fn data() -> PathBuf {
    real_data().expect("set COSMO_DATA to the shared data folder")
}

fn conn() -> Connectivity {
    Connectivity::new(data().join("matterport/connectivity")).unwrap()
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn all_ground_truth_paths_are_connected_walks() {
    let conn = conn();
    let mut files = Vec::new();
    for s in ["train", "val_seen", "val_unseen", "test"] {
        files.push((Task::R2r, data().join(format!("R2R/R2R_{s}.json"))));
        files.push((
            Task::Reverie,
            data().join(format!("REVERIE/REVERIE_{s}.json")),
        ));
    }
    let mut walks = 0;
    for (task, file) in files {
        let gt = GroundTruth::load(task, &file).unwrap();
        assert!(!gt.items.is_empty());
        for (id, item) in &gt.items {
            let g = conn.scan(&item.scan).unwrap();
            let ix: Vec<usize> = item
                .path
                .iter()
                .map(|v| {
                    g.index_of(v).unwrap_or_else(|| {
                        panic!("{}: {id}: {v} not in {}", file.display(), item.scan)
                    })
                })
                .collect();
            for w in ix.windows(2) {
                assert!(
                    g.is_edge(w[0], w[1]),
                    "{}: {id}: {} -> {} is not an edge",
                    file.display(),
                    g.id(w[0]),
                    g.id(w[1])
                );
            }
            walks += 1;
        }
    }
    assert!(walks > 40_000, "{walks}");
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn shortest_agent_scores_100_on_val_unseen() {
    let conn = conn();
    let gt = GroundTruth::load(Task::R2r, &data().join("R2R/R2R_val_unseen.json")).unwrap();
    let preds = read_predictions(&data().join("R2R/val_unseen_shortest_agent.json")).unwrap();
    let rep = score_predictions(&gt, &conn, None, &preds).unwrap();
    assert!(
        rep.errors.is_empty(),
        "{:?}",
        &rep.errors[..rep.errors.len().min(5)]
    );
    assert_eq!((rep.items.len(), rep.unpredicted), (2349, 0));
    let m = rep.means_json();
    assert!((m["sr"].as_f64().unwrap() - 100.0).abs() < 1e-9, "{m}");
    assert!((m["spl"].as_f64().unwrap() - 100.0).abs() < 1e-9, "{m}");
    let ndtw = m["ndtw"].as_f64().unwrap();
    assert!(ndtw < 100.0 && ndtw > 99.0, "{m}");
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn reverie_gt_walks_score_100_on_val_unseen() {
    let conn = conn();
    let gt = GroundTruth::load(
        Task::Reverie,
        &data().join("REVERIE/REVERIE_val_unseen.json"),
    )
    .unwrap();
    let scans = gt.items.values().map(|g| g.scan.clone()).collect();
    let o = Obj2Vps::load(&data().join("REVERIE/BBox"), Some(&scans)).unwrap();
    let preds: Vec<Prediction> = gt
        .items
        .iter()
        .map(|(id, g)| Prediction {
            instr_id: id.clone(),
            trajectory: g
                .path
                .iter()
                .map(|v| TrajPoint {
                    viewpoint: v.clone(),
                    heading: None,
                    elevation: None,
                })
                .collect(),
            pred_obj_id: g.obj_id.clone(),
        })
        .collect();
    let rep = score_predictions(&gt, &conn, Some(&o), &preds).unwrap();
    assert!(
        rep.errors.is_empty(),
        "{:?}",
        &rep.errors[..rep.errors.len().min(5)]
    );
    let m = rep.means_json();
    for k in ["sr", "spl", "rgs", "rgspl"] {
        assert!((m[k].as_f64().unwrap() - 100.0).abs() < 1e-9, "{k}: {m}");
    }
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn candidates_on_all_scans_match_brute_force() {
    let conn = conn();
    let scans = conn.scans().unwrap();
    assert_eq!(scans.len(), 90);
    let mut vps = 0;
    for s in &scans {
        check_scan_candidates(&conn, s);
        vps += conn.scan(s).unwrap().len();
    }
    assert_eq!(vps, 10_567);
}
