//! `cosmo.Env`: the batched navigation environment of `vln::env` (DESIGN
//! §3) over a list of episodes, numpy in and out.
//!
//! An Env holds every episode of its annotation files (one per instruction,
//! expanded by `vln::annotations::instr_items`, as cosmo's trainer does) and
//! runs one batch of them at a time: `reset` starts a batch, `step` applies
//! one action per agent, `predictions` gathers the trajectories of every
//! episode run, in the official submission format. An action is `-1` or
//! `None` (stop) or the index of a node of the agent's topological map: the
//! agent travels there along the map's shortest path, every viewpoint on
//! the way recorded. Stepping a batch releases the GIL.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyFileExistsError, PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyList};

use vln::annotations::{instr_items, load_episodes, Obj2Vps, Task};
use vln::env::{Episode, EpisodeSpec, NavEnv};
use vln::expert::Action;
use vln::geometry::Candidate;
use vln::graph::Connectivity;
use vln::preds::{official_json, Prediction};

use crate::error::{data_error, NotFoundError, Result};
use crate::score::json_to_py;

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()
}

/// Envs and batches get ids unique in the process, so an agent can keep
/// one decoding state per Env and tell a new batch from the one it is in.
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

fn next_id() -> u64 {
    NEXT_ID.fetch_add(1, Ordering::Relaxed)
}

/// One episode of the Env: what the environment needs, and the instruction.
struct Item {
    spec: EpisodeSpec,
    instruction: String,
}

/// The batch being run.
pub(crate) struct Batch {
    /// Process-unique id of this batch.
    pub(crate) id: u64,
    pub(crate) nav: NavEnv,
    /// Env item of each agent.
    items: Vec<usize>,
    /// `step` calls so far.
    pub(crate) steps: usize,
    /// REVERIE: each agent's predicted object (`predObjId`).
    objects: Vec<Option<String>>,
}

/// A batched VLN environment (rendering off): R2R or REVERIE episodes on
/// Matterport3D navigation graphs, stepped on topological-map nodes.
///
/// ``Env(connectivity, annotations, task="r2r", bboxes=None, batch_size=32)``
/// reads one annotation file (or a list of them; raw R2R/REVERIE or DUET's
/// ``_enc`` files) with one episode per instruction. REVERIE's expert heads
/// for the target's goal viewpoints, read from ``bboxes`` (a ``BBox/``
/// folder or a merged ``BBoxes.json``); without it, or for a target seen
/// from nowhere, for the annotated path's end. ``batch_size`` is the
/// default size of the batches ``reset`` starts (32, as ``cosmo eval``).
///
/// Example::
///
///     env = cosmo.Env("connectivity", "R2R/R2R_val_unseen.json")
///     for _ in range(0, len(env), env.batch_size):
///         obs = env.reset()
///         while not env.done.all():
///             obs = env.step(env.expert_actions())
///     env.write_predictions("preds.json")
#[pyclass(module = "cosmo", name = "Env")]
pub struct Env {
    /// Process-unique id of this Env.
    pub(crate) id: u64,
    conn: Connectivity,
    items: Vec<Item>,
    by_id: HashMap<String, usize>,
    batch_size: usize,
    /// Where `reset()` without episodes starts its batch.
    cursor: usize,
    pub(crate) batch: Option<Batch>,
    /// Latest prediction of every item run in an earlier batch.
    results: BTreeMap<usize, Prediction>,
}

fn bad_batch_size(n: usize) -> PyErr {
    PyValueError::new_err(format!("batch_size {n}: expected at least 1"))
}

/// The episodes of one annotation file, one per instruction, as
/// `instr_items` expands them. Token ids are not kept (tokenising is the
/// agent's business), so episodes without DUET's `instr_encodings` are
/// given empty ones, which spares `instr_items` a tokenizer.
fn load_items(task: Task, file: &Path, obj2vps: Option<&Obj2Vps>) -> Result<Vec<Item>> {
    let mut episodes = load_episodes(task, file)?;
    for e in &mut episodes {
        if e.encodings.is_none() {
            e.encodings = Some(vec![Vec::new(); e.instructions.len()]);
        }
    }
    let items = instr_items(&episodes, None, obj2vps, file)?;
    Ok(items
        .into_iter()
        .map(|it| {
            // A target seen from nowhere: the expert heads for the
            // annotated end, as cosmo's trainer does.
            let goals = if it.goals.is_empty() {
                it.path.last().cloned().into_iter().collect()
            } else {
                it.goals
            };
            Item {
                spec: EpisodeSpec {
                    instr_id: it.instr_id,
                    scan: it.scan,
                    start: it.path[0].clone(),
                    heading: it.heading,
                    path: it.path,
                    goals,
                },
                instruction: it.instruction,
            }
        })
        .collect())
}

/// Paths from one path-like or a list of them.
fn paths_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<PathBuf>> {
    match obj.extract::<PathBuf>() {
        Ok(p) => Ok(vec![p]),
        Err(_) => obj
            .extract::<Vec<PathBuf>>()
            .map_err(|_| PyValueError::new_err("annotations: expected a path or a list of paths")),
    }
}

/// One episode from a `from_specs` dict.
fn item_of_dict(k: usize, d: &Bound<'_, PyAny>) -> Result<Item> {
    const KEYS: [&str; 7] = [
        "instr_id",
        "scan",
        "start",
        "path",
        "heading",
        "goals",
        "instruction",
    ];
    let bad = |key: &str, msg: String| data_error("<specs>", &format!("specs[{k}].{key}"), msg);
    let d = d
        .cast::<PyDict>()
        .map_err(|_| data_error("<specs>", &format!("specs[{k}]"), "expected a dict".into()))?;
    for key in d.keys() {
        let key: String = key.extract().unwrap_or_else(|_| key.to_string());
        if !KEYS.contains(&key.as_str()) {
            return Err(bad(&key, format!("unknown key (expected some of {KEYS:?})")).into());
        }
    }
    fn get<'py, T: for<'a> FromPyObject<'a, 'py>>(
        d: &Bound<'py, PyDict>,
        key: &str,
    ) -> std::result::Result<Option<T>, ()> {
        match d.get_item(key) {
            Ok(Some(v)) if !v.is_none() => v.extract::<T>().map(Some).map_err(|_| ()),
            _ => Ok(None),
        }
    }
    let text = |key: &str| -> Result<String> {
        get::<String>(d, key)
            .map_err(|_| bad(key, "expected a string".into()))?
            .ok_or_else(|| bad(key, "missing (a string is required)".into()).into())
    };
    let instr_id = text("instr_id")?;
    let scan = text("scan")?;
    let heading = get::<f64>(d, "heading")
        .map_err(|_| bad("heading", "expected a number (radians)".into()))?
        .ok_or_else(|| bad("heading", "missing (the initial heading in radians)".into()))?;
    let vps = |key: &str| {
        get::<Vec<String>>(d, key).map_err(|_| bad(key, "expected a list of viewpoint ids".into()))
    };
    let start = get::<String>(d, "start").map_err(|_| bad("start", "expected a string".into()))?;
    let path = vps("path")?.unwrap_or_default();
    let start = match (start, path.first()) {
        (Some(s), _) => s,
        (None, Some(p)) => p.clone(),
        (None, None) => {
            return Err(bad(
                "start",
                "missing: give `start` or a non-empty `path`".into(),
            )
            .into())
        }
    };
    let path = if path.is_empty() {
        vec![start.clone()]
    } else {
        path
    };
    let goals = vps("goals")?.unwrap_or_default();
    let instruction = get::<String>(d, "instruction")
        .map_err(|_| bad("instruction", "expected a string".into()))?
        .unwrap_or_default();
    Ok(Item {
        spec: EpisodeSpec {
            instr_id,
            scan,
            start,
            heading,
            path,
            goals,
        },
        instruction,
    })
}

/// A prediction as Python sees the official format: the row
/// `vln::preds::write_official` writes, as a dict.
fn official_dict<'py>(py: Python<'py>, p: &Prediction) -> PyResult<Bound<'py, PyAny>> {
    let row = official_json(p).map_err(|e| {
        PyValueError::new_err(format!(
            "{}: cannot convert the prediction: {e}",
            p.instr_id
        ))
    })?;
    json_to_py(py, &row)
}

fn observation<'py>(py: Python<'py>, item: &Item, ep: &Episode) -> PyResult<Bound<'py, PyDict>> {
    let o = ep.observe();
    let map = o.map;
    let d = PyDict::new(py);
    d.set_item("instr_id", &item.spec.instr_id)?;
    d.set_item("scan", &item.spec.scan)?;
    d.set_item("instruction", &item.instruction)?;
    d.set_item("viewpoint", o.viewpoint)?;
    d.set_item("heading", o.heading)?;
    d.set_item("elevation", o.elevation)?;
    d.set_item("view_index", o.view_index)?;
    d.set_item("step", o.step)?;
    d.set_item("done", ep.done())?;
    let cands = o.candidates;
    let c = PyDict::new(py);
    c.set_item(
        "viewpoint",
        cands
            .iter()
            .map(|c| o.graph.id(c.viewpoint))
            .collect::<Vec<_>>(),
    )?;
    // Every candidate is on the map (visiting adds them).
    let node = |vp| map.node_of(vp).map_or(-1, |n| n as i64);
    c.set_item(
        "node",
        PyArray1::from_vec(py, cands.iter().map(|c| node(c.viewpoint)).collect()),
    )?;
    c.set_item(
        "view_index",
        PyArray1::from_vec(py, cands.iter().map(|c| c.view_index as i64).collect()),
    )?;
    let floats = |f: fn(&Candidate) -> f64| PyArray1::from_vec(py, cands.iter().map(f).collect());
    c.set_item("heading", floats(|c| c.heading))?;
    c.set_item("elevation", floats(|c| c.elevation))?;
    c.set_item("distance", floats(|c| c.distance))?;
    d.set_item("candidates", c)?;
    let nodes = map.nodes();
    let g = nodes.len();
    let m = PyDict::new(py);
    m.set_item(
        "viewpoint",
        nodes
            .iter()
            .map(|n| o.graph.id(n.viewpoint))
            .collect::<Vec<_>>(),
    )?;
    m.set_item(
        "visited",
        PyArray1::from_vec(py, nodes.iter().map(|n| n.visited).collect()),
    )?;
    m.set_item(
        "ghost",
        PyArray1::from_vec(py, nodes.iter().map(|n| !n.visited).collect()),
    )?;
    m.set_item("current", map.current())?;
    m.set_item(
        "step",
        PyArray1::from_vec(py, nodes.iter().map(|n| n.step as i64).collect()),
    )?;
    m.set_item(
        "distance",
        PyArray1::from_vec(py, map.pair_distances()).reshape([g, g])?,
    )?;
    d.set_item("map", m)?;
    Ok(d)
}

/// An int (Python or numpy; not a bool).
fn index_value(v: &Bound<'_, PyAny>) -> Option<i64> {
    if v.is_instance_of::<PyBool>() {
        return None;
    }
    v.extract::<i64>().ok()
}

/// The action an agent's value stands for, if it is one: `None` and -1
/// stop, an int moves to that map node.
fn action_value(v: &Bound<'_, PyAny>) -> Option<i64> {
    if v.is_none() {
        return Some(-1);
    }
    index_value(v)
}

impl Env {
    fn new(conn: Connectivity, items: Vec<Item>, batch_size: usize, source: &str) -> Result<Self> {
        if batch_size == 0 {
            return Err(bad_batch_size(0).into());
        }
        let mut by_id = HashMap::with_capacity(items.len());
        for (k, it) in items.iter().enumerate() {
            if by_id.insert(it.spec.instr_id.clone(), k).is_some() {
                return Err(data_error(
                    source,
                    &it.spec.instr_id,
                    "duplicate instr_id (each episode needs its own)".into(),
                )
                .into());
            }
        }
        Ok(Env {
            id: next_id(),
            conn,
            items,
            by_id,
            batch_size,
            cursor: 0,
            batch: None,
            results: BTreeMap::new(),
        })
    }

    /// Loads every scan and builds every episode once, so that a wrong
    /// scan or viewpoint fails here, naming the episode, not mid-run.
    fn check_episodes(&self, py: Python<'_>) -> Result<()> {
        let scans: HashSet<&str> = self.items.iter().map(|i| i.spec.scan.as_str()).collect();
        py.detach(|| {
            self.conn.preload(scans)?;
            self.items
                .iter()
                .try_for_each(|it| Episode::new(&self.conn, it.spec.clone()).map(|_| ()))
        })?;
        Ok(())
    }

    pub(crate) fn current(&self) -> PyResult<&Batch> {
        self.batch
            .as_ref()
            .ok_or_else(|| PyRuntimeError::new_err("no batch: call reset() first"))
    }

    pub(crate) fn current_mut(&mut self) -> PyResult<&mut Batch> {
        self.batch
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("no batch: call reset() first"))
    }

    /// The instr_id of each agent of the current batch.
    pub(crate) fn batch_ids(&self) -> PyResult<Vec<&str>> {
        let b = self.current()?;
        Ok(b.items
            .iter()
            .map(|&k| self.items[k].spec.instr_id.as_str())
            .collect())
    }

    /// Records each agent's predicted object of the current batch.
    pub(crate) fn record_objects(&mut self, objects: Vec<Option<String>>) -> PyResult<()> {
        let b = self.current_mut()?;
        if objects.len() != b.nav.len() {
            return Err(PyValueError::new_err(format!(
                "expected {} objects (one per agent of the batch), got {}",
                b.nav.len(),
                objects.len()
            )));
        }
        b.objects = objects;
        Ok(())
    }

    fn batch_predictions(&self) -> Vec<(usize, Prediction)> {
        match &self.batch {
            None => Vec::new(),
            Some(b) => b
                .nav
                .episodes()
                .iter()
                .zip(&b.items)
                .zip(&b.objects)
                .map(|((ep, &k), o)| (k, ep.prediction(o.clone())))
                .collect(),
        }
    }

    /// Every episode run so far, latest run of each, in annotation order.
    fn all_predictions(&self) -> Vec<Prediction> {
        let mut all = self.results.clone();
        all.extend(self.batch_predictions());
        all.into_values().collect()
    }

    /// Env items of the episodes a `reset(episodes=...)` names.
    fn pick(&self, episodes: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
        let n = self.items.len();
        let mut out = Vec::new();
        // One instr_id or index stands for itself, not for its characters.
        let one =
            episodes.is_instance_of::<pyo3::types::PyString>() || index_value(episodes).is_some();
        let list = if one {
            PyList::new(episodes.py(), [episodes])?.into_any()
        } else {
            episodes.clone()
        };
        for v in list.try_iter()? {
            let v = v?;
            if let Ok(id) = v.extract::<String>() {
                let k = self.by_id.get(&id).ok_or_else(|| {
                    NotFoundError::new_err(format!(
                        "instr_id {id}: not among this Env's {n} episodes"
                    ))
                })?;
                out.push(*k);
            } else if let Some(k) = index_value(&v) {
                if k < 0 || k as usize >= n {
                    return Err(PyIndexError::new_err(format!(
                        "episode index {k}: expected 0..{n}"
                    )));
                }
                out.push(k as usize);
            } else {
                return Err(PyValueError::new_err(format!(
                    "episodes: {}: expected an instr_id (str) or an episode index (int)",
                    v.repr()?
                )));
            }
        }
        if out.is_empty() {
            return Err(PyValueError::new_err(
                "episodes: expected at least one instr_id or index",
            ));
        }
        Ok(out)
    }

    /// The agents' actions, checked against their episodes before any is
    /// applied (a bad one leaves the batch unchanged).
    fn parse_actions(&self, actions: &Bound<'_, PyAny>) -> PyResult<Vec<Action>> {
        let b = self.current()?;
        let values = actions
            .try_iter()?
            .collect::<PyResult<Vec<Bound<'_, PyAny>>>>()?;
        if values.len() != b.nav.len() {
            return Err(PyValueError::new_err(format!(
                "expected {} actions (one per agent of the batch), got {}",
                b.nav.len(),
                values.len()
            )));
        }
        let mut out = Vec::with_capacity(values.len());
        for (i, (v, ep)) in values.iter().zip(b.nav.episodes()).enumerate() {
            if ep.done() {
                out.push(Action::Stop);
                continue;
            }
            let map = ep.map();
            let cur = map.current();
            match action_value(v) {
                Some(-1) => out.push(Action::Stop),
                Some(k) if k >= 0 && (k as usize) < map.len() && k as usize != cur => {
                    out.push(Action::MoveTo(k as usize))
                }
                _ => {
                    return Err(PyValueError::new_err(format!(
                        "episode {i} ({}): action {}: expected -1 or None (stop) or a map node index below {} other than the current node {cur}",
                        ep.spec.instr_id,
                        v.repr()?,
                        map.len()
                    )))
                }
            }
        }
        Ok(out)
    }
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (connectivity, annotations, task = "r2r", bboxes = None, batch_size = 32))]
    fn py_new(
        py: Python<'_>,
        connectivity: PathBuf,
        annotations: &Bound<'_, PyAny>,
        task: &str,
        bboxes: Option<PathBuf>,
        batch_size: usize,
    ) -> Result<Self> {
        let task = crate::score::parse_task(task)?;
        let files = paths_of(annotations)?;
        let conn = Connectivity::new(connectivity)?;
        let obj2vps = match (task, &bboxes) {
            (Task::Reverie, Some(b)) => Some(py.detach(|| Obj2Vps::load(b, None))?),
            _ => None,
        };
        let mut items = Vec::new();
        for f in &files {
            items.extend(py.detach(|| load_items(task, f, obj2vps.as_ref()))?);
        }
        let source = files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ");
        let env = Env::new(conn, items, batch_size, &source)?;
        env.check_episodes(py)?;
        Ok(env)
    }

    /// An Env over episodes given as dicts: ``instr_id``, ``scan``,
    /// ``heading`` (radians) and ``start`` or ``path`` (viewpoint ids) are
    /// required; ``goals`` (where the expert heads; none: no expert) and
    /// ``instruction`` are optional.
    #[staticmethod]
    #[pyo3(signature = (connectivity, specs, batch_size = 32))]
    fn from_specs(
        py: Python<'_>,
        connectivity: PathBuf,
        specs: &Bound<'_, PyAny>,
        batch_size: usize,
    ) -> Result<Self> {
        let conn = Connectivity::new(connectivity)?;
        let mut items = Vec::new();
        for (k, d) in specs.try_iter()?.enumerate() {
            items.push(item_of_dict(k, &d?)?);
        }
        let env = Env::new(conn, items, batch_size, "<specs>")?;
        env.check_episodes(py)?;
        Ok(env)
    }

    /// Number of episodes (instructions) the Env holds.
    fn __len__(&self) -> usize {
        self.items.len()
    }

    /// Default size of a batch started by ``reset()``.
    #[getter]
    fn batch_size(&self) -> usize {
        self.batch_size
    }

    /// The instr_id of each agent of the current batch.
    #[getter]
    fn instr_ids(&self) -> PyResult<Vec<String>> {
        Ok(self.batch_ids()?.into_iter().map(String::from).collect())
    }

    /// Whether each agent's episode has ended (bool array [B]): it stopped,
    /// took 15 actions, or has no unvisited map node left.
    #[getter]
    fn done<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let b = self.current()?;
        Ok(PyArray1::from_vec(
            py,
            b.nav.episodes().iter().map(Episode::done).collect(),
        ))
    }

    /// Starts a batch and returns its observations.
    ///
    /// ``episodes``: the instr_ids (str) or indices (int) of the episodes
    /// to run; ``None`` takes the next ``batch_size`` episodes in annotation
    /// order after the previous such batch, starting over after the last
    /// (the last batch of a pass may be shorter). ``batch_size`` overrides
    /// the Env's for this call.
    #[pyo3(signature = (episodes = None, batch_size = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        episodes: Option<&Bound<'py, PyAny>>,
        batch_size: Option<usize>,
    ) -> Result<Bound<'py, PyList>> {
        let picked = match episodes {
            Some(_) if batch_size.is_some() => {
                return Err(PyValueError::new_err(
                    "reset: pass episodes or batch_size, not both (episodes fixes the batch)",
                )
                .into())
            }
            Some(e) => self.pick(e)?,
            None => {
                let n = batch_size.unwrap_or(self.batch_size);
                if n == 0 {
                    return Err(bad_batch_size(0).into());
                }
                let end = (self.cursor + n).min(self.items.len());
                let picked: Vec<usize> = (self.cursor..end).collect();
                self.cursor = if end == self.items.len() { 0 } else { end };
                picked
            }
        };
        let done = self.batch_predictions();
        self.results.extend(done);
        let specs: Vec<EpisodeSpec> = picked.iter().map(|&k| self.items[k].spec.clone()).collect();
        let conn = &self.conn;
        let nav = py.detach(|| NavEnv::new(conn, specs))?;
        self.batch = Some(Batch {
            id: next_id(),
            objects: vec![None; nav.len()],
            nav,
            items: picked,
            steps: 0,
        });
        Ok(self.observe(py)?)
    }

    /// The current observation of each agent, a list of dicts:
    ///
    /// - ``instr_id``, ``scan``, ``instruction`` (text), ``viewpoint``,
    ///   ``heading`` and ``elevation`` (radians), ``view_index`` (the view
    ///   faced, 0..36), ``step`` (actions taken), ``done``;
    /// - ``candidates``: the navigable neighbours, ``viewpoint`` (list of
    ///   ids), ``node`` (their map node, int64), ``view_index`` (int64),
    ///   absolute ``heading`` and ``elevation`` of the direction to each and
    ///   ``distance`` in metres (float64), all [K];
    /// - ``map``: the topological map's G nodes, ``viewpoint`` (list of
    ///   ids), ``visited`` and ``ghost`` (bool [G]), ``current`` (int),
    ///   ``step`` (the action step at which a node was first visited, 1 =
    ///   start, 0 for ghosts; int64 [G]) and ``distance`` (shortest
    ///   distances on the observed map graph in metres, float32 [G, G]).
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let b = self.current()?;
        let out = PyList::empty(py);
        for (ep, &k) in b.nav.episodes().iter().zip(&b.items) {
            out.append(observation(py, &self.items[k], ep)?)?;
        }
        Ok(out)
    }

    /// Applies one action per agent and returns the new observations.
    ///
    /// An action is ``-1`` or ``None`` (stop) or the index of a node of the
    /// agent's map other than the current one (``obs["candidates"]["node"]``
    /// for a neighbour; any other node, visited or not, is reached along the
    /// map's shortest path). Finished agents' actions are ignored. A bad
    /// action raises ValueError naming the agent and the action, and leaves
    /// the batch unchanged.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> Result<Bound<'py, PyList>> {
        let actions = self.parse_actions(actions)?;
        let b = self.current_mut()?;
        let nav = &mut b.nav;
        py.detach(|| nav.step(&actions))?;
        b.steps += 1;
        Ok(self.observe(py)?)
    }

    /// The expert's action for each agent (int64 [B], -1 = stop, finished
    /// agents -1): stop at a goal, else the unvisited map node minimising
    /// the distance there plus the distance from there to the nearest goal.
    fn expert_actions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let b = self.current()?;
        let mut out = Vec::with_capacity(b.nav.len());
        for (i, ep) in b.nav.episodes().iter().enumerate() {
            if !ep.done() && ep.goals().is_empty() {
                return Err(PyValueError::new_err(format!(
                    "episode {i} ({}): no goals, so no expert (give the episode `goals`)",
                    ep.spec.instr_id
                )));
            }
            out.push(match ep.expert() {
                Action::Stop => -1,
                Action::MoveTo(k) => k as i64,
            });
        }
        Ok(PyArray1::from_vec(py, out))
    }

    /// REVERIE: records each agent's predicted object id (str, int or None)
    /// for the current batch, written as ``predObjId``.
    fn set_objects(&mut self, objects: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut out = Vec::new();
        for (i, v) in objects.try_iter()?.enumerate() {
            let v = v?;
            out.push(if v.is_none() {
                None
            } else if let Ok(s) = v.extract::<String>() {
                Some(s)
            } else if let Ok(n) = v.extract::<i64>() {
                Some(n.to_string())
            } else {
                return Err(PyValueError::new_err(format!(
                    "objects[{i}]: {}: expected an object id (str or int) or None",
                    v.repr()?
                )));
            });
        }
        self.record_objects(out)
    }

    /// The current batch's trajectories in the official submission format:
    /// one ``{"instr_id", "trajectory": [[viewpoint, heading, elevation],
    /// ...]}`` per agent (REVERIE: ``predObjId`` once set).
    fn trajectories<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        self.current()?;
        let out = PyList::empty(py);
        for (_, p) in self.batch_predictions() {
            out.append(official_dict(py, &p)?)?;
        }
        Ok(out)
    }

    /// Every episode run since the Env was made (the latest run of each,
    /// the current batch included), in annotation order and the official
    /// format of ``trajectories()``.
    fn predictions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for p in self.all_predictions() {
            out.append(official_dict(py, &p)?)?;
        }
        Ok(out)
    }

    /// Writes ``predictions()`` to ``path`` as JSON (atomically); an
    /// existing file is kept unless ``force``.
    #[pyo3(signature = (path, force = false))]
    fn write_predictions(&self, path: PathBuf, force: bool) -> Result<()> {
        if !force && path.exists() {
            let shown = path.display().to_string();
            return Err(PyFileExistsError::new_err((
                17,
                format!("{shown}: exists; pass force=True to overwrite it"),
                shown,
            ))
            .into());
        }
        vln::preds::write_official(&path, &self.all_predictions())?;
        Ok(())
    }

    fn __repr__(&self) -> String {
        match &self.batch {
            None => format!("Env({} episodes, no batch)", self.items.len()),
            Some(b) => format!(
                "Env({} episodes, batch of {} at step {})",
                self.items.len(),
                b.nav.len(),
                b.steps
            ),
        }
    }
}
