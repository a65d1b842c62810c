//! The MatterSim drop-in's core against upstream's published behaviour:
//! the worked example of ../shared/MATTERSIM.md to the last bit, a port of
//! upstream's motion tests (src/test/main.cpp) with agents that really
//! move, the pose rules and the error texts.

mod nav_common;

use std::f64::consts::PI;
use std::path::PathBuf;

use nav_common::{fixtures, real_data};
use vln::mattersim::{set_pose, SimErrorKind, Simulator};

fn real_connectivity() -> PathBuf {
    real_data()
        .expect("COSMO_DATA")
        .join("matterport/connectivity")
}

fn sim(dir: impl Into<PathBuf>, discretized: bool) -> Simulator {
    let mut s = Simulator::new();
    s.set_nav_graph_path(dir.into());
    s.set_rendering_enabled(false);
    s.set_discretized_viewing_angles(discretized);
    s
}

const FIX_SCAN: &str = "8194nk5LbLH";
const FIX_VP: &str = "c9e8dc09263e4d0da77d16de0ecddd39";

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn worked_example_matches_upstream_bit_for_bit() {
    let mut s = sim(real_connectivity(), false);
    s.set_camera_resolution(640, 480);
    s.set_camera_vfov(60f64.to_radians());
    s.initialize().unwrap();
    s.new_episode(
        &["2t7WUuJeko7"],
        &["1e6b606b44df4a6086c0f97e826d4d15"],
        &[0.0],
        &[0.0],
    )
    .unwrap();
    let st = &s.states()[0];
    let here = &st.navigable[0];
    assert_eq!(
        (here.ix, here.x as f64, here.y as f64, here.z as f64),
        (
            5,
            3.597759962081909,
            -0.8373559713363647,
            1.6888400316238403
        )
    );
    let ids: Vec<&str> = st.navigable[1..]
        .iter()
        .map(|v| v.viewpoint_id.as_str())
        .collect();
    assert_eq!(
        ids,
        [
            "1e3a672fa1d24d668866455162e5b58a",
            "c2e11b94c07a4d6c85cc60286f586a02"
        ]
    );
    let a = &st.navigable[1];
    assert_eq!(a.ix, 14);
    assert_eq!(
        (a.x as f64, a.y as f64, a.z as f64),
        (4.036190032958984, 1.1155099868774414, 1.6589200496673584)
    );
    assert_eq!(a.rel_heading, 0.22084417939186096);
    assert_eq!(a.rel_elevation, -0.014947844872256984);
    assert_eq!(a.rel_distance, 2.001699447631836);
    let b = &st.navigable[2];
    assert_eq!(b.ix, 35);
    assert_eq!(b.rel_heading, -0.3728056252002716);
    assert_eq!(b.rel_elevation, -0.008469402657867383);
    assert_eq!(b.rel_distance, 1.8006309270858765);
}

const DH: [f64; 10] = [
    -20.0, -360.0, 371.0, 89.0, 90.0, -90.0, -180.0, -180.0, -180.0, 0.0,
];
const DE: [f64; 10] = [0.0, -36.0, -30.0, -10.0, 0.0, 90.0, 5.0, -10.0, -40.0, 0.0];

/// Upstream's motion test: two agents, ten actions; the state at step t
/// is checked before action t, whose index is t % len(navigable) (so the
/// agents move here, which upstream's own test never achieves).
fn motion(discretized: bool, heading: [f64; 10], elevation: [f64; 10], view: [u32; 10]) {
    let mut s = sim(real_connectivity(), discretized);
    s.set_camera_resolution(200, 100);
    s.set_camera_vfov(45f64.to_radians());
    s.set_batch_size(2);
    let (lo, hi) = if discretized {
        (-10.0, 10.0)
    } else {
        (-40.0, 50.0)
    };
    assert!(s.set_elevation_limits(f64::to_radians(lo), f64::to_radians(hi)));
    s.initialize().unwrap();
    let (h0, e0) = (10f64.to_radians(), 10f64.to_radians());
    s.new_episode(
        &["2t7WUuJeko7", "17DRP5sb8fy"],
        &[
            "cc34e9176bfe47ebb23c58c165203134",
            "5b9b2794954e4694a45fc424a8643081",
        ],
        &[h0, h0],
        &[e0, e0],
    )
    .unwrap();
    let mut moved = [false; 2];
    for t in 0..10 {
        let mut idx = Vec::new();
        for (k, st) in s.states().iter().enumerate() {
            assert_eq!(st.step as usize, t);
            assert!(
                (st.heading.to_degrees() - heading[t]).abs() < 1e-9,
                "t {t} agent {k}: heading {}",
                st.heading.to_degrees()
            );
            assert!(
                (st.elevation.to_degrees() - elevation[t]).abs() < 1e-9,
                "t {t} agent {k}: elevation {}",
                st.elevation.to_degrees()
            );
            assert_eq!(st.view_index, view[t], "t {t} agent {k}");
            let i = t % st.navigable.len();
            moved[k] |= i != 0;
            idx.push((i, st.navigable[i].viewpoint_id.clone()));
        }
        let indices: Vec<i64> = idx.iter().map(|x| x.0 as i64).collect();
        let dh = DH[t].to_radians();
        let de = DE[t].to_radians();
        s.make_action(&indices, &[dh, dh], &[de, de]).unwrap();
        for (k, st) in s.states().iter().enumerate() {
            assert_eq!(
                st.location.viewpoint_id, idx[k].1,
                "t {t} agent {k} moved to the chosen location"
            );
            assert_eq!(st.navigable[0], st.location);
        }
    }
    assert_eq!(
        moved,
        [true, true],
        "both agents left their start at least once"
    );
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn continuous_motion_follows_upstreams_table() {
    motion(
        false,
        [
            10.0, 350.0, 350.0, 1.0, 90.0, 180.0, 90.0, 270.0, 90.0, 270.0,
        ],
        [
            10.0, 10.0, -26.0, -40.0, -40.0, -40.0, 50.0, 50.0, 40.0, 0.0,
        ],
        [0; 10],
    );
}

#[test]
#[ignore = "needs COSMO_DATA (real data)"]
fn discrete_motion_follows_upstreams_table() {
    motion(
        true,
        [
            0.0, 330.0, 300.0, 330.0, 0.0, 30.0, 0.0, 330.0, 300.0, 270.0,
        ],
        [0.0, 0.0, -30.0, -30.0, -30.0, -30.0, 0.0, 30.0, 0.0, -30.0],
        [12, 23, 10, 11, 0, 1, 12, 35, 22, 9],
    );
}

#[test]
fn discretized_pose_snaps_heading_and_elevation() {
    let step = PI / 6.0;
    let p = set_pose(-0.01, -0.3, true, (-0.1, 0.1), 0);
    assert_eq!((p.heading, p.elevation, p.view_index), (0.0, -step, 0));
    // 5.75 turns of 30 degrees rounds up to 6 (lround), row 1.
    let p = set_pose(5.5 * step, 0.2, true, (-0.1, 0.1), 0);
    assert_eq!(
        (p.heading, p.elevation, p.view_index),
        (6.0 * step, 0.0, 18)
    );
    // Just under a full turn snaps to 12 steps, which is heading 0.
    let p = set_pose(2.0 * PI - 0.01, 0.3, true, (-0.1, 0.1), 0);
    assert_eq!((p.heading, p.elevation, p.view_index), (0.0, step, 24));
}

#[test]
fn continuous_pose_wraps_heading_and_clamps_elevation() {
    let p = set_pose(-PI / 2.0, 1.2, false, (-0.5, 0.7), 7);
    assert!((p.heading - 1.5 * PI).abs() < 1e-15);
    assert_eq!((p.elevation, p.view_index), (0.7, 7));
    let p = set_pose(5.0 * PI, -1.2, false, (-0.5, 0.7), 7);
    assert!((p.heading - PI).abs() < 1e-12);
    assert_eq!(p.elevation, -0.5);
}

#[test]
fn elevation_limits_apply_only_inside_the_open_range() {
    let mut s = Simulator::new();
    assert!(!s.set_elevation_limits(0.1, 0.5));
    assert!(!s.set_elevation_limits(-0.1, PI / 2.0));
    assert_eq!(
        (s.config().min_elevation, s.config().max_elevation),
        (-0.94, 0.94)
    );
    assert!(s.set_elevation_limits(-0.2, 0.3));
    assert_eq!(
        (s.config().min_elevation, s.config().max_elevation),
        (-0.2, 0.3)
    );
}

#[test]
fn settings_read_at_initialize_ignore_later_calls() {
    let mut s = sim(fixtures().join("connectivity"), false);
    s.initialize().unwrap();
    s.set_batch_size(4);
    s.set_discretized_viewing_angles(true);
    s.set_nav_graph_path("/nowhere");
    assert_eq!(s.config().batch_size, 1);
    assert!(!s.config().discretized);
    assert_eq!(s.config().nav_graph_path, fixtures().join("connectivity"));
    // Camera settings apply at any time.
    s.set_camera_resolution(10, 20);
    assert_eq!((s.config().width, s.config().height), (10, 20));
}

#[test]
fn errors_have_upstreams_types_and_texts() {
    let mut s = Simulator::new();
    let e = s.initialize().unwrap_err();
    assert_eq!(e.kind, SimErrorKind::Runtime);
    assert!(e.msg.contains("setRenderingEnabled(False)"), "{e}");

    let mut s = sim("/no/such/dir", false);
    let e = s.initialize().unwrap_err();
    assert_eq!(
        (e.kind, e.msg.as_str()),
        (
            SimErrorKind::Value,
            "MatterSim: Could not open list of scans at: /no/such/dir/scans.txt, is path valid?"
        )
    );

    let mut s = sim(fixtures().join("connectivity"), false);
    let e = s.make_action(&[0], &[0.0], &[0.0]).unwrap_err();
    assert_eq!(
        (e.kind, e.msg.as_str()),
        (
            SimErrorKind::Runtime,
            "MatterSim: newEpisode must be called before makeAction"
        )
    );
    s.initialize().unwrap();
    let e = s.make_action(&[0], &[0.0], &[0.0]).unwrap_err();
    assert_eq!(
        (e.kind, e.msg.as_str()),
        (
            SimErrorKind::Value,
            "MatterSim: Invalid action index: 0 in environment 0 of 1"
        )
    );

    let e = s
        .new_episode(&[FIX_SCAN], &["nope"], &[0.0], &[0.0])
        .unwrap_err();
    assert_eq!(
        (e.kind, e.msg.as_str()),
        (
            SimErrorKind::Value,
            "MatterSim: Could not find viewpointId: nope, is viewpoint id valid?"
        )
    );
    let e = s
        .new_episode(&["noscan"], &[FIX_VP], &[0.0], &[0.0])
        .unwrap_err();
    assert_eq!(e.kind, SimErrorKind::Index);
    assert!(
        e.msg.contains("noscan") && e.msg.contains("connectivity"),
        "{e}"
    );
    let e = s.new_episode(&[], &[], &[], &[]).unwrap_err();
    assert_eq!(e.kind, SimErrorKind::Index);

    s.new_episode(&[FIX_SCAN], &[FIX_VP], &[0.0], &[0.0])
        .unwrap();
    let n = s.states()[0].navigable.len();
    let e = s.make_action(&[n as i64], &[0.0], &[0.0]).unwrap_err();
    assert_eq!(
        e.msg,
        format!("MatterSim: Invalid action index: {n} in environment 0 of 1")
    );
    let e = s.make_action(&[-1], &[0.0], &[0.0]).unwrap_err();
    assert_eq!(
        e.msg,
        "MatterSim: Invalid action index: -1 in environment 0 of 1"
    );
    assert_eq!(s.states()[0].step, 0, "a refused action changes nothing");
}

/// A three-viewpoint scan in a line along +y, the middle one excluded and
/// the outer two unobstructed to each other.
fn line_scan(dir: &std::path::Path) {
    let pose = |y: f64| {
        let mut p = vec![0.0; 16];
        p[7] = y;
        p[11] = 1.5;
        p
    };
    let vp = |id: &str, y: f64, included: bool, u: [bool; 3]| serde_json::json!({"image_id": id, "pose": pose(y), "included": included, "unobstructed": u});
    let scan = serde_json::json!([
        vp("a", 0.0, true, [false, true, true]),
        vp("b", 1.0, false, [true, false, true]),
        vp("c", 2.0, true, [true, true, false]),
    ]);
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("line_connectivity.json"), scan.to_string()).unwrap();
}

#[test]
fn excluded_viewpoints_are_refused_and_others_keep_their_raw_index() {
    let dir = std::env::temp_dir().join(format!("vln-mattersim-{}", std::process::id()));
    line_scan(&dir);
    let mut s = sim(&dir, true);
    let e = s
        .new_episode(&["line"], &["b"], &[0.0], &[0.0])
        .unwrap_err();
    assert_eq!(
        (e.kind, e.msg.as_str()),
        (
            SimErrorKind::Value,
            "MatterSim: ViewpointId: b, is excluded from the connectivity graph."
        )
    );
    s.new_episode(&["line"], &["a"], &[0.0], &[0.0]).unwrap();
    let nav = &s.states()[0].navigable;
    // b is unobstructed but excluded: not navigable; c keeps raw index 2.
    assert_eq!(
        nav.iter()
            .map(|v| (v.viewpoint_id.as_str(), v.ix))
            .collect::<Vec<_>>(),
        [("a", 0), ("c", 2)]
    );
    // Straight ahead; float32 cos(pi/2) leaves upstream's -6e-17 heading.
    assert!(nav[1].rel_heading.abs() < 1e-16);
    assert_eq!((nav[1].rel_elevation, nav[1].rel_distance), (0.0, 2.0));
    // Facing away, c is outside the field of view; unrestricted it is not.
    s.make_action(&[0], &[1.0], &[0.0]).unwrap();
    for _ in 0..5 {
        s.make_action(&[0], &[1.0], &[0.0]).unwrap();
    }
    assert_eq!(s.states()[0].heading, 6.0 * (2.0 * PI / 12.0));
    assert_eq!(s.states()[0].navigable.len(), 1);
    let mut u = sim(&dir, true);
    u.set_restricted_navigation(false);
    u.new_episode(&["line"], &["a"], &[PI], &[0.0]).unwrap();
    assert_eq!(u.states()[0].navigable.len(), 2);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn random_episodes_start_on_included_viewpoints_reproducibly() {
    let run = |seed| {
        let mut s = sim(fixtures().join("connectivity"), false);
        s.set_seed(seed);
        s.set_batch_size(8);
        s.new_random_episode(&[FIX_SCAN; 8]).unwrap();
        s.states()
            .iter()
            .map(|st| (st.location.viewpoint_id.clone(), st.heading))
            .collect::<Vec<_>>()
    };
    let a = run(3);
    assert_eq!(a, run(3));
    assert_ne!(a, run(4));
    for (_, h) in &a {
        assert!((0.0..2.0 * PI).contains(h));
    }
}
