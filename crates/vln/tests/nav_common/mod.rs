//! Shared helpers of the nav_* tests: fixture paths and an independent
//! graph oracle computed from the raw connectivity JSON.
#![allow(dead_code)]

use std::path::PathBuf;

use serde_json::Value;

pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

pub fn real_data() -> Option<PathBuf> {
    std::env::var_os("COSMO_DATA").map(PathBuf::from)
}

/// Independent oracle: Floyd-Warshall on the raw JSON (included viewpoints only).
pub fn floyd(file: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>, Vec<Vec<bool>>) {
    let raw: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    let keep: Vec<usize> = (0..raw.len()).filter(|&i| raw[i]["included"].as_bool().unwrap()).collect();
    let pos = |i: usize| {
        let p = raw[i]["pose"].as_array().unwrap();
        [p[3].as_f64().unwrap(), p[7].as_f64().unwrap(), p[11].as_f64().unwrap()]
    };
    let n = keep.len();
    let mut d = vec![vec![f64::INFINITY; n]; n];
    let mut adj = vec![vec![false; n]; n];
    for (a, &i) in keep.iter().enumerate() {
        d[a][a] = 0.0;
        for (b, &j) in keep.iter().enumerate() {
            if a != b && raw[i]["unobstructed"][j].as_bool().unwrap() {
                let (p, q) = (pos(i), pos(j));
                d[a][b] = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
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
    let ids = keep.iter().map(|&i| raw[i]["image_id"].as_str().unwrap().to_string()).collect();
    (ids, d, adj)
}

