//! Every R2R val_unseen episode of the real data, drawn for the shortest-path
//! agent: each must be a success whose drawn path is the agent's, and that is
//! the ground truth's except where the annotated path is not a shortest one
//! (8 val_unseen paths, 3 instructions each: see the data README).

use std::path::PathBuf;

use resvg::usvg::roxmltree;
use vln::preds::read_predictions;
use vln_viz::{layout, render_svg, ReportOptions, Run, Sources};

fn data() -> PathBuf {
    PathBuf::from(std::env::var("COSMO_DATA").expect("COSMO_DATA names the shared data folder"))
}

fn sources() -> Sources {
    let d = data();
    Sources::load(
        &d.join("matterport/connectivity"),
        &d.join("R2R/R2R_val_unseen.json"),
        None,
    )
    .unwrap()
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn all_val_unseen_shortest_paths_draw_as_their_ground_truth() {
    let src = sources();
    let preds = read_predictions(&data().join("R2R/val_unseen_shortest_agent.json")).unwrap();
    assert_eq!(preds.len(), 2349);
    let mut multi_floor = 0;
    let mut detours = 0;
    for p in &preds {
        let ep = src.episode(p).unwrap();
        assert_eq!(ep.scene.success, Some(true), "{}", p.instr_id);
        detours += usize::from(ep.scene.predicted != ep.scene.truth);
        let lay = layout(&ep.scene).unwrap();
        multi_floor += usize::from(lay.panels.len() > 1);
        let svg = render_svg(&ep.scene).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        // The drawn runs, concatenated, are the path's vertices in order, each
        // inside its panel.
        let drawn: Vec<&str> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("path-pred"))
            .map(|n| n.attribute("points").unwrap())
            .collect();
        let count: usize = drawn.iter().map(|s| s.split_whitespace().count()).sum();
        assert_eq!(count, ep.scene.predicted.len(), "{}", p.instr_id);
        for &i in ep.scene.predicted.iter().chain(&ep.scene.truth) {
            let (x, y) = lay.position(&ep.scene, i).unwrap();
            let r = lay.panel_of(i).unwrap().rect;
            assert!(
                x > r.x && x < r.x + r.w && y > r.y && y < r.y + r.h,
                "{} vertex outside its panel",
                p.instr_id
            );
        }
    }
    assert_eq!(detours, 24);
    // val_unseen has stairs episodes (122 paths rise more than 2 m).
    assert!(multi_floor > 100, "{multi_floor}");
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn report_on_val_unseen_scores_the_shortest_agent_perfectly() {
    let src = sources();
    let file = data().join("R2R/val_unseen_shortest_agent.json");
    let runs = vec![Run {
        name: "shortest".into(),
        preds: read_predictions(&file).unwrap(),
        file,
    }];
    let out = std::env::temp_dir().join(format!("vln-viz-real-report-{}", std::process::id()));
    let s = vln_viz::write_report(
        &src,
        &runs,
        &out,
        &ReportOptions {
            gallery: 3,
            title: "val_unseen".into(),
        },
    )
    .unwrap();
    assert_eq!(s.scored, vec![2349]);
    assert_eq!(s.maps.len(), 6);
    let html = std::fs::read_to_string(&s.index).unwrap();
    assert!(html
        .contains(">shortest</td><td>2349</td><td>0</td><td>0</td><td>100.00</td><td>100.00</td>"));
    let _ = std::fs::remove_dir_all(&out);
}
