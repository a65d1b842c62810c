//! Ground truth for scoring, read from R2R (`R2R_<split>[_enc].json`) or
//! REVERIE (`REVERIE_<split>.json`) annotation files: per instr_id, the scan,
//! the reference path and (REVERIE) the target object id.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;

use crate::{Error, Result};

/// Which benchmark a file or score belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    R2r,
    Reverie,
}

/// The reference episode of one instruction.
#[derive(Debug, Clone)]
pub struct GtItem {
    pub scan: String,
    pub path: Vec<String>,
    /// REVERIE target object id (as a string, as ids are compared textually);
    /// `None` on test splits.
    pub obj_id: Option<String>,
}

/// Ground truth of one annotation file, keyed by instr_id.
#[derive(Debug)]
pub struct GroundTruth {
    pub task: Task,
    pub file: PathBuf,
    pub items: HashMap<String, GtItem>,
}

#[derive(Deserialize)]
struct RawItem {
    #[serde(default)]
    id: Option<Value>,
    #[serde(default)]
    path_id: Option<Value>,
    scan: String,
    path: Vec<String>,
    #[serde(default, rename = "objId")]
    obj_id: Option<Value>,
    #[serde(default)]
    instructions: Option<Vec<Value>>,
    #[serde(default)]
    instr_encodings: Option<Vec<Value>>,
}

/// A JSON scalar id as text (`12` and `"12"` are the same id).
pub(crate) fn id_text(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

impl GroundTruth {
    /// Reads an annotation file of `task`.
    pub fn load(task: Task, file: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
        Self::from_json(task, file, &text)
    }

    /// Parses annotation text; `file` names the source in errors.
    pub fn from_json(task: Task, file: &Path, text: &str) -> Result<Self> {
        let raw: Vec<RawItem> = crate::error::parse_json(file, text)?;
        let mut items = HashMap::new();
        for (k, it) in raw.iter().enumerate() {
            // R2R ids are "<path_id>_<j>", REVERIE ids "<id>_<j>" with id = "<path_id>_<objId>".
            let (base_key, base) = match task {
                Task::R2r => ("path_id", it.path_id.as_ref()),
                Task::Reverie => ("id", it.id.as_ref()),
            };
            let base = base.and_then(id_text).ok_or_else(|| {
                Error::invalid(
                    file,
                    format!("item #{k} field {base_key}"),
                    format!("expected a string or number id ({task:?} annotation file)"),
                )
            })?;
            if it.path.is_empty() {
                return Err(Error::invalid(
                    file,
                    format!("{base} field path"),
                    "expected at least one viewpoint",
                ));
            }
            // Test splits carry no target; scoring such an item is an error then.
            let obj_id = match task {
                Task::Reverie => it.obj_id.as_ref().and_then(id_text),
                Task::R2r => None,
            };
            let n_instr = it
                .instructions
                .as_ref()
                .or(it.instr_encodings.as_ref())
                .map(Vec::len)
                .ok_or_else(|| {
                    Error::invalid(
                        file,
                        format!("{base} field instructions"),
                        "expected a list of instructions",
                    )
                })?;
            let gt = GtItem {
                scan: it.scan.clone(),
                path: it.path.clone(),
                obj_id,
            };
            for j in 0..n_instr {
                let instr_id = format!("{base}_{j}");
                if items.insert(instr_id.clone(), gt.clone()).is_some() {
                    return Err(Error::invalid(file, instr_id, "duplicate instr_id"));
                }
            }
        }
        Ok(GroundTruth {
            task,
            file: file.to_path_buf(),
            items,
        })
    }
}
