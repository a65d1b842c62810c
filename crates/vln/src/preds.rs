//! Prediction files. Two formats are read: the official one
//! (`{"instr_id", "trajectory": [[vp, heading, elevation], ..], "predObjId"?}`)
//! and DUET's (`{"instr_id", "trajectory": [[vp, ..], ..] per action,
//! "pred_objid"?}`); the official one is written, atomically.

use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use crate::metrics::ground_truth::id_text;
use crate::{Error, Result};

/// One recorded position; heading/elevation are absent in DUET's format.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajPoint {
    pub viewpoint: String,
    pub heading: Option<f64>,
    pub elevation: Option<f64>,
}

/// One agent's prediction for one instruction.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    pub instr_id: String,
    pub trajectory: Vec<TrajPoint>,
    /// REVERIE: the predicted object id, as text.
    pub pred_obj_id: Option<String>,
}

impl Prediction {
    /// Viewpoints visited in order, consecutive repeats (turns) collapsed.
    pub fn viewpoints(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::with_capacity(self.trajectory.len());
        for p in &self.trajectory {
            if out.last() != Some(&p.viewpoint.as_str()) {
                out.push(&p.viewpoint);
            }
        }
        out
    }
}

fn bad(file: &Path, key: String, msg: &str) -> Error {
    Error::invalid(file, key, msg)
}

fn parse_step(file: &Path, id: &str, k: usize, v: &Value, out: &mut Vec<TrajPoint>) -> Result<()> {
    let key = || format!("{id} trajectory[{k}]");
    let arr = v.as_array().ok_or_else(|| {
        bad(
            file,
            key(),
            "expected an array ([vp, heading, elevation] or [vp, ..])",
        )
    })?;
    match arr.as_slice() {
        [Value::String(vp), h, e] if h.is_number() && e.is_number() => {
            out.push(TrajPoint {
                viewpoint: vp.clone(),
                heading: h.as_f64(),
                elevation: e.as_f64(),
            });
        }
        list if list.iter().all(Value::is_string) => {
            out.extend(list.iter().map(|s| TrajPoint {
                viewpoint: s.as_str().unwrap().to_string(),
                heading: None,
                elevation: None,
            }));
        }
        _ => {
            return Err(bad(
                file,
                key(),
                "expected [viewpoint, heading, elevation] or a list of viewpoint ids",
            ))
        }
    }
    Ok(())
}

/// Parses prediction text in either format; `file` names it in errors.
pub fn parse_predictions(file: &Path, text: &str) -> Result<Vec<Prediction>> {
    let raw: Vec<Value> = crate::error::parse_json(file, text)?;
    predictions_from_json(file, &raw)
}

/// Reads already-parsed prediction items (either format), e.g. a list built
/// in memory; `file` names their source in errors.
pub fn predictions_from_json(file: &Path, raw: &[Value]) -> Result<Vec<Prediction>> {
    let mut out = Vec::with_capacity(raw.len());
    for (k, item) in raw.iter().enumerate() {
        let obj = item
            .as_object()
            .ok_or_else(|| bad(file, format!("item #{k}"), "expected an object"))?;
        let instr_id = obj.get("instr_id").and_then(id_text).ok_or_else(|| {
            bad(
                file,
                format!("item #{k} field instr_id"),
                "expected a string id",
            )
        })?;
        let steps = obj
            .get("trajectory")
            .and_then(Value::as_array)
            .ok_or_else(|| {
                bad(
                    file,
                    format!("{instr_id} field trajectory"),
                    "expected an array",
                )
            })?;
        let mut trajectory = Vec::with_capacity(steps.len());
        for (s, v) in steps.iter().enumerate() {
            parse_step(file, &instr_id, s, v, &mut trajectory)?;
        }
        let pred_obj_id = match obj.get("predObjId").or_else(|| obj.get("pred_objid")) {
            None | Some(Value::Null) => None,
            Some(v) => Some(id_text(v).ok_or_else(|| {
                bad(
                    file,
                    format!("{instr_id} field predObjId"),
                    "expected an object id",
                )
            })?),
        };
        out.push(Prediction {
            instr_id,
            trajectory,
            pred_obj_id,
        });
    }
    Ok(out)
}

/// Reads a prediction file in either format.
pub fn read_predictions(file: &Path) -> Result<Vec<Prediction>> {
    let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
    parse_predictions(file, &text)
}

#[derive(Serialize)]
struct Official<'a> {
    instr_id: &'a str,
    trajectory: Vec<(&'a str, f64, f64)>,
    #[serde(rename = "predObjId", skip_serializing_if = "Option::is_none")]
    pred_obj_id: Option<Value>,
}

/// An object id as the official format writes it: a number where the id is
/// a number's own decimal text (`"12"` -> `12`), else the text unchanged
/// (`"007"`, `"+5"`, `"chair_3"`): ids are compared textually, so `"007"`
/// must never come back as `7`.
pub fn official_obj_id(id: &str) -> Value {
    match id.parse::<i64>() {
        Ok(n) if n.to_string() == id => Value::from(n),
        _ => Value::from(id),
    }
}

fn official(p: &Prediction) -> Official<'_> {
    Official {
        instr_id: &p.instr_id,
        trajectory: p
            .trajectory
            .iter()
            .map(|t| {
                (
                    t.viewpoint.as_str(),
                    t.heading.unwrap_or(0.0),
                    t.elevation.unwrap_or(0.0),
                )
            })
            .collect(),
        pred_obj_id: p.pred_obj_id.as_deref().map(official_obj_id),
    }
}

/// One prediction as a row of the official submission format, the row
/// [`write_official`] writes (for callers that hand JSON on, e.g. Python).
pub fn official_json(p: &Prediction) -> serde_json::Result<Value> {
    serde_json::to_value(official(p))
}

/// Writes predictions in the official submission format (missing headings
/// and elevations are written as 0). Numeric object ids stay numbers.
pub fn write_official(file: &Path, preds: &[Prediction]) -> Result<()> {
    let rows: Vec<Official> = preds.iter().map(official).collect();
    let bytes = serde_json::to_vec(&rows).map_err(|e| Error::json(file, e))?;
    write_atomic(file, &bytes)
}

pub use crate::atomic::write_atomic;

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn in_memory_items_read_like_the_file() {
        let items = json!([
            {"instr_id": "7_0", "trajectory": [["a", 0.5, 0.0], ["b", 1.0, -0.1]], "predObjId": 12},
            {"instr_id": 8, "trajectory": [["a"], ["a", "c"]]}
        ]);
        let list = items.as_array().unwrap();
        let from_list = predictions_from_json(Path::new("<list>"), list).unwrap();
        let from_text = parse_predictions(Path::new("p.json"), &items.to_string()).unwrap();
        assert_eq!(from_list, from_text);
        assert_eq!(from_list[0].pred_obj_id.as_deref(), Some("12"));
        assert_eq!(from_list[0].trajectory[1].heading, Some(1.0));
        assert_eq!(from_list[1].instr_id, "8");
        assert_eq!(from_list[1].viewpoints(), vec!["a", "c"]);
    }

    #[test]
    fn in_memory_errors_name_the_source_and_item() {
        let list = vec![json!({"instr_id": "1_0", "trajectory": [[3, 0.0, 0.0]]})];
        let e = predictions_from_json(Path::new("<list>"), &list).unwrap_err();
        assert_eq!(
            e.to_string(),
            "<list>: 1_0 trajectory[0]: expected [viewpoint, heading, elevation] or a list of viewpoint ids"
        );
    }
}
