//! Scoring a prediction set against ground truth: validates every item
//! (known instr_id, known scan and viewpoints, starts at the episode start,
//! moves only along graph edges) and computes per-item metrics. Invalid
//! items are reported, never scored silently.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;

use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;

use super::bbox::Obj2Vps;
use super::ground_truth::{GroundTruth, Task};
use super::{r2r_item, reverie_item, R2rMeans, R2rScores, ReverieMeans, ReverieScores};
use crate::graph::{Connectivity, ScanGraph};
use crate::preds::{write_atomic, Prediction};
use crate::{Error, Result};

/// Why one prediction could not be scored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ItemError {
    pub instr_id: String,
    pub msg: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ItemScores {
    R2r(R2rScores),
    Reverie(ReverieScores),
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScoredItem {
    pub instr_id: String,
    #[serde(flatten)]
    pub scores: ItemScores,
}

#[derive(Debug)]
pub struct ScoreReport {
    pub task: Task,
    /// Scored items in prediction-file order.
    pub items: Vec<ScoredItem>,
    pub errors: Vec<ItemError>,
    /// Ground-truth instr_ids that have no prediction.
    pub unpredicted: usize,
}

impl ScoreReport {
    /// Means over the scored items (rates x100), keys as the CLI contract.
    pub fn means_json(&self) -> Value {
        match self.task {
            Task::R2r => {
                let v: Vec<R2rScores> = self
                    .items
                    .iter()
                    .filter_map(|i| match i.scores {
                        ItemScores::R2r(s) => Some(s),
                        _ => None,
                    })
                    .collect();
                serde_json::to_value(R2rMeans::of(&v)).unwrap()
            }
            Task::Reverie => {
                let v: Vec<ReverieScores> = self
                    .items
                    .iter()
                    .filter_map(|i| match i.scores {
                        ItemScores::Reverie(s) => Some(s),
                        _ => None,
                    })
                    .collect();
                serde_json::to_value(ReverieMeans::of(&v)).unwrap()
            }
        }
    }

    /// Writes one JSON row per scored item (fractions), atomically.
    pub fn write_per_item(&self, file: &Path) -> Result<()> {
        let mut out = Vec::new();
        for item in &self.items {
            serde_json::to_writer(&mut out, item).map_err(|e| Error::json(file, e))?;
            out.push(b'\n');
        }
        write_atomic(file, &out)
    }
}

/// Scores `preds` against `gt`; `obj2vps` is required for REVERIE.
pub fn score_predictions(
    gt: &GroundTruth,
    conn: &Connectivity,
    obj2vps: Option<&Obj2Vps>,
    preds: &[Prediction],
) -> Result<ScoreReport> {
    if gt.task == Task::Reverie && obj2vps.is_none() {
        return Err(Error::invalid(
            &gt.file,
            "bboxes",
            "REVERIE scoring needs BBox annotations (goal viewpoints of each object)",
        ));
    }
    // Load each needed scan once, in parallel; a missing scan fails its items only.
    let mut scans: Vec<&str> = preds
        .iter()
        .filter_map(|p| gt.items.get(&p.instr_id))
        .map(|g| g.scan.as_str())
        .collect();
    scans.sort();
    scans.dedup();
    let graphs: HashMap<&str, std::result::Result<Arc<ScanGraph>, String>> = scans
        .par_iter()
        .map(|&s| (s, conn.scan(s).map_err(|e| e.to_string())))
        .collect();

    let mut seen = HashSet::with_capacity(preds.len());
    let mut items = Vec::with_capacity(preds.len());
    let mut errors = Vec::new();
    for p in preds {
        let first = seen.insert(p.instr_id.as_str());
        let res = if first {
            score_one(gt, &graphs, obj2vps, p)
        } else {
            Err("duplicate prediction for this instr_id".to_string())
        };
        match res {
            Ok(scores) => items.push(ScoredItem {
                instr_id: p.instr_id.clone(),
                scores,
            }),
            Err(msg) => errors.push(ItemError {
                instr_id: p.instr_id.clone(),
                msg,
            }),
        }
    }
    let unpredicted = gt
        .items
        .keys()
        .filter(|k| !seen.contains(k.as_str()))
        .count();
    Ok(ScoreReport {
        task: gt.task,
        items,
        errors,
        unpredicted,
    })
}

fn score_one(
    gt: &GroundTruth,
    graphs: &HashMap<&str, std::result::Result<Arc<ScanGraph>, String>>,
    obj2vps: Option<&Obj2Vps>,
    p: &Prediction,
) -> std::result::Result<ItemScores, String> {
    let item = gt
        .items
        .get(&p.instr_id)
        .ok_or_else(|| format!("unknown instr_id (not in {})", gt.file.display()))?;
    let g = match graphs.get(item.scan.as_str()) {
        Some(Ok(g)) => g,
        Some(Err(e)) => return Err(format!("scan {}: {e}", item.scan)),
        None => unreachable!("every ground-truth scan was looked up"),
    };
    let vps = p.viewpoints();
    if vps.is_empty() {
        return Err("empty trajectory".into());
    }
    let mut traj = Vec::with_capacity(vps.len());
    for (k, vp) in vps.iter().enumerate() {
        let ix = g
            .index_of(vp)
            .ok_or_else(|| format!("unknown viewpoint {vp} (move {k}) in scan {}", item.scan))?;
        if let Some(&prev) = traj.last() {
            if !g.is_edge(prev, ix) {
                return Err(format!(
                    "moves from {} to {vp}, which are not connected in scan {}",
                    g.id(prev),
                    item.scan
                ));
            }
        }
        traj.push(ix);
    }
    if vps[0] != item.path[0] {
        return Err(format!(
            "trajectory starts at {} but the episode starts at {}",
            vps[0], item.path[0]
        ));
    }
    let mut reference = Vec::with_capacity(item.path.len());
    for vp in &item.path {
        reference.push(
            g.index_of(vp).ok_or_else(|| {
                format!("ground-truth viewpoint {vp} is not in scan {}", item.scan)
            })?,
        );
    }
    // A reference through disconnected viewpoints has an infinite length:
    // SPL, nDTW and CLS would be NaN or 0 for no fault of the prediction.
    if let Some(w) = reference
        .windows(2)
        .find(|w| !g.distance(w[0], w[1]).is_finite())
    {
        return Err(format!(
            "ground-truth path goes from {} to {}, which are not connected in scan {} ({})",
            g.id(w[0]),
            g.id(w[1]),
            item.scan,
            gt.file.display()
        ));
    }
    Ok(match gt.task {
        Task::R2r => {
            if reference.len() < 2 {
                return Err("ground truth holds only the start viewpoint (a test split?)".into());
            }
            ItemScores::R2r(r2r_item(g, &traj, &reference))
        }
        Task::Reverie => {
            let obj = item
                .obj_id
                .as_deref()
                .ok_or("ground truth has no target objId (a test split?)")?;
            let goals = obj2vps
                .expect("checked above")
                .goals(&item.scan, obj)
                .ok_or_else(|| {
                    format!(
                        "object {obj} of scan {} has no goal viewpoints in the BBox annotations",
                        item.scan
                    )
                })?;
            let goals = super::bbox::goal_indices(g, obj, goals)?;
            let hit = p.pred_obj_id.as_deref() == Some(obj);
            ItemScores::Reverie(reverie_item(g, &traj, &reference, &goals, hit))
        }
    })
}
