//! Graph loading, validation and shortest paths, against hand-computed
//! graphs and an independent Floyd-Warshall on the raw fixture JSON.

use nav_common::{fixtures, floyd};
use serde_json::Value;
use vln::graph::{Connectivity, NodeSpec, ScanGraph};
use vln::Error;

mod nav_common;

fn node(id: &str, x: f64, y: f64) -> NodeSpec {
    NodeSpec {
        id: id.into(),
        position: [x, y, 0.0],
        height: 1.5,
    }
}

/// A 3-4-5 right triangle plus a tail: a(0,0) b(3,0) c(3,4) d(3,6); edges a-b, b-c, a-c, c-d.
fn triangle() -> ScanGraph {
    let nodes = vec![
        node("a", 0.0, 0.0),
        node("b", 3.0, 0.0),
        node("c", 3.0, 4.0),
        node("d", 3.0, 6.0),
        node("e", 9.0, 9.0),
    ];
    ScanGraph::build("tri", nodes, &[(0, 1), (1, 2), (0, 2), (2, 3)]).unwrap()
}

#[test]
fn hand_computed_distances_and_paths() {
    let g = triangle();
    let ix = |s| g.index_of(s).unwrap();
    assert_eq!(g.distance(ix("a"), ix("b")), 3.0);
    assert_eq!(g.distance(ix("a"), ix("c")), 5.0); // direct edge beats 3 + 4
    assert_eq!(g.distance(ix("b"), ix("d")), 6.0);
    assert_eq!(g.distance(ix("a"), ix("d")), 7.0);
    assert_eq!(
        g.path(ix("a"), ix("d")).unwrap(),
        vec![ix("a"), ix("c"), ix("d")]
    );
    assert_eq!(
        g.path(ix("d"), ix("b")).unwrap(),
        vec![ix("d"), ix("c"), ix("b")]
    );
    assert_eq!(g.path(ix("b"), ix("b")).unwrap(), vec![ix("b")]);
    // e is isolated.
    assert!(g.distance(ix("a"), ix("e")).is_infinite());
    assert!(g.path(ix("a"), ix("e")).is_none());
    assert!(g.is_edge(ix("c"), ix("d")) && !g.is_edge(ix("a"), ix("d")));
    assert_eq!(g.neighbours(ix("c")).len(), 3);
    assert!(g.index_of("zz").is_none());
    assert!(g.require("zz").unwrap_err().to_string().contains("zz"));
}

fn vp(id: &str, pose_x: f64, included: bool, unob: &[bool]) -> Value {
    let mut pose = vec![0.0; 16];
    pose[3] = pose_x;
    pose[15] = 1.0;
    serde_json::json!({"image_id": id, "pose": pose, "included": included, "visible": unob, "unobstructed": unob, "height": 1.5})
}

#[test]
fn json_excludes_non_included_viewpoints() {
    let text = serde_json::to_string(&vec![
        vp("v0", 0.0, true, &[false, true, true]),
        vp("v1", 1.0, false, &[true, false, true]),
        vp("v2", 3.0, true, &[true, true, false]),
    ])
    .unwrap();
    let g = ScanGraph::from_json("s", "s_connectivity.json".as_ref(), &text).unwrap();
    assert_eq!(g.len(), 2);
    assert!(g.index_of("v1").is_none());
    assert_eq!(g.distance(0, 1), 3.0);
}

fn invalid_msg(text: &str) -> String {
    match ScanGraph::from_json("s", "dir/s_connectivity.json".as_ref(), text) {
        Err(e @ Error::Invalid { .. }) => e.to_string(),
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn validation_names_file_viewpoint_and_field() {
    let asym = serde_json::to_string(&vec![
        vp("v0", 0.0, true, &[false, true]),
        vp("v1", 1.0, true, &[false, false]),
    ])
    .unwrap();
    let m = invalid_msg(&asym);
    assert!(
        m.contains("dir/s_connectivity.json") && m.contains("v0") && m.contains("unobstructed"),
        "{m}"
    );

    let mut bad_pose = vp("v0", 0.0, true, &[false]);
    bad_pose["pose"] = serde_json::json!([1.0, 2.0]);
    let m = invalid_msg(&serde_json::to_string(&vec![bad_pose]).unwrap());
    assert!(
        m.contains("v0") && m.contains("pose") && m.contains("16"),
        "{m}"
    );

    let short = serde_json::to_string(&vec![
        vp("v0", 0.0, true, &[false]),
        vp("v1", 1.0, true, &[false]),
    ])
    .unwrap();
    let m = invalid_msg(&short);
    assert!(
        m.contains("unobstructed") && m.contains("expected 2"),
        "{m}"
    );

    let e = ScanGraph::from_json("s", "x.json".as_ref(), "{\"not\": 1}").unwrap_err();
    assert!(matches!(e, Error::Json { .. }) && e.to_string().contains("x.json"));
}

#[test]
fn missing_scan_is_a_clear_error() {
    let conn = Connectivity::new(fixtures().join("connectivity")).unwrap();
    let e = conn.scan("noSuchScan").unwrap_err();
    assert!(
        matches!(e, Error::NotFound { .. }) && e.to_string().contains("noSuchScan"),
        "{e}"
    );
    assert!(Connectivity::new(fixtures().join("no_such_dir")).is_err());
}

#[test]
fn fixture_scans_match_floyd_warshall_and_paths_are_shortest_walks() {
    let conn = Connectivity::new(fixtures().join("connectivity")).unwrap();
    let scans = conn.scans().unwrap();
    assert_eq!(scans.len(), 4);
    for scan in scans {
        let g = conn.scan(&scan).unwrap();
        let (ids, d, adj) = floyd(&conn.file_of(&scan));
        assert_eq!(g.len(), ids.len());
        for (a, ida) in ids.iter().enumerate() {
            let i = g.index_of(ida).unwrap();
            for (b, idb) in ids.iter().enumerate() {
                let j = g.index_of(idb).unwrap();
                assert_eq!(g.is_edge(i, j), adj[a][b]);
                let (got, want) = (g.distance(i, j), d[a][b]);
                assert!(
                    got == want || (got - want).abs() < 1e-9,
                    "{scan} {ida} {idb}: {got} vs {want}"
                );
                if let Some(p) = g.path(i, j) {
                    assert_eq!((p[0], *p.last().unwrap()), (i, j));
                    let len: f64 = p
                        .windows(2)
                        .map(|w| {
                            assert!(g.is_edge(w[0], w[1]));
                            g.euclidean(w[0], w[1])
                        })
                        .sum();
                    assert!((len - want).abs() < 1e-9);
                } else {
                    assert!(want.is_infinite());
                }
            }
        }
    }
}
