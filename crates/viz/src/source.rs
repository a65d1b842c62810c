//! The files behind the pictures: a connectivity directory, one annotation
//! file (R2R or REVERIE, told apart by its fields), BBox annotations for
//! REVERIE goals, and prediction files in either format.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde_json::Value;
use vln::graph::Connectivity;
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::preds::Prediction;

use crate::episode::{build_episode, BuiltEpisode, Episode, Target};
use crate::{Error, Result};

/// Annotations and graphs, loaded once, for drawing many episodes.
pub struct Sources {
    pub conn: Connectivity,
    pub gt: GroundTruth,
    /// Instruction text by instr_id (absent for files that hold only encodings).
    pub instructions: HashMap<String, String>,
    pub obj2vps: Option<Obj2Vps>,
}

/// Which benchmark an annotation file belongs to: REVERIE items carry `objId`.
fn detect_task(file: &Path, items: &[Value]) -> Result<Task> {
    let first = items.first().ok_or_else(|| {
        Error::invalid(
            file.display().to_string(),
            "items",
            "expected a non-empty list of episodes",
        )
    })?;
    Ok(if first.get("objId").is_some() {
        Task::Reverie
    } else {
        Task::R2r
    })
}

/// instr_id -> instruction text, from the dataset reader's episodes.
fn instructions_of(task: Task, file: &Path, text: &str) -> Result<HashMap<String, String>> {
    let mut out = HashMap::new();
    for e in vln::annotations::parse_episodes(task, file, text)? {
        for (j, s) in e.instructions.iter().enumerate() {
            out.insert(format!("{}_{j}", e.base_id), s.trim().to_string());
        }
    }
    Ok(out)
}

impl Sources {
    /// Loads everything; `bboxes` (a BBox directory or merged BBoxes.json) is
    /// required for REVERIE annotation files.
    pub fn load(connectivity: &Path, annotations: &Path, bboxes: Option<&Path>) -> Result<Self> {
        let conn = Connectivity::new(connectivity)?;
        let text = std::fs::read_to_string(annotations).map_err(|e| Error::io(annotations, e))?;
        let items: Vec<Value> = serde_json::from_str(&text).map_err(|e| {
            Error::invalid(
                annotations.display().to_string(),
                "top level",
                format!("expected a JSON list of episodes: {e}"),
            )
        })?;
        let task = detect_task(annotations, &items)?;
        let gt = GroundTruth::from_json(task, annotations, &text)?;
        let instructions = instructions_of(task, annotations, &text)?;
        let obj2vps = match (task, bboxes) {
            (Task::Reverie, None) => {
                return Err(Error::invalid(
                    annotations.display().to_string(),
                    "objId",
                    "this is a REVERIE file: pass --bboxes (BBox directory or BBoxes.json) to find the target's goal viewpoints",
                ))
            }
            (Task::Reverie, Some(b)) => {
                let scans: HashSet<String> = gt.items.values().map(|i| i.scan.clone()).collect();
                Some(Obj2Vps::load(b, Some(&scans))?)
            }
            (Task::R2r, _) => None,
        };
        Ok(Sources {
            conn,
            gt,
            instructions,
            obj2vps,
        })
    }

    pub fn task(&self) -> Task {
        self.gt.task
    }

    pub fn annotation_file(&self) -> &PathBuf {
        &self.gt.file
    }

    /// Builds the scene and scores of one predicted episode.
    pub fn episode(&self, pred: &Prediction) -> Result<BuiltEpisode> {
        let id = pred.instr_id.as_str();
        let item = self.gt.items.get(id).ok_or_else(|| {
            Error::invalid(
                self.gt.file.display().to_string(),
                id,
                "no episode with this instr_id in the annotation file",
            )
        })?;
        let graph = self.conn.scan(&item.scan)?;
        let goals;
        let target = match (&item.obj_id, &self.obj2vps) {
            (Some(obj), Some(o2v)) => {
                goals = o2v.goals(&item.scan, obj).ok_or_else(|| {
                    Error::invalid(
                        "BBox annotations",
                        id,
                        format!(
                            "object {obj} of scan {} is visible from no viewpoint",
                            item.scan
                        ),
                    )
                })?;
                Some(Target { obj_id: obj, goals })
            }
            _ => None,
        };
        let instruction = self
            .instructions
            .get(id)
            .map(String::as_str)
            .unwrap_or("(no instruction text in the annotation file)");
        build_episode(&Episode {
            graph: &graph,
            instr_id: id,
            truth: &item.path,
            prediction: pred,
            instruction,
            target,
        })
    }
}

/// The prediction for `instr_id` in a prediction file.
pub fn find_prediction<'a>(
    file: &Path,
    preds: &'a [Prediction],
    instr_id: &str,
) -> Result<&'a Prediction> {
    preds
        .iter()
        .find(|p| p.instr_id == instr_id)
        .ok_or_else(|| {
            Error::invalid(
                file.display().to_string(),
                instr_id,
                format!(
                    "no prediction with this instr_id ({} predictions in the file)",
                    preds.len()
                ),
            )
        })
}
