//! Navigation graphs as the simulator holds them: every viewpoint of the
//! file (excluded ones too, so `ix` is the raw JSON index), positions in
//! float32, and per viewpoint the adjacent indices in file order.
//!
//! Upstream keeps one process-wide graph store (a C++ "magic static"), so
//! the many one-agent simulators DUET creates share it; so does this one,
//! keyed by (folder, scan), loading each scan on first use.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use super::error::{SimError, SimResult};
use crate::graph::parse_connectivity;

/// One scan's graph in upstream's representation.
#[derive(Debug)]
pub struct SimScan {
    pub scan: String,
    pub ids: Vec<String>,
    pub included: Vec<bool>,
    /// (`pose[3]`, `pose[7]`, `pose[11]`) read as float32, as upstream's glm::vec3.
    pub pos: Vec<[f32; 3]>,
    /// `j != i` with `unobstructed[i][j]` and `included[j]`, ascending.
    pub adjacent: Vec<Vec<u32>>,
    index: HashMap<String, u32>,
}

impl SimScan {
    /// Parses `<scan>_connectivity.json` text (shape-checked by the same
    /// parser as [`crate::graph::ScanGraph`]); errors name the file.
    pub fn from_json(scan: &str, path: &Path, text: &str) -> crate::Result<Self> {
        let raw = parse_connectivity(path, text)?;
        let n = raw.len();
        let included: Vec<bool> = raw.iter().map(|v| v.included).collect();
        let adjacent = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| j != i && raw[i].unobstructed[j] && included[j])
                    .map(|j| j as u32)
                    .collect()
            })
            .collect();
        let pos = raw
            .iter()
            .map(|v| [v.pose[3] as f32, v.pose[7] as f32, v.pose[11] as f32])
            .collect();
        let ids: Vec<String> = raw.into_iter().map(|v| v.image_id).collect();
        let index = ids
            .iter()
            .enumerate()
            .map(|(i, id)| (id.clone(), i as u32))
            .collect();
        Ok(SimScan {
            scan: scan.to_string(),
            ids,
            included,
            pos,
            adjacent,
            index,
        })
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Upstream's `NavGraph::index`: the raw index of an included viewpoint.
    pub fn index(&self, viewpoint: &str) -> SimResult<u32> {
        match self.index.get(viewpoint) {
            None => Err(SimError::value(format!(
                "MatterSim: Could not find viewpointId: {viewpoint}, is viewpoint id valid?"
            ))),
            Some(&ix) if !self.included[ix as usize] => Err(SimError::value(format!(
                "MatterSim: ViewpointId: {viewpoint}, is excluded from the connectivity graph."
            ))),
            Some(&ix) => Ok(ix),
        }
    }
}

type Store = Mutex<HashMap<(PathBuf, String), Arc<SimScan>>>;

fn store() -> &'static Store {
    static STORE: OnceLock<Store> = OnceLock::new();
    STORE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The graph of `scan` under `dir`, loaded on first use and shared by every
/// simulator of the process. An unknown scan is an IndexError (upstream's
/// `map::at`), naming the scan and the folder.
pub fn load(dir: &Path, scan: &str) -> SimResult<Arc<SimScan>> {
    let key = (dir.to_path_buf(), scan.to_string());
    if let Some(g) = store().lock().unwrap_or_else(|p| p.into_inner()).get(&key) {
        return Ok(g.clone());
    }
    let path = dir.join(format!("{scan}_connectivity.json"));
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            SimError::index(format!(
                "MatterSim: unknown scanId: {scan} (no file {scan}_connectivity.json in {})",
                dir.display()
            ))
        } else {
            SimError::runtime(format!("MatterSim: cannot read {}: {e}", path.display()))
        }
    })?;
    let graph = SimScan::from_json(scan, &path, &text)
        .map_err(|e| SimError::runtime(format!("MatterSim: {e}")))?;
    let mut s = store().lock().unwrap_or_else(|p| p.into_inner());
    Ok(s.entry(key).or_insert_with(|| Arc::new(graph)).clone())
}
