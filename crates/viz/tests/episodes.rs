//! Real fixture episodes (R2R and REVERIE val_unseen, 4 scans) through the
//! whole pipeline: files -> scene -> SVG/PNG and HTML report, checked against
//! oracles computed outside the Rust code (the connectivity JSON itself and
//! the Python-made expectations of tests/fixtures/viz/make_wrong_agent.py).

use std::path::{Path, PathBuf};

use resvg::usvg::roxmltree;
use serde_json::Value;
use vln::metrics::score::ItemScores;
use vln::preds::read_predictions;
use vln_viz::{find_prediction, layout, render_svg, ReportOptions, Run, Sources};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

fn r2r_sources() -> Sources {
    let f = fixtures();
    Sources::load(
        &f.join("connectivity"),
        &f.join("r2r/R2R_val_unseen_subset.json"),
        None,
    )
    .unwrap()
}

/// World (x, y) of every viewpoint, read straight from the connectivity file.
fn positions(scan: &str) -> std::collections::HashMap<String, (f64, f64)> {
    let text =
        std::fs::read_to_string(fixtures().join(format!("connectivity/{scan}_connectivity.json")))
            .unwrap();
    let vps: Vec<Value> = serde_json::from_str(&text).unwrap();
    vps.iter()
        .map(|v| {
            let pose = v["pose"].as_array().unwrap();
            (
                v["image_id"].as_str().unwrap().to_string(),
                (pose[3].as_f64().unwrap(), pose[7].as_f64().unwrap()),
            )
        })
        .collect()
}

fn pred_points(svg: &str) -> Vec<Vec<(f64, f64)>> {
    let doc = roxmltree::Document::parse(svg).unwrap();
    doc.descendants()
        .filter(|n| n.attribute("class") == Some("path-pred"))
        .map(|n| {
            n.attribute("points")
                .unwrap()
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect()
        })
        .collect()
}

#[test]
fn shortest_agent_episode_follows_the_ground_truth_on_the_map() {
    let src = r2r_sources();
    let file = fixtures().join("r2r/shortest_agent_subset.json");
    let preds = read_predictions(&file).unwrap();
    let ep = src
        .episode(find_prediction(&file, &preds, "4332_0").unwrap())
        .unwrap();
    assert_eq!(ep.scene.success, Some(true));
    assert_eq!(ep.scene.predicted, ep.scene.truth);
    assert!(ep
        .scene
        .instruction
        .starts_with("Walk to the other end of the lobby"));

    // Each vertex is the projection of the viewpoint's pose from the JSON:
    // a uniform scale, y flipped, one offset.
    let pos = positions("8194nk5LbLH");
    let lay = layout(&ep.scene).unwrap();
    let proj = lay.panel_of(ep.scene.truth[0]).unwrap().proj;
    let svg = render_svg(&ep.scene).unwrap();
    let runs = pred_points(&svg);
    assert_eq!(runs.len(), 1);
    let truth_ids = &src.gt.items["4332_0"].path;
    assert_eq!(runs[0].len(), truth_ids.len());
    for (vp, &(px, py)) in truth_ids.iter().zip(&runs[0]) {
        let (x, y) = pos[vp];
        assert!((px - (proj.left + (x - proj.min_x) * proj.scale)).abs() < 0.01);
        assert!((py - (proj.top + (proj.max_y - y) * proj.scale)).abs() < 0.01);
    }
    // Picture distances are world distances times the scale.
    let (a, b) = (pos[&truth_ids[0]], pos[&truth_ids[1]]);
    let world = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    let pic =
        ((runs[0][0].0 - runs[0][1].0).powi(2) + (runs[0][0].1 - runs[0][1].1).powi(2)).sqrt();
    assert!(
        (pic - world * proj.scale).abs() < 0.05,
        "{pic} vs {}",
        world * proj.scale
    );
}

#[test]
fn wrong_trajectory_shows_failure_with_the_oracle_metrics() {
    let src = r2r_sources();
    let file = fixtures().join("viz/wrong_agent.json");
    let expected: Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("viz/wrong_agent_expected.json")).unwrap(),
    )
    .unwrap();
    let preds = read_predictions(&file).unwrap();
    for p in &preds {
        let want = &expected[&p.instr_id];
        let ep = src.episode(p).unwrap();
        let ItemScores::R2r(s) = ep.scores else {
            panic!("R2R file gives R2R scores")
        };
        assert!(
            (s.ne - want["ne"].as_f64().unwrap()).abs() < 1e-6,
            "{}",
            p.instr_id
        );
        assert!((s.tl - want["tl"].as_f64().unwrap()).abs() < 1e-6);
        assert!((s.oe - want["oe"].as_f64().unwrap()).abs() < 1e-6);
        assert_eq!(s.sr, want["sr"].as_f64().unwrap());
        assert_eq!(ep.scene.success, Some(false));
        assert_eq!(
            ep.scene.predicted.len(),
            want["trajectory"].as_array().unwrap().len()
        );
        let svg = render_svg(&ep.scene).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        // The header names the failure and the distance the oracle computed.
        let texts: Vec<&str> = doc
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .filter_map(|n| n.text())
            .collect();
        assert!(texts.contains(&"FAILURE"));
        let note = format!(
            "stopped {:.1} m from the goal (success: < 3 m)",
            want["ne"].as_f64().unwrap()
        );
        assert!(texts.contains(&note.as_str()), "{note} not in {texts:?}");
        // The step back makes one viewpoint carry two step numbers.
        let steps = want["steps"].as_u64().unwrap();
        let revisit = format!("{},{} stop", steps - 2, steps);
        assert!(
            texts.contains(&revisit.as_str()),
            "{revisit} not in {texts:?}"
        );
    }
}

#[test]
fn reverie_goals_are_the_targets_viewpoints() {
    let f = fixtures();
    let src = Sources::load(
        &f.join("connectivity"),
        &f.join("nav_reverie/REVERIE_val_unseen_subset.json"),
        Some(&f.join("nav_reverie/BBox")),
    )
    .unwrap();
    let file = f.join("nav_reverie/gt_walk_duet.json");
    let preds = read_predictions(&file).unwrap();
    let p = &preds[0];
    let ep = src.episode(p).unwrap();
    assert_eq!(ep.scene.success, Some(true));
    let ItemScores::Reverie(s) = ep.scores else {
        panic!("REVERIE scores")
    };
    assert_eq!((s.sr, s.rgs), (1.0, 1.0));

    // Oracle: viewpoints whose BBox file lists the target with a visible_pos.
    let item = &src.gt.items[&p.instr_id];
    let obj = item.obj_id.as_deref().unwrap();
    let mut want: Vec<String> = std::fs::read_dir(f.join("nav_reverie/BBox"))
        .unwrap()
        .filter_map(|e| {
            let e = e.unwrap();
            let name = e.file_name().to_string_lossy().into_owned();
            let (scan, vp) = name.strip_suffix(".json")?.split_once('_')?;
            if scan != item.scan {
                return None;
            }
            let v: Value =
                serde_json::from_str(&std::fs::read_to_string(e.path()).unwrap()).unwrap();
            let seen = v[vp][obj]["visible_pos"]
                .as_array()
                .is_some_and(|a| !a.is_empty());
            seen.then(|| vp.to_string())
        })
        .collect();
    want.sort();
    let mut got: Vec<String> = ep
        .scene
        .goals
        .iter()
        .map(|&i| ep.scene.nodes[i].id.clone())
        .collect();
    got.sort();
    assert_eq!(got, want);
    // One star per goal viewpoint on the map (plus the legend's).
    let svg = render_svg(&ep.scene).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let stars = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("goal"))
        .count();
    assert_eq!(stars, want.len() + 1);
    assert!(svg.contains("goal viewpoints of the target"));
}

#[test]
fn missing_inputs_are_named() {
    let f = fixtures();
    let err = Sources::load(
        &f.join("connectivity"),
        &f.join("nav_reverie/REVERIE_val_unseen_subset.json"),
        None,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("REVERIE_val_unseen_subset.json") && err.contains("--bboxes"),
        "{err}"
    );
    let file = f.join("r2r/shortest_agent_subset.json");
    let preds = read_predictions(&file).unwrap();
    let err = find_prediction(&file, &preds, "no_such_0")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("shortest_agent_subset.json") && err.contains("no_such_0"),
        "{err}"
    );
    // A viewpoint that is not in the scan.
    let mut p = preds[0].clone();
    p.trajectory[1].viewpoint = "deadbeef".into();
    let err = r2r_sources().episode(&p).unwrap_err().to_string();
    assert!(
        err.contains(&p.instr_id) && err.contains("deadbeef") && err.contains("position 1"),
        "{err}"
    );
}

#[test]
fn report_scores_buckets_and_gallery() {
    let f = fixtures();
    let src = r2r_sources();
    let short = f.join("r2r/shortest_agent_subset.json");
    let wrong = f.join("viz/wrong_agent.json");
    let runs = vec![
        Run {
            name: "shortest".into(),
            preds: read_predictions(&short).unwrap(),
            file: short,
        },
        Run {
            name: "wrong".into(),
            preds: read_predictions(&wrong).unwrap(),
            file: wrong,
        },
    ];
    let out = std::env::temp_dir().join(format!("vln-viz-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let summary = vln_viz::write_report(
        &src,
        &runs,
        &out,
        &ReportOptions {
            gallery: 2,
            title: "fixture <report>".into(),
        },
    )
    .unwrap();
    assert_eq!(summary.scored, vec![204, 2]);
    assert_eq!(summary.maps.len(), 4);
    // One map per annotated path (R2R ids are "<path_id>_<j>").
    let mut paths: Vec<&str> = summary
        .maps
        .iter()
        .map(|m| m.trim_start_matches("maps/").split('_').next().unwrap())
        .collect();
    paths.sort();
    paths.dedup();
    assert_eq!(paths.len(), 4, "{:?}", summary.maps);
    for m in &summary.maps {
        let png = std::fs::read(out.join(m)).unwrap();
        let pix = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
        assert_eq!(pix.width(), 1200);
    }
    let html = std::fs::read_to_string(&summary.index).unwrap();
    assert!(html.contains("<title>fixture &lt;report&gt;</title>"));
    // Summary rows: the shortest agent scores SR = SPL = 100, the wrong one 0.
    assert!(
        html.contains("<tr><td title=\"")
            && html.contains(
                ">shortest</td><td>204</td><td>0</td><td>0</td><td>100.00</td><td>100.00</td>"
            ),
        "{html}"
    );
    assert!(html.contains(">wrong</td><td>2</td><td>0</td><td>202</td><td>0.00</td><td>0.00</td>"));

    // Bucket counts against a count made here from the annotation text.
    let ann: Vec<Value> = serde_json::from_str(
        &std::fs::read_to_string(f.join("r2r/R2R_val_unseen_subset.json")).unwrap(),
    )
    .unwrap();
    let mut counts = [0usize; 3];
    for it in &ann {
        for s in it["instructions"].as_array().unwrap() {
            let w = s
                .as_str()
                .unwrap()
                .split_whitespace()
                .filter(|t| t.chars().any(char::is_alphanumeric))
                .count();
            counts[if w < 20 {
                0
            } else if w <= 40 {
                1
            } else {
                2
            }] += 1;
        }
    }
    assert_eq!(counts.iter().sum::<usize>(), 204);
    for (label, n) in ["&lt; 20 words", "20–40 words", "&gt; 40 words"]
        .iter()
        .zip(counts)
    {
        assert!(
            html.contains(&format!("<tr><td>{label}</td><td>{n}</td>")),
            "{label} {n}"
        );
    }
    // The gallery shows the first file: its 2 best and 2 (distinct) worst.
    assert!(html.contains("Best episodes") && html.contains("Worst episodes"));
    let _ = std::fs::remove_dir_all(&out);
}
