//! Shared helpers of the nav_* tests: fixture paths and an independent
//! graph oracle computed from the raw connectivity JSON.
#![allow(dead_code)]

use std::path::PathBuf;

use serde_json::Value;

pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

/// COSMO_DATA; a relative path is taken from the workspace root (where CI
/// runs cargo), since tests run inside the crate directory.
pub fn real_data() -> Option<PathBuf> {
    let p = PathBuf::from(std::env::var_os("COSMO_DATA")?);
    Some(if p.is_relative() {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(p)
    } else {
        p
    })
}

/// Independent oracle: Floyd-Warshall on the raw JSON (included viewpoints only).
pub fn floyd(file: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>, Vec<Vec<bool>>) {
    let raw: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    let keep: Vec<usize> = (0..raw.len())
        .filter(|&i| raw[i]["included"].as_bool().unwrap())
        .collect();
    let pos = |i: usize| {
        let p = raw[i]["pose"].as_array().unwrap();
        [
            p[3].as_f64().unwrap(),
            p[7].as_f64().unwrap(),
            p[11].as_f64().unwrap(),
        ]
    };
    let n = keep.len();
    let mut d = vec![vec![f64::INFINITY; n]; n];
    let mut adj = vec![vec![false; n]; n];
    for (a, &i) in keep.iter().enumerate() {
        d[a][a] = 0.0;
        for (b, &j) in keep.iter().enumerate() {
            if a != b && raw[i]["unobstructed"][j].as_bool().unwrap() {
                let (p, q) = (pos(i), pos(j));
                d[a][b] =
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                adj[a][b] = true;
            }
        }
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                if d[i][k] + d[k][j] < d[i][j] {
                    d[i][j] = d[i][k] + d[k][j];
                }
            }
        }
    }
    let ids = keep
        .iter()
        .map(|&i| raw[i]["image_id"].as_str().unwrap().to_string())
        .collect();
    (ids, d, adj)
}

/// Independent rule in degrees: visible iff |wrapped heading offset| <= 40,
/// offset = hypot(heading offset, elevation offset), smallest wins, first on ties.
pub fn brute_view(dx: f64, dy: f64, dz: f64) -> (usize, f64) {
    let head = dx.atan2(dy).to_degrees();
    let elev = dz.atan2((dx * dx + dy * dy).sqrt()).to_degrees();
    let mut best = (usize::MAX, f64::INFINITY);
    for ix in 0..36 {
        let vh = (ix % 12) as f64 * 30.0;
        let ve = (ix / 12) as f64 * 30.0 - 30.0;
        let mut dh = (head - vh) % 360.0;
        if dh > 180.0 {
            dh -= 360.0;
        }
        if dh <= -180.0 {
            dh += 360.0;
        }
        if dh.abs() > 40.0 + 1e-9 {
            continue;
        }
        let off = (dh * dh + (elev - ve) * (elev - ve)).sqrt();
        if off < best.1 - 1e-9 {
            best = (ix, off);
        }
    }
    best
}

/// Asserts that candidate `c` of viewpoint `i` follows the DESIGN §3 rule as
/// computed by [`brute_view`] (a differing view must be a numerical near-tie).
pub fn check_candidate(g: &vln::graph::ScanGraph, i: usize, c: &vln::geometry::Candidate) {
    let (p, q) = (g.position(i), g.position(c.viewpoint));
    let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
    let (ix, off) = brute_view(dx, dy, dz);
    if ix != c.view_index {
        let vh = (c.view_index % 12) as f64 * 30.0;
        let ve = (c.view_index / 12) as f64 * 30.0 - 30.0;
        let mut dh = (dx.atan2(dy).to_degrees() - vh).rem_euclid(360.0);
        if dh > 180.0 {
            dh -= 360.0;
        }
        let e = dz.atan2((dx * dx + dy * dy).sqrt()).to_degrees() - ve;
        let off2 = (dh * dh + e * e).sqrt();
        assert!(
            (off - off2).abs() < 1e-6,
            "{} {} -> {}: view {} vs brute {ix}",
            g.scan(),
            g.id(i),
            g.id(c.viewpoint),
            c.view_index
        );
    }
    let dist = (dx * dx + dy * dy + dz * dz).sqrt();
    assert!((c.distance - dist).abs() < 1e-12);
    assert!((0.0..2.0 * std::f64::consts::PI).contains(&c.heading));
    assert!((c.elevation - dz.atan2(dx.hypot(dy))).abs() < 1e-12);
}

/// Included viewpoint ids and their neighbour id lists, read from the raw JSON.
pub fn raw_neighbours(file: &std::path::Path) -> Vec<(String, Vec<String>)> {
    let raw: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    let inc = |i: usize| raw[i]["included"].as_bool().unwrap();
    (0..raw.len())
        .filter(|&i| inc(i))
        .map(|i| {
            let nb = (0..raw.len())
                .filter(|&j| j != i && inc(j) && raw[i]["unobstructed"][j].as_bool().unwrap())
                .map(|j| raw[j]["image_id"].as_str().unwrap().to_string())
                .collect();
            (raw[i]["image_id"].as_str().unwrap().to_string(), nb)
        })
        .collect()
}

/// Checks every included viewpoint's candidates of `scan`: each raw-JSON
/// neighbour exactly once, each view by the brute-force rule. Returns the
/// number of candidates checked.
pub fn check_scan_candidates(conn: &vln::graph::Connectivity, scan: &str) -> usize {
    let g = conn.scan(scan).unwrap();
    let raw = raw_neighbours(&conn.file_of(scan));
    assert_eq!(raw.len(), g.len());
    let mut checked = 0;
    for (id, nbs) in raw {
        let i = g.index_of(&id).unwrap();
        let mut got: Vec<&str> = g.candidates(i).iter().map(|c| g.id(c.viewpoint)).collect();
        got.sort();
        let mut want: Vec<&str> = nbs.iter().map(String::as_str).collect();
        want.sort();
        assert_eq!(got, want, "{scan} {id}");
        for c in g.candidates(i) {
            check_candidate(&g, i, c);
            checked += 1;
        }
    }
    checked
}
