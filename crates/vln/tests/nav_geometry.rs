//! Panorama geometry: view angles, hand-placed neighbours, and candidates on
//! real fixture scans against an independent brute-force computation.

use std::f64::consts::PI;

use nav_common::{check_scan_candidates, fixtures};
use vln::geometry::*;
use vln::graph::{Connectivity, NodeSpec, ScanGraph};

mod nav_common;

#[test]
fn view_angles() {
    assert_eq!(view_heading(0), 0.0);
    assert!((view_heading(13) - PI / 6.0).abs() < 1e-12);
    assert!((view_heading(35) - 11.0 * PI / 6.0).abs() < 1e-12);
    assert!((view_elevation(0) + PI / 6.0).abs() < 1e-12);
    assert_eq!(view_elevation(12), 0.0);
    assert!((view_elevation(24) - PI / 6.0).abs() < 1e-12);
    assert_eq!(view_index_facing(0.0), 12);
    assert_eq!(view_index_facing(PI / 2.0 + 0.1), 15);
    assert_eq!(view_index_facing(2.0 * PI - 0.1), 12);
    let f = relative_angle_feature(PI / 2.0, 0.2, PI / 2.0, 0.2);
    assert_eq!(f, [0.0, 1.0, 0.0, 1.0]);
}

fn star() -> ScanGraph {
    let p = |id: &str, x: f64, y: f64, z: f64| NodeSpec {
        id: id.into(),
        position: [x, y, z],
        height: 1.5,
    };
    let nodes = vec![
        p("o", 0.0, 0.0, 0.0),
        p("east", 2.0, 0.0, 0.0),       // heading 90 deg, level -> view 15
        p("north_up", 0.0, 2.0, 2.0), // heading 0, elevation 45 deg -> view 24 (offset 15) not 12 (45)
        p("sw_down", -1.0, -1.0, -1.0), // heading 225 deg, elevation -35.3 deg -> between views 7 and 8 (210/240), row 0
        p(
            "h50",
            50f64.to_radians().sin(),
            50f64.to_radians().cos(),
            0.0,
        ), // 50 deg: view 14 (60) offset 10 beats 13 (30) offset 20
    ];
    ScanGraph::build("star", nodes, &[(0, 1), (0, 2), (0, 3), (0, 4)]).unwrap()
}

#[test]
fn hand_placed_neighbours() {
    let g = star();
    let c = g.candidates(0);
    assert_eq!(c.len(), 4);
    let by = |id: &str| {
        *c.iter()
            .find(|c| c.viewpoint == g.index_of(id).unwrap())
            .unwrap()
    };
    let e = by("east");
    assert_eq!(e.view_index, 15);
    assert!(
        (e.heading - PI / 2.0).abs() < 1e-12
            && e.elevation.abs() < 1e-12
            && (e.distance - 2.0).abs() < 1e-12
    );
    let n = by("north_up");
    assert_eq!(n.view_index, 24);
    assert!((n.elevation - PI / 4.0).abs() < 1e-12 && n.heading.abs() < 1e-12);
    let s = by("sw_down");
    assert!((s.heading - 1.25 * PI).abs() < 1e-12);
    // 225 deg is 15 deg from both 210 (view 7) and 240 (view 8): equal offsets
    // up to rounding, so either is right; the row must be the lower one.
    assert!(s.view_index == 7 || s.view_index == 8, "{}", s.view_index);
    assert!((s.elevation + (1.0f64 / 2f64.sqrt()).atan()).abs() < 1e-12);
    assert_eq!(by("h50").view_index, 14);
    // The neighbour sees o in the opposite direction.
    assert!((g.candidates(1)[0].heading - 1.5 * PI).abs() < 1e-12);
    assert_eq!(g.candidates(1)[0].view_index, 21);
}

#[test]
fn fixture_candidates_match_brute_force() {
    let conn = Connectivity::new(fixtures().join("connectivity")).unwrap();
    let checked: usize = conn
        .scans()
        .unwrap()
        .iter()
        .map(|s| check_scan_candidates(&conn, s))
        .sum();
    assert!(checked > 500, "{checked}");
}
