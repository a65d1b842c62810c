//! Dataset statistics (graph degree, edge length, path length, instruction
//! length), computed by one function for a synthetic folder and for the real
//! files, through the real connectivity loader.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::error::{Error, Result};
use crate::graph::Connectivity;

/// Mean, minimum and maximum of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub n: usize,
}

impl Summary {
    pub fn of(xs: &[f64]) -> Summary {
        if xs.is_empty() {
            return Summary::default();
        }
        Summary {
            mean: xs.iter().sum::<f64>() / xs.len() as f64,
            min: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            n: xs.len(),
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct PathStats {
    pub paths: usize,
    /// Edges per ground-truth path.
    pub edges: Summary,
    /// Path length in metres (sum of edge lengths).
    pub metres: Summary,
    /// Whitespace-separated words per instruction.
    pub words: Summary,
}

#[derive(Clone, Debug, Default)]
pub struct Stats {
    pub scans: usize,
    pub viewpoints_per_scan: f64,
    pub degree: f64,
    pub edge_m: f64,
    pub r2r: PathStats,
    pub reverie: PathStats,
}

/// Where a dataset's files live (the real copies use a different layout).
#[derive(Clone, Debug)]
pub struct DataPaths {
    pub connectivity: PathBuf,
    pub r2r: PathBuf,
    pub reverie: PathBuf,
}

impl DataPaths {
    /// A folder in the project layout (`cosmo synth` output).
    pub fn folder(dir: &Path) -> Self {
        DataPaths {
            connectivity: dir.join("connectivity"),
            r2r: dir.join("R2R"),
            reverie: dir.join("REVERIE"),
        }
    }
    /// The layout of ../shared/data (connectivity under matterport/).
    pub fn shared(dir: &Path) -> Self {
        DataPaths {
            connectivity: dir.join("matterport").join("connectivity"),
            ..Self::folder(dir)
        }
    }
}

fn read(path: &Path) -> Result<Option<Value>> {
    match std::fs::read_to_string(path) {
        Ok(t) => serde_json::from_str(&t)
            .map(Some)
            .map_err(|e| Error::json(path, e)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// A JSON array of strings, or `None` for anything else.
fn strings(v: &Value) -> Option<Vec<&str>> {
    v.as_array()?.iter().map(Value::as_str).collect()
}

fn path_stats(conn: &Connectivity, files: &[PathBuf]) -> Result<PathStats> {
    let (mut edges, mut metres, mut words) = (vec![], vec![], vec![]);
    for f in files {
        let items = match read(f)? {
            None => continue,
            Some(Value::Array(items)) => items,
            Some(_) => {
                return Err(Error::invalid(
                    f,
                    "top level",
                    "expected an array of annotation items",
                ))
            }
        };
        for (k, it) in items.iter().enumerate() {
            let bad = |key: &str, expected: &str| {
                Error::invalid(f, format!("[{k}].{key}"), format!("expected {expected}"))
            };
            let scan = it["scan"]
                .as_str()
                .ok_or_else(|| bad("scan", "a scan id"))?;
            let path = strings(&it["path"])
                .filter(|p| !p.is_empty())
                .ok_or_else(|| bad("path", "a non-empty list of viewpoint ids"))?;
            let instructions = strings(&it["instructions"])
                .ok_or_else(|| bad("instructions", "a list of instruction texts"))?;
            let g = conn.scan(scan)?;
            let ix: Vec<usize> = path.iter().map(|v| g.require(v)).collect::<Result<_>>()?;
            edges.push((ix.len() - 1) as f64);
            metres.push(ix.windows(2).map(|w| g.distance(w[0], w[1])).sum());
            words.extend(
                instructions
                    .iter()
                    .map(|ins| ins.split_whitespace().count() as f64),
            );
        }
    }
    Ok(PathStats {
        paths: edges.len(),
        edges: Summary::of(&edges),
        metres: Summary::of(&metres),
        words: Summary::of(&words),
    })
}

/// Statistics over all scans and the train / val_seen / val_unseen splits
/// (test files hold only start viewpoints).
pub fn dataset_stats(p: &DataPaths) -> Result<Stats> {
    let conn = Connectivity::new(&p.connectivity)?;
    let scans = conn.scans()?;
    let (mut nodes, mut deg_sum, mut edge_sum, mut n_edges) = (0usize, 0usize, 0.0, 0usize);
    for s in &scans {
        let g = conn.scan(s)?;
        nodes += g.len();
        for i in 0..g.len() {
            deg_sum += g.neighbours(i).len();
            for &(j, w) in g.neighbours(i) {
                if j > i {
                    edge_sum += w;
                    n_edges += 1;
                }
            }
        }
    }
    let splits = ["train", "val_seen", "val_unseen"];
    let r2r: Vec<PathBuf> = splits
        .iter()
        .map(|s| p.r2r.join(format!("R2R_{s}.json")))
        .collect();
    let rev: Vec<PathBuf> = splits
        .iter()
        .map(|s| p.reverie.join(format!("REVERIE_{s}.json")))
        .collect();
    Ok(Stats {
        scans: scans.len(),
        viewpoints_per_scan: nodes as f64 / scans.len().max(1) as f64,
        degree: deg_sum as f64 / nodes.max(1) as f64,
        edge_m: edge_sum / n_edges.max(1) as f64,
        r2r: path_stats(&conn, &r2r)?,
        reverie: path_stats(&conn, &rev)?,
    })
}

/// A markdown table comparing named statistics column by column.
pub fn table(cols: &[(&str, &Stats)]) -> String {
    let mut t = String::from("| statistic |");
    for (name, _) in cols {
        t += &format!(" {name} |");
    }
    t += "\n|---|";
    t += &"---|".repeat(cols.len());
    t.push('\n');
    let rows: Vec<(&str, Box<dyn Fn(&Stats) -> String>)> = vec![
        ("scans", Box::new(|s: &Stats| s.scans.to_string())),
        (
            "viewpoints per scan",
            Box::new(|s: &Stats| format!("{:.1}", s.viewpoints_per_scan)),
        ),
        (
            "average degree",
            Box::new(|s: &Stats| format!("{:.2}", s.degree)),
        ),
        (
            "edge length (m)",
            Box::new(|s: &Stats| format!("{:.2}", s.edge_m)),
        ),
        (
            "R2R paths (train+val)",
            Box::new(|s: &Stats| s.r2r.paths.to_string()),
        ),
        (
            "R2R edges per path (mean, min-max)",
            Box::new(|s: &Stats| range(&s.r2r.edges, 2, 0)),
        ),
        (
            "R2R path length (m)",
            Box::new(|s: &Stats| range(&s.r2r.metres, 2, 1)),
        ),
        (
            "R2R words per instruction",
            Box::new(|s: &Stats| range(&s.r2r.words, 1, 0)),
        ),
        (
            "REVERIE paths (train+val)",
            Box::new(|s: &Stats| s.reverie.paths.to_string()),
        ),
        (
            "REVERIE edges per path",
            Box::new(|s: &Stats| range(&s.reverie.edges, 2, 0)),
        ),
        (
            "REVERIE path length (m)",
            Box::new(|s: &Stats| range(&s.reverie.metres, 2, 1)),
        ),
        (
            "REVERIE words per instruction",
            Box::new(|s: &Stats| range(&s.reverie.words, 1, 0)),
        ),
    ];
    for (name, f) in rows {
        t += &format!("| {name} |");
        for (_, s) in cols {
            t += &format!(" {} |", f(s));
        }
        t.push('\n');
    }
    t
}

fn range(s: &Summary, mean_dp: usize, dp: usize) -> String {
    format!("{:.*} ({:.*}-{:.*})", mean_dp, s.mean, dp, s.min, dp, s.max)
}
