//! The evaluator against hand-computed values and a brute-force oracle
//! (Floyd-Warshall distances from the raw JSON, full-table DTW), both
//! prediction formats, per-item errors, REVERIE goal sets.

use std::collections::HashMap;

use nav_common::{fixtures, floyd};
use serde_json::{json, Value};
use vln::graph::{Connectivity, NodeSpec, ScanGraph};
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::{score_predictions, ItemScores};
use vln::metrics::*;
use vln::preds::{parse_predictions, read_predictions, write_official};

mod nav_common;

fn line() -> ScanGraph {
    let p = |id: &str, x: f64, y: f64| NodeSpec {
        id: id.into(),
        position: [x, y, 0.0],
        height: 1.5,
    };
    let nodes = vec![
        p("a", 0.0, 0.0),
        p("b", 3.0, 0.0),
        p("c", 6.0, 0.0),
        p("d", 6.0, 4.0),
    ];
    ScanGraph::build("line", nodes, &[(0, 1), (1, 2), (2, 3)]).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn hand_computed_r2r() {
    let g = line();
    let r = [0, 1, 2, 3]; // L_R = 10
    let s = r2r_item(&g, &[0, 1, 2], &r);
    assert_eq!(
        (s.ne, s.oe, s.sr, s.osr, s.tl, s.spl, s.steps),
        (4.0, 4.0, 0.0, 0.0, 6.0, 0.0, 2.0)
    );
    assert!(close(s.ndtw, (-1.0f64 / 3.0).exp()) && s.sdtw == 0.0);
    let pc = (3.0 + (-4.0f64 / 3.0).exp()) / 4.0;
    let epl = pc * 10.0;
    assert!(close(s.cls, pc * epl / (epl + (epl - 6.0).abs())));

    let s = r2r_item(&g, &[0, 1, 0, 1, 2, 3], &r);
    assert_eq!(
        (s.ne, s.sr, s.osr, s.tl, s.steps),
        (0.0, 1.0, 1.0, 16.0, 5.0)
    );
    assert!(close(s.spl, 10.0 / 16.0));
    assert!(close(s.ndtw, (-0.25f64).exp()) && close(s.sdtw, (-0.25f64).exp()));
    assert!(close(s.cls, 0.625));

    // Ending exactly 3 m from the goal fails (success is NE < 3 m), likewise OE.
    let s = r2r_item(&g, &[0, 1], &[0, 1, 2]);
    assert_eq!((s.ne, s.sr), (3.0, 0.0));
    let s = r2r_item(&g, &[3, 2, 1, 2], &[3, 2, 1, 0]);
    assert_eq!((s.oe, s.osr, s.sr), (3.0, 0.0, 0.0));

    let m = R2rMeans::of(&[r2r_item(&g, &[0, 1, 2, 3], &r), r2r_item(&g, &[0], &r)]);
    assert!(close(m.sr, 50.0) && close(m.spl, 50.0) && close(m.tl, 5.0) && close(m.ne, 5.0));
}

#[test]
fn hand_computed_reverie() {
    let g = line();
    let s = reverie_item(&g, &[0, 1, 2], &[0, 1, 2, 3], &[2, 3], true);
    assert_eq!(
        (s.sr, s.osr, s.rgs, s.tl, s.steps),
        (1.0, 1.0, 1.0, 6.0, 2.0)
    );
    assert!(close(s.spl, 1.0) && close(s.rgspl, 1.0)); // 10 / max(6, 10)
    let s = reverie_item(&g, &[0, 1, 2, 1], &[0, 1, 2], &[2], false);
    assert_eq!(
        (s.sr, s.osr, s.spl, s.rgs, s.rgspl),
        (0.0, 1.0, 0.0, 0.0, 0.0)
    );
}

/// Brute-force reference metrics on viewpoint ids (DESIGN §4 formulas).
struct Oracle {
    ix: HashMap<String, usize>,
    d: Vec<Vec<f64>>,
}

impl Oracle {
    fn new(file: &std::path::Path) -> Self {
        let (ids, d, _) = floyd(file);
        Oracle {
            ix: ids.into_iter().enumerate().map(|(i, s)| (s, i)).collect(),
            d,
        }
    }
    fn dist(&self, a: &str, b: &str) -> f64 {
        self.d[self.ix[a]][self.ix[b]]
    }
    fn len(&self, p: &[&str]) -> f64 {
        (1..p.len()).map(|i| self.dist(p[i - 1], p[i])).sum()
    }
    fn dtw(&self, p: &[&str], r: &[&str]) -> f64 {
        let mut t = vec![vec![f64::INFINITY; r.len() + 1]; p.len() + 1];
        t[0][0] = 0.0;
        for i in 1..=p.len() {
            for j in 1..=r.len() {
                t[i][j] = self.dist(p[i - 1], r[j - 1])
                    + t[i - 1][j].min(t[i][j - 1]).min(t[i - 1][j - 1]);
            }
        }
        t[p.len()][r.len()]
    }
    fn score(&self, p: &[&str], r: &[&str]) -> [f64; 10] {
        let goal = r[r.len() - 1];
        let ne = self.dist(p[p.len() - 1], goal);
        let oe = p
            .iter()
            .map(|x| self.dist(x, goal))
            .fold(f64::INFINITY, f64::min);
        let sr = if ne < 3.0 { 1.0 } else { 0.0 };
        let tl = self.len(p);
        let lr = self.len(r);
        let ndtw = (-self.dtw(p, r) / (3.0 * r.len() as f64)).exp();
        let pc = r
            .iter()
            .map(|x| {
                (-p.iter()
                    .map(|y| self.dist(x, y))
                    .fold(f64::INFINITY, f64::min)
                    / 3.0)
                    .exp()
            })
            .sum::<f64>()
            / r.len() as f64;
        let epl = pc * lr;
        let cls = pc * epl / (epl + (epl - tl).abs());
        [
            ne,
            oe,
            sr,
            if oe < 3.0 { 1.0 } else { 0.0 },
            sr * lr / tl.max(lr).max(0.01),
            ndtw,
            sr * ndtw,
            cls,
            tl,
            (p.len() - 1) as f64,
        ]
    }
}

fn as_array(s: &R2rScores) -> [f64; 10] {
    [
        s.ne, s.oe, s.sr, s.osr, s.spl, s.ndtw, s.sdtw, s.cls, s.tl, s.steps,
    ]
}

fn conn() -> Connectivity {
    Connectivity::new(fixtures().join("connectivity")).unwrap()
}

fn r2r_gt() -> GroundTruth {
    GroundTruth::load(
        Task::R2r,
        &fixtures().join("r2r/R2R_val_unseen_subset.json"),
    )
    .unwrap()
}

#[test]
fn random_walks_match_brute_force_in_both_formats() {
    let conn = conn();
    let gt = r2r_gt();
    let mut ids: Vec<&String> = gt.items.keys().collect();
    ids.sort();
    let mut seed = 0x9e3779b97f4a7c15u64;
    let mut rnd = |n: usize| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) % n as u64) as usize
    };
    let (mut official, mut duet, mut walks) = (Vec::new(), Vec::new(), Vec::new());
    for id in &ids {
        let item = &gt.items[*id];
        let g = conn.scan(&item.scan).unwrap();
        let mut v = g.index_of(&item.path[0]).unwrap();
        let mut walk = vec![g.id(v).to_string()];
        // Mostly follow the GT path for a while, then wander: covers successes and failures.
        let follow = rnd(item.path.len() + 1);
        for k in 1..follow {
            walk.push(item.path[k].clone());
        }
        if let Some(last) = walk.last() {
            v = g.index_of(last).unwrap();
        }
        for _ in 0..rnd(8) {
            let nb = g.neighbours(v);
            v = nb[rnd(nb.len())].0;
            walk.push(g.id(v).to_string());
        }
        // Official format with turns in place (repeated viewpoints).
        let mut traj = Vec::new();
        for (k, w) in walk.iter().enumerate() {
            traj.push(json!([w, 0.5 * k as f64, 0.0]));
            if rnd(3) == 0 {
                traj.push(json!([w, 0.5 * k as f64 + 0.5, 0.0]));
            }
        }
        official.push(json!({"instr_id": id, "trajectory": traj}));
        let mut actions = vec![json!([walk[0]])];
        for w in walk.iter().skip(1) {
            actions.push(json!([w]));
        }
        duet.push(json!({"instr_id": id, "trajectory": actions}));
        walks.push(walk);
    }
    let oracles: HashMap<String, Oracle> = conn
        .scans()
        .unwrap()
        .into_iter()
        .map(|s| (s.clone(), Oracle::new(&conn.file_of(&s))))
        .collect();
    for text in [
        serde_json::to_string(&official).unwrap(),
        serde_json::to_string(&duet).unwrap(),
    ] {
        let preds = parse_predictions("p.json".as_ref(), &text).unwrap();
        let rep = score_predictions(&gt, &conn, None, &preds).unwrap();
        assert!(rep.errors.is_empty(), "{:?}", rep.errors);
        assert_eq!(rep.items.len(), ids.len());
        let mut sums = [0.0; 10];
        for (item, walk) in rep.items.iter().zip(&walks) {
            let g = &gt.items[&item.instr_id];
            let p: Vec<&str> = walk.iter().map(String::as_str).collect();
            let r: Vec<&str> = g.path.iter().map(String::as_str).collect();
            let want = oracles[&g.scan].score(&p, &r);
            let ItemScores::R2r(s) = item.scores else {
                panic!()
            };
            for (k, (a, b)) in as_array(&s).iter().zip(want).enumerate() {
                assert!(
                    (a - b).abs() < 1e-6,
                    "{} metric {k}: {a} vs {b}",
                    item.instr_id
                );
                sums[k] += b;
            }
        }
        let means = rep.means_json();
        let n = ids.len() as f64;
        assert!((means["sr"].as_f64().unwrap() - 100.0 * sums[2] / n).abs() < 1e-6);
        assert!((means["ne"].as_f64().unwrap() - sums[0] / n).abs() < 1e-6);
        assert!((means["cls"].as_f64().unwrap() - 100.0 * sums[7] / n).abs() < 1e-6);
        assert!(
            sums[2] > 0.0 && sums[2] < n,
            "walks mix successes and failures"
        );
    }
}

#[test]
fn fixture_shortest_agent_scores_100() {
    let conn = conn();
    let gt = r2r_gt();
    let preds = read_predictions(&fixtures().join("r2r/shortest_agent_subset.json")).unwrap();
    let rep = score_predictions(&gt, &conn, None, &preds).unwrap();
    assert!(rep.errors.is_empty(), "{:?}", rep.errors);
    assert_eq!((rep.items.len(), rep.unpredicted), (204, 0));
    let m = rep.means_json();
    assert!(
        close(m["sr"].as_f64().unwrap(), 100.0) && close(m["spl"].as_f64().unwrap(), 100.0),
        "{m}"
    );
    assert!(close(m["ne"].as_f64().unwrap(), 0.0) && close(m["osr"].as_f64().unwrap(), 100.0));
    assert!(m["ndtw"].as_f64().unwrap() <= 100.0 && m["ndtw"].as_f64().unwrap() > 90.0);

    // Round trip through the official writer keeps every score.
    let dir = std::env::temp_dir().join(format!("nav_metrics_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("official.json");
    write_official(&out, &preds).unwrap();
    let again = read_predictions(&out).unwrap();
    assert_eq!(again, preds);
    let rep2 = score_predictions(&gt, &conn, None, &again).unwrap();
    assert_eq!(rep2.items, rep.items);
    rep.write_per_item(&dir.join("items.jsonl")).unwrap();
    let rows = std::fs::read_to_string(dir.join("items.jsonl")).unwrap();
    let first: Value = serde_json::from_str(rows.lines().next().unwrap()).unwrap();
    for k in [
        "instr_id", "ne", "oe", "sr", "osr", "spl", "ndtw", "sdtw", "cls", "tl", "steps",
    ] {
        assert!(first.get(k).is_some(), "per-item row lacks {k}: {first}");
    }
    assert_eq!(first["sr"], json!(1.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn invalid_items_are_reported_not_scored() {
    let conn = conn();
    let gt = r2r_gt();
    let good = read_predictions(&fixtures().join("r2r/shortest_agent_subset.json")).unwrap();
    let p0 = &good[0];
    let item = &gt.items[&p0.instr_id];
    let g = conn.scan(&item.scan).unwrap();
    let start = item.path[0].clone();
    let s = g.index_of(&start).unwrap();
    let far = (0..g.len()).find(|&j| j != s && !g.is_edge(s, j)).unwrap();
    let other = g.id(g.neighbours(s)[0].0).to_string();
    let mut bad_gt = gt.items.clone();
    bad_gt.insert(
        "missing_scan_0".into(),
        vln::metrics::ground_truth::GtItem {
            scan: "noSuchScan".into(),
            path: vec!["x".into(), "y".into()],
            obj_id: None,
        },
    );
    let gt2 = GroundTruth {
        task: Task::R2r,
        file: gt.file.clone(),
        items: bad_gt,
    };
    let text = json!([
        {"instr_id": "999999_0", "trajectory": [[start, 0.0, 0.0]]},
        {"instr_id": p0.instr_id, "trajectory": [[other, 0.0, 0.0]]},
        {"instr_id": good[1].instr_id, "trajectory": [[gt.items[&good[1].instr_id].path[0]], ["nonexistentviewpoint"]]},
        {"instr_id": good[2].instr_id, "trajectory": [[gt.items[&good[2].instr_id].path[0], 0.0, 0.0]]},
        {"instr_id": good[2].instr_id, "trajectory": [[gt.items[&good[2].instr_id].path[0], 0.0, 0.0]]},
        {"instr_id": "missing_scan_0", "trajectory": [["x"]]},
    ]);
    let mut preds = parse_predictions("p.json".as_ref(), &text.to_string()).unwrap();
    // A non-adjacent jump from the true start.
    let mut jump = p0.clone();
    jump.instr_id = good[3].instr_id.clone();
    let gi = &gt.items[&jump.instr_id];
    let g3 = conn.scan(&gi.scan).unwrap();
    let s3 = g3.index_of(&gi.path[0]).unwrap();
    let far3 = (0..g3.len())
        .find(|&j| j != s3 && !g3.is_edge(s3, j))
        .unwrap();
    jump.trajectory = vec![
        vln::preds::TrajPoint {
            viewpoint: gi.path[0].clone(),
            heading: None,
            elevation: None,
        },
        vln::preds::TrajPoint {
            viewpoint: g3.id(far3).to_string(),
            heading: None,
            elevation: None,
        },
    ];
    preds.push(jump);
    let _ = far;
    let rep = score_predictions(&gt2, &conn, None, &preds).unwrap();
    let msgs: Vec<String> = rep
        .errors
        .iter()
        .map(|e| format!("{}: {}", e.instr_id, e.msg))
        .collect();
    assert_eq!(rep.errors.len(), 6, "{msgs:#?}");
    assert_eq!(rep.items.len(), 1, "only the first copy of good[2] scores");
    let has = |id: &str, s: &str| msgs.iter().any(|m| m.starts_with(id) && m.contains(s));
    assert!(has("999999_0", "unknown instr_id"), "{msgs:#?}");
    assert!(has(&p0.instr_id, "starts at"), "{msgs:#?}");
    assert!(
        has(&good[1].instr_id, "unknown viewpoint nonexistentviewpoint"),
        "{msgs:#?}"
    );
    assert!(has(&good[2].instr_id, "duplicate"), "{msgs:#?}");
    assert!(has("missing_scan_0", "noSuchScan"), "{msgs:#?}");
    assert!(has(&good[3].instr_id, "not connected"), "{msgs:#?}");

    let e = parse_predictions(
        "p.json".as_ref(),
        r#"[{"instr_id": "1_0", "trajectory": [[1, 2]]}]"#,
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("p.json") && e.to_string().contains("1_0 trajectory[0]"),
        "{e}"
    );
}

fn reverie() -> (GroundTruth, Obj2Vps) {
    let gt = GroundTruth::load(
        Task::Reverie,
        &fixtures().join("nav_reverie/REVERIE_val_unseen_subset.json"),
    )
    .unwrap();
    let o = Obj2Vps::load(&fixtures().join("nav_reverie/BBox"), None).unwrap();
    (gt, o)
}

#[test]
fn reverie_gt_walk_scores_100_and_grounding_counts() {
    let conn = conn();
    let (gt, o) = reverie();
    assert!(gt.items.keys().all(|k| k.matches('_').count() == 2));
    let mut preds = read_predictions(&fixtures().join("nav_reverie/gt_walk_duet.json")).unwrap();
    let rep = score_predictions(&gt, &conn, Some(&o), &preds).unwrap();
    assert!(rep.errors.is_empty(), "{:?}", rep.errors);
    let m = rep.means_json();
    for k in ["sr", "osr", "spl", "rgs", "rgspl"] {
        assert!(close(m[k].as_f64().unwrap(), 100.0), "{k}: {m}");
    }
    // Wrong object on every other item halves RGS; stopping at the start fails.
    for (k, p) in preds.iter_mut().enumerate() {
        if k % 2 == 0 {
            p.pred_obj_id = Some("-1".into());
        }
    }
    let n = preds.len() as f64;
    let m = score_predictions(&gt, &conn, Some(&o), &preds)
        .unwrap()
        .means_json();
    assert!(
        close(m["rgs"].as_f64().unwrap(), 100.0 * (n / 2.0).floor() / n),
        "{m}"
    );
    assert!(close(m["sr"].as_f64().unwrap(), 100.0));
    for p in &mut preds {
        p.trajectory.truncate(1);
    }
    let rep = score_predictions(&gt, &conn, Some(&o), &preds).unwrap();
    for it in &rep.items {
        let ItemScores::Reverie(s) = it.scores else {
            panic!()
        };
        let g = &gt.items[&it.instr_id];
        let goals = o.goals(&g.scan, g.obj_id.as_deref().unwrap()).unwrap();
        assert_eq!(s.sr, if goals.contains(&g.path[0]) { 1.0 } else { 0.0 });
        assert_eq!((s.tl, s.steps), (0.0, 0.0));
    }
    assert!(
        score_predictions(&gt, &conn, None, &preds).is_err(),
        "REVERIE without BBoxes"
    );
}

#[test]
fn merged_bboxes_file_gives_the_same_goals() {
    let dir = fixtures().join("nav_reverie/BBox");
    let mut merged = serde_json::Map::new();
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    for f in &names {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let stem = f.file_stem().unwrap().to_str().unwrap().to_string();
        let (_, vp) = stem.split_once('_').unwrap();
        merged.insert(stem.clone(), v[vp].clone());
    }
    let tmp = std::env::temp_dir().join(format!("nav_bboxes_{}.json", std::process::id()));
    std::fs::write(&tmp, Value::Object(merged).to_string()).unwrap();
    let a = Obj2Vps::load(&dir, None).unwrap();
    let b = Obj2Vps::load(&tmp, None).unwrap();
    std::fs::remove_file(&tmp).unwrap();
    let (gt, _) = reverie();
    assert!(a.len() > 50 && a.len() == b.len());
    for g in gt.items.values() {
        let o = g.obj_id.as_deref().unwrap();
        assert_eq!(a.goals(&g.scan, o), b.goals(&g.scan, o));
        // The GT path ends where the object is visible.
        assert!(a
            .goals(&g.scan, o)
            .unwrap()
            .contains(g.path.last().unwrap()));
    }
}

#[test]
fn reverie_goals_missing_from_the_graph_are_item_errors() {
    let conn = conn();
    let (gt, _) = reverie();
    let preds = read_predictions(&fixtures().join("nav_reverie/gt_walk_duet.json")).unwrap();
    let p = preds[0].clone();
    let item = &gt.items[&p.instr_id];
    let obj = item.obj_id.clone().unwrap();
    // The object is seen from a real goal and from a viewpoint the scan lacks.
    let goal = item.path.last().unwrap();
    let bboxes = json!({
        format!("{}_{goal}", item.scan): {obj.as_str(): {"visible_pos": [1]}},
        format!("{}_nosuchviewpoint", item.scan): {obj.as_str(): {"visible_pos": [1]}},
    });
    let tmp = std::env::temp_dir().join(format!("nav_bboxes_ghost_{}.json", std::process::id()));
    std::fs::write(&tmp, bboxes.to_string()).unwrap();
    let o = Obj2Vps::load(&tmp, None).unwrap();
    std::fs::remove_file(&tmp).unwrap();
    let rep = score_predictions(&gt, &conn, Some(&o), std::slice::from_ref(&p)).unwrap();
    assert!(rep.items.is_empty(), "scored despite a missing goal");
    assert_eq!(
        rep.errors,
        vec![vln::metrics::score::ItemError {
            instr_id: p.instr_id.clone(),
            msg: format!(
                "goal viewpoint nosuchviewpoint of object {obj} (BBox annotations) is not in scan {}",
                item.scan
            ),
        }]
    );
}

#[test]
fn object_ids_are_written_as_they_were_read() {
    let text = json!([
        {"instr_id": "1_0", "trajectory": [["a"]], "predObjId": "007"},
        {"instr_id": "2_0", "trajectory": [["a"]], "predObjId": 12},
        {"instr_id": "3_0", "trajectory": [["a"]], "predObjId": "+5"},
        {"instr_id": "4_0", "trajectory": [["a"]], "predObjId": "-3"},
        {"instr_id": "5_0", "trajectory": [["a"]], "predObjId": "chair_3"},
    ]);
    let preds = parse_predictions("p.json".as_ref(), &text.to_string()).unwrap();
    let out = std::env::temp_dir().join(format!("nav_official_ids_{}.json", std::process::id()));
    write_official(&out, &preds).unwrap();
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let ids: Vec<Value> = written
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["predObjId"].clone())
        .collect();
    assert_eq!(
        ids,
        vec![
            json!("007"),
            json!(12),
            json!("+5"),
            json!(-3),
            json!("chair_3")
        ]
    );
    let back = read_predictions(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    assert_eq!(
        back.iter()
            .map(|p| p.pred_obj_id.clone().unwrap())
            .collect::<Vec<_>>(),
        ["007", "12", "+5", "-3", "chair_3"]
    );
}
