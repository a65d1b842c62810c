//! The map puts things where they belong: path vertices at hand-computed
//! projections, one colour per path, the picture's size, and the same
//! geometry in the PNG's pixels as in the SVG.

use resvg::usvg::roxmltree;
use vln_viz::style::{PREDICTED, TRUTH};
use vln_viz::{layout, render_svg, EpisodeScene, MapNode};

fn node(id: &str, x: f64, y: f64, floor_z: f64) -> MapNode {
    MapNode {
        id: id.into(),
        x,
        y,
        floor_z,
    }
}

/// A 4 m x 3 m loop on one floor: truth goes a-b-c, the agent a-b-d-b.
fn square() -> EpisodeScene {
    EpisodeScene {
        title: "test · square".into(),
        nodes: vec![
            node("a", 0.0, 0.0, 0.0),
            node("b", 4.0, 0.0, 0.0),
            node("c", 4.0, 3.0, 0.0),
            node("d", 0.0, 3.0, 0.0),
        ],
        edges: vec![(0, 1), (1, 2), (2, 3), (3, 0), (1, 3)],
        truth: vec![0, 1, 2],
        predicted: vec![0, 1, 3, 1],
        goals: vec![],
        goal_label: String::new(),
        success: Some(false),
        outcome_note: "stopped 3.0 m from the goal".into(),
        metrics: vec![("NE".into(), "3.00 m".into())],
        instruction: "Walk to the corner and stop.".into(),
    }
}

fn parse_points(s: &str) -> Vec<(f64, f64)> {
    s.split_whitespace()
        .map(|p| {
            let (x, y) = p.split_once(',').unwrap();
            (x.parse().unwrap(), y.parse().unwrap())
        })
        .collect()
}

fn polylines(doc: &roxmltree::Document, class: &str) -> Vec<(String, Vec<(f64, f64)>)> {
    doc.descendants()
        .filter(|n| n.has_tag_name("polyline") && n.attribute("class") == Some(class))
        .map(|n| {
            (
                n.attribute("stroke").unwrap().to_string(),
                parse_points(n.attribute("points").unwrap()),
            )
        })
        .collect()
}

#[test]
fn path_vertices_sit_at_hand_computed_positions() {
    let scene = square();
    let svg = render_svg(&scene).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();

    // By hand: the window is the paths' box [0,4]x[0,3] padded by 2.5 m,
    // i.e. [-2.5,6.5]x[-2.5,5.5] (9 m x 8 m; the 14 m minimum would reach
    // beyond the house's own box [-1,5]x[-1,4], so it stays at the padding).
    // Drawing area: x 32, width 1200-2*24-16 = 1136; y 118+26+8 = 152, height
    // at most 760. Scale = min(1136/9, 760/8) = 95 px/m; the 855 px wide
    // window is centred: left = 32 + (1136-855)/2 = 172.5.
    // So (x, y) -> (172.5 + (x+2.5)*95, 152 + (5.5-y)*95).
    let a = (410.0, 674.5);
    let b = (790.0, 674.5);
    let c = (790.0, 389.5);
    let d = (410.0, 389.5);
    let pred = polylines(&doc, "path-pred");
    assert_eq!(pred.len(), 1);
    assert_eq!(pred[0].1, vec![a, b, d, b]);
    let truth = polylines(&doc, "path-truth");
    assert_eq!(truth.len(), 1);
    assert_eq!(truth[0].1, vec![a, b, c]);

    // The layout's projection agrees with the hand computation.
    let lay = layout(&scene).unwrap();
    assert_eq!(lay.panels.len(), 1);
    assert_eq!(lay.panels[0].proj.scale, 95.0);
    assert_eq!(lay.position(&scene, 2), Some(c));

    // Graph nodes are drawn at the same positions.
    let circles: Vec<(String, f64, f64)> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("node"))
        .map(|n| {
            (
                n.attribute("data-vp").unwrap().to_string(),
                n.attribute("cx").unwrap().parse().unwrap(),
                n.attribute("cy").unwrap().parse().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        circles,
        vec![
            ("a".into(), a.0, a.1),
            ("b".into(), b.0, b.1),
            ("c".into(), c.0, c.1),
            ("d".into(), d.0, d.1)
        ]
    );
}

#[test]
fn one_colour_per_path_and_labels_per_visit() {
    let svg = render_svg(&square()).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    for (stroke, _) in polylines(&doc, "path-pred") {
        assert_eq!(stroke, PREDICTED);
    }
    for (stroke, _) in polylines(&doc, "path-truth") {
        assert_eq!(stroke, TRUTH);
    }
    assert_ne!(PREDICTED, TRUTH);
    // Every direction arrow is in the agent's colour; one per segment here
    // (all segments are longer than the 30 px minimum).
    let arrows: Vec<_> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("arrow") && n.parent().unwrap().has_tag_name("g"))
        .collect();
    assert_eq!(arrows.len(), 3);
    assert!(arrows
        .iter()
        .all(|n| n.attribute("fill") == Some(PREDICTED)));
    // b is visited at steps 1 and 3 (the last, so the stop); d at step 2.
    let steps: Vec<&str> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("step"))
        .map(|n| n.text().unwrap())
        .collect();
    assert_eq!(steps, vec!["1,3 stop", "2"]);
    // One goal star on the map (the truth's end) plus the legend's.
    assert_eq!(
        doc.descendants()
            .filter(|n| n.attribute("class") == Some("goal"))
            .count(),
        2
    );
    let outcome = doc
        .descendants()
        .find(|n| n.attribute("class") == Some("outcome"))
        .unwrap();
    assert_eq!(outcome.attribute("fill"), Some(vln_viz::style::FAILURE));
}

#[test]
fn png_has_the_layout_size_and_the_paths_where_the_svg_says() {
    let scene = square();
    let lay = layout(&scene).unwrap();
    let svg = render_svg(&scene).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let root = doc.root_element();
    assert_eq!(
        root.attribute("width").unwrap().parse::<f64>().unwrap(),
        lay.width
    );
    assert_eq!(
        root.attribute("height").unwrap().parse::<f64>().unwrap(),
        lay.height
    );

    let png = vln_viz::encode_map(&scene, vln_viz::Format::Png).unwrap();
    let pix = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
    assert_eq!(
        (pix.width(), pix.height()),
        (1200, lay.height.ceil() as u32)
    );

    let rgb = |x: f64, y: f64| {
        let p = pix.pixel(x as u32, y as u32).unwrap();
        (p.red(), p.green(), p.blue())
    };
    let hex = |h: &str| {
        let v = u32::from_str_radix(&h[1..], 16).unwrap();
        (
            ((v >> 16) & 255) as u8,
            ((v >> 8) & 255) as u8,
            (v & 255) as u8,
        )
    };
    let close = |a: (u8, u8, u8), b: (u8, u8, u8)| {
        (a.0 as i32 - b.0 as i32).abs()
            + (a.1 as i32 - b.1 as i32).abs()
            + (a.2 as i32 - b.2 as i32).abs()
            < 40
    };
    // A quarter of the way along the agent's b->d diagonal (away from the
    // arrow and the labels): the agent's blue.
    let (b, d) = ((790.0, 674.5), (410.0, 389.5));
    let q = (b.0 + (d.0 - b.0) * 0.25, b.1 + (d.1 - b.1) * 0.25);
    assert!(close(rgb(q.0, q.1), hex(PREDICTED)), "{:?}", rgb(q.0, q.1));
    // On the truth's b->c leg, 6 px beside the agent-free line: translucent
    // orange over the panel, far from white and from blue.
    let t = rgb(790.0 + 4.0, 530.0);
    assert!(t.0 > 200 && t.2 < 190 && t.1 < t.0, "{t:?}");
    // Inside the panel, far from every element: the panel background.
    assert!(
        close(rgb(1100.0, 250.0), hex(vln_viz::style::PANEL_BG)),
        "{:?}",
        rgb(1100.0, 250.0)
    );
}

#[test]
fn floors_get_their_own_panels_and_stairs_are_named() {
    // Ground floor a-b, upstairs c-d 3.2 m higher; the agent climbs b->c.
    let mut scene = square();
    scene.nodes = vec![
        node("a", 0.0, 0.0, 0.0),
        node("b", 4.0, 0.0, 0.0),
        node("c", 4.0, 3.0, 3.2),
        node("d", 0.0, 3.0, 3.2),
    ];
    // Enough nodes per level to count as floors (3 or more each).
    scene.nodes.push(node("e", 2.0, 1.0, 0.0));
    scene.nodes.push(node("f", 2.0, 2.0, 3.2));
    scene.edges = vec![(0, 1), (1, 2), (2, 3), (0, 4), (3, 5)];
    scene.truth = vec![0, 1, 2, 3];
    scene.predicted = vec![0, 1, 2];
    let lay = layout(&scene).unwrap();
    assert_eq!(lay.floors.count(), 2);
    assert_eq!(
        lay.panels.iter().map(|p| p.floor).collect::<Vec<_>>(),
        vec![0, 1]
    );
    // Same window and scale in both panels, side by side.
    assert_eq!(lay.panels[0].proj.scale, lay.panels[1].proj.scale);
    assert_eq!(lay.panels[0].rect.y, lay.panels[1].rect.y);
    assert!(lay.panels[1].rect.x > lay.panels[0].rect.x + lay.panels[0].rect.w);

    let svg = render_svg(&scene).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let pred = polylines(&doc, "path-pred");
    // One run per floor: a-b downstairs, c alone upstairs.
    let pos = |i: usize| lay.position(&scene, i).unwrap();
    let want = [vec![pos(0), pos(1)], vec![pos(2)]];
    assert_eq!(pred.len(), want.len());
    for (run, want) in pred.iter().zip(&want) {
        assert_eq!(run.1.len(), want.len());
        for (p, q) in run.1.iter().zip(want) {
            // The SVG holds coordinates to 0.01 px.
            assert!(
                (p.0 - q.0).abs() <= 0.005 && (p.1 - q.1).abs() <= 0.005,
                "{p:?} vs {q:?}"
            );
        }
    }
    // The b-c stair edge crosses floors and is not drawn in either panel.
    assert_eq!(
        doc.descendants()
            .filter(|n| n.attribute("class") == Some("edge"))
            .count(),
        4
    );
    let changes: Vec<&str> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("floor-change"))
        .map(|n| n.text().unwrap())
        .collect();
    assert_eq!(
        changes,
        vec!["agent & truth ↑ level 2", "agent & truth from level 1"]
    );
}

#[test]
fn bad_scenes_and_paths_are_refused_with_a_reason() {
    let mut scene = square();
    scene.predicted.push(9);
    let err = render_svg(&scene).unwrap_err().to_string();
    assert!(
        err.contains("test · square") && err.contains("predicted path") && err.contains("node 9"),
        "{err}"
    );

    let err = vln_viz::save_map(&square(), "/tmp/x.jpg".as_ref())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/tmp/x.jpg") && err.contains(".png or .svg"),
        "{err}"
    );
}

#[test]
fn text_is_escaped_and_instruction_wrapped() {
    let mut scene = square();
    scene.instruction = "Go <left> & stop ".repeat(40);
    let lay = layout(&scene).unwrap();
    assert!(lay.instruction_lines.len() >= 4);
    let svg = render_svg(&scene).unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("well-formed despite <, >, &");
    let texts: String = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text())
        .collect::<Vec<_>>()
        .join(" ");
    assert!(texts.contains("Go <left> & stop"));
    // The picture grows to hold every line.
    assert!(lay.height > layout(&square()).unwrap().height + 3.0 * 22.0);
}
