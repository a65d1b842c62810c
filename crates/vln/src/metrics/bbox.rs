//! Goal viewpoints of REVERIE objects (obj2vps) from BBox annotations: a
//! directory of `<scan>_<vp>.json` files (`{vp: {objId: {visible_pos, ..}}}`)
//! or DUET's merged `BBoxes.json` (`{"<scan>_<vp>": {objId: {..}}}`).

use std::collections::{HashMap, HashSet};
use std::path::Path;

use serde::Deserialize;
use serde_json::Value;

use crate::graph::ScanGraph;
use crate::{Error, Result};

#[derive(Deserialize)]
struct RawObject {
    #[serde(default)]
    visible_pos: Vec<Value>,
}

/// Map from (scan, object id) to the viewpoints where the object is visible.
#[derive(Debug, Default)]
pub struct Obj2Vps {
    map: HashMap<(String, String), Vec<String>>,
}

impl Obj2Vps {
    /// Loads BBox annotations for `scans` (all scans if `None`) from a BBox
    /// directory or a merged `BBoxes.json`.
    pub fn load(path: &Path, scans: Option<&HashSet<String>>) -> Result<Self> {
        let mut out = Obj2Vps::default();
        let wanted = |scan: &str| scans.is_none_or(|s| s.contains(scan));
        if path.is_dir() {
            let rd = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?;
            let mut files = Vec::new();
            for entry in rd {
                let entry = entry.map_err(|e| Error::io(path, e))?;
                let name = entry.file_name().to_string_lossy().into_owned();
                if let Some(stem) = name.strip_suffix(".json") {
                    if let Some((scan, _vp)) = stem.split_once('_') {
                        if wanted(scan) {
                            files.push((scan.to_string(), entry.path()));
                        }
                    }
                }
            }
            files.sort();
            for (scan, file) in files {
                let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
                let raw: HashMap<String, HashMap<String, RawObject>> =
                    crate::error::parse_json(&file, &text)?;
                for (vp, objs) in raw {
                    out.add(&scan, &vp, objs);
                }
            }
        } else {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            let raw: HashMap<String, HashMap<String, RawObject>> =
                crate::error::parse_json(path, &text)?;
            for (key, objs) in raw {
                // Quoted: the key may be empty, and then an unquoted one
                // would leave the error naming nothing.
                let (scan, vp) = key
                    .split_once('_')
                    .filter(|(s, v)| !s.is_empty() && !v.is_empty())
                    .ok_or_else(|| {
                        Error::invalid(
                            path,
                            format!("key {key:?}"),
                            "expected a \"<scan>_<viewpoint>\" key",
                        )
                    })?;
                if wanted(scan) {
                    out.add(scan, vp, objs);
                }
            }
        }
        for vps in out.map.values_mut() {
            vps.sort();
            vps.dedup();
        }
        Ok(out)
    }

    fn add(&mut self, scan: &str, vp: &str, objs: HashMap<String, RawObject>) {
        for (obj, o) in objs {
            if !o.visible_pos.is_empty() {
                self.map
                    .entry((scan.to_string(), obj))
                    .or_default()
                    .push(vp.to_string());
            }
        }
    }

    /// Viewpoints (sorted) from which object `obj` of `scan` is visible.
    pub fn goals(&self, scan: &str, obj: &str) -> Option<&[String]> {
        self.map
            .get(&(scan.to_string(), obj.to_string()))
            .map(Vec::as_slice)
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

/// Graph indices of object `obj`'s goal viewpoints `goals`. A goal that the
/// scan's graph lacks is an error naming it, never dropped (the episode
/// would score SR 0 with no word why).
pub fn goal_indices(
    g: &ScanGraph,
    obj: &str,
    goals: &[String],
) -> std::result::Result<Vec<usize>, String> {
    goals
        .iter()
        .map(|v| {
            g.index_of(v).ok_or_else(|| {
                format!(
                    "goal viewpoint {v} of object {obj} (BBox annotations) is not in scan {}",
                    g.scan()
                )
            })
        })
        .collect()
}
