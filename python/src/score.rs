//! `cosmo.score`: the standard R2R / REVERIE evaluator, the same three steps
//! as `cosmo score` (load, `score_predictions`, `means_json`), returning the
//! dict `cosmo score --json` prints.

use std::collections::HashSet;
use std::ffi::CString;
use std::path::{Path, PathBuf};

use pyo3::exceptions::{PyTypeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use vln::graph::Connectivity;
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task};
use vln::metrics::score::{score_predictions, ScoreReport};
use vln::preds::{predictions_from_json, read_predictions};

use crate::error::{data_error, Result};

/// How an in-memory prediction list is named in error messages.
const LIST_SOURCE: &str = "<preds list>";
/// Unscorable items listed in the raised error (the CLI prints 50 on stderr).
const SHOWN_ERRORS: usize = 5;

/// Where the predictions come from.
enum Preds {
    File(PathBuf),
    Items(Vec<Value>),
}

impl Preds {
    fn source(&self) -> String {
        match self {
            Preds::File(p) => p.display().to_string(),
            Preds::Items(_) => LIST_SOURCE.to_string(),
        }
    }
}

/// `"r2r"` or `"reverie"`, any case (shared by `score` and `Env`).
pub(crate) fn parse_task(task: &str) -> PyResult<Task> {
    match task.to_ascii_lowercase().as_str() {
        "r2r" => Ok(Task::R2r),
        "reverie" => Ok(Task::Reverie),
        _ => Err(PyValueError::new_err(format!(
            "task must be \"r2r\" or \"reverie\", got {task:?}"
        ))),
    }
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .qualname()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A Python value built from JSON-like parts (dict, list, tuple, str, int,
/// float, bool, None, or anything with numpy's `tolist()`) as JSON.
fn to_json(obj: &Bound<'_, PyAny>, at: &str) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        return Ok(Value::from(obj.extract::<u64>()?));
    }
    if obj.is_instance_of::<PyFloat>() {
        // NaN and infinities have no JSON form; they read as null.
        return Ok(
            serde_json::Number::from_f64(obj.extract::<f64>()?).map_or(Value::Null, Value::Number)
        );
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(Value::String(obj.extract::<String>()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = serde_json::Map::with_capacity(d.len());
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "{at}: dict keys must be str, got {}",
                    type_name(&k)
                ))
            })?;
            let value = to_json(&v, at)?;
            map.insert(key, value);
        }
        return Ok(Value::Object(map));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        return obj
            .try_iter()?
            .map(|v| to_json(&v?, at))
            .collect::<PyResult<Vec<_>>>()
            .map(Value::Array);
    }
    if obj.hasattr("tolist")? {
        return to_json(&obj.call_method0("tolist")?, at);
    }
    Err(PyTypeError::new_err(format!(
        "{at}: cannot read a {} as JSON (expected dict, list, str, int, float, bool or None)",
        type_name(obj)
    )))
}

fn preds_arg(obj: &Bound<'_, PyAny>) -> PyResult<Preds> {
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        return Ok(Preds::File(obj.extract()?));
    }
    if !(obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>()) {
        return Err(PyTypeError::new_err(format!(
            "preds must be a path (str or os.PathLike) or a list of prediction dicts, got {}",
            type_name(obj)
        )));
    }
    let items = obj
        .try_iter()?
        .enumerate()
        .map(|(k, v)| to_json(&v?, &format!("preds[{k}]")))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(Preds::Items(items))
}

/// What one evaluation produced, before it is formatted for Python.
struct Scored {
    report: ScoreReport,
    predictions: usize,
    ground_truth: usize,
}

/// Loads everything and scores; runs without the GIL.
fn evaluate(
    task: Task,
    connectivity: &Path,
    annotations: &Path,
    bboxes: Option<&Path>,
    preds: &Preds,
) -> vln::Result<Scored> {
    let conn = Connectivity::new(connectivity)?;
    let gt = GroundTruth::load(task, annotations)?;
    let preds = match preds {
        Preds::File(p) => read_predictions(p)?,
        Preds::Items(items) => predictions_from_json(Path::new(LIST_SOURCE), items)?,
    };
    let obj2vps = match bboxes {
        Some(b) if task == Task::Reverie => {
            let scans: HashSet<String> = gt.items.values().map(|g| g.scan.clone()).collect();
            Some(Obj2Vps::load(b, Some(&scans))?)
        }
        _ => None,
    };
    let report = score_predictions(&gt, &conn, obj2vps.as_ref(), &preds)?;
    Ok(Scored {
        report,
        predictions: preds.len(),
        ground_truth: gt.items.len(),
    })
}

/// A JSON value as the matching Python object.
pub(crate) fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match n.as_i64() {
            Some(i) => i.into_pyobject(py)?.into_any(),
            None => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| json_to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// Scores predictions with the standard R2R / REVERIE evaluator.
///
/// The same computation as ``cosmo score``: every prediction is validated
/// (known instr_id, starts at the episode start, moves only along graph
/// edges) and scored; the means are over the predicted items.
///
/// Args:
///     task: ``"r2r"`` or ``"reverie"`` (any case).
///     connectivity: folder of ``<scan>_connectivity.json`` files.
///     annotations: the ground-truth file (``R2R_<split>.json``, ``REVERIE_<split>.json``).
///     preds: a prediction file, or a list of prediction dicts, in the official
///         format ``{"instr_id", "trajectory": [[vp, heading, elevation], ...],
///         "predObjId"?}`` or DUET's (``"trajectory": [[vp, ...], ...]``, ``"pred_objid"?``).
///     bboxes: REVERIE only, and required there: the BBox folder or a merged ``BBoxes.json``.
///     per_item: also return the per-item rows.
///
/// Returns:
///     The dict ``cosmo score --json`` prints: rates x100 and metres. R2R keys
///     ``ne oe sr osr spl ndtw sdtw cls tl steps``; REVERIE keys
///     ``sr osr spl rgs rgspl tl steps``. With ``per_item=True``, a pair
///     ``(means, rows)``: one dict per scored item in prediction order,
///     ``{"instr_id", <metric>: value, ...}`` as fractions (as ``--per-item`` writes).
///
/// Raises:
///     ValueError: an unknown task, or REVERIE without ``bboxes``.
///     cosmo.DataError: a malformed file or prediction, or predictions that
///         cannot be scored (the message lists the first few; ``.path`` names
///         the predictions, ``.key`` the first failing instr_id).
///     FileNotFoundError: a missing file or folder.
///
/// Ground-truth items without a prediction raise a ``UserWarning``, as the CLI notes them.
///
/// Example::
///
///     means = cosmo.score("r2r", "connectivity", "R2R_val_unseen.json", "preds.json")
///     means, rows = cosmo.score("r2r", conn, ann, preds, per_item=True)
#[pyfunction]
#[pyo3(signature = (task, connectivity, annotations, preds, bboxes=None, per_item=false))]
fn score<'py>(
    py: Python<'py>,
    task: &str,
    connectivity: PathBuf,
    annotations: PathBuf,
    preds: &Bound<'py, PyAny>,
    bboxes: Option<PathBuf>,
    per_item: bool,
) -> Result<Bound<'py, PyAny>> {
    let task = parse_task(task)?;
    if task == Task::Reverie && bboxes.is_none() {
        return Err(PyValueError::new_err(
            "task \"reverie\" needs bboxes (a BBox directory or BBoxes.json)",
        )
        .into());
    }
    let preds = preds_arg(preds)?;
    let scored =
        py.detach(|| evaluate(task, &connectivity, &annotations, bboxes.as_deref(), &preds))?;
    let report = &scored.report;
    if let Some(first) = report.errors.first() {
        let mut msg = format!(
            "{} of {} predictions in {} could not be scored:",
            report.errors.len(),
            scored.predictions,
            preds.source()
        );
        for e in report.errors.iter().take(SHOWN_ERRORS) {
            msg += &format!("\n  {}: {}", e.instr_id, e.msg);
        }
        if report.errors.len() > SHOWN_ERRORS {
            msg += &format!("\n  ... and {} more", report.errors.len() - SHOWN_ERRORS);
        }
        return Err(data_error(&preds.source(), &first.instr_id, msg).into());
    }
    if report.items.is_empty() {
        // Means over nothing are NaN: refuse rather than return them.
        return Err(data_error(
            &preds.source(),
            "",
            format!("{}: no predictions to score", preds.source()),
        )
        .into());
    }
    if report.unpredicted > 0 {
        let note = format!(
            "{} of {} ground-truth instr_ids have no prediction; means are over the {} predicted items",
            report.unpredicted,
            scored.ground_truth,
            report.items.len()
        );
        // The text is built from numbers only, so it holds no NUL byte.
        let note = CString::new(note).unwrap_or_default();
        PyErr::warn(py, &py.get_type::<PyUserWarning>(), &note, 1)?;
    }
    let means = json_to_py(py, &report.means_json())?;
    if !per_item {
        return Ok(means);
    }
    let rows = report
        .items
        .iter()
        .map(|item| {
            let scores = serde_json::to_value(item.scores).map_err(|e| {
                data_error(
                    &preds.source(),
                    &item.instr_id,
                    format!("cannot convert scores: {e}"),
                )
            })?;
            // instr_id first, then the metrics (the keys `--per-item` writes).
            let row = PyDict::new(py);
            row.set_item("instr_id", &item.instr_id)?;
            for (k, v) in scores.as_object().into_iter().flatten() {
                row.set_item(k, json_to_py(py, v)?)?;
            }
            Ok(row.into_any())
        })
        .collect::<PyResult<Vec<_>>>()?;
    Ok(PyTuple::new(py, [means, PyList::new(py, rows)?.into_any()])?.into_any())
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(score, m)?)?;
    Ok(())
}
