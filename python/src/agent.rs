//! `cosmo.Agent`: a trained cosmo checkpoint acting greedily in a
//! `cosmo.Env`, so that a Python loop runs what `cosmo eval` runs.
//!
//! The agent is `cosmo::train::rollout::Greedy` (the greedy decoder of
//! `cosmo eval`) driven one step at a time over the Env's batch. Its inputs
//! come from the run's data, as `cosmo eval --config` builds it: each
//! instruction's token ids (looked up by instr_id) and each viewpoint's
//! view features. The text is encoded once per batch and kept, with the
//! decoder's other per-episode state, until that Env starts another batch
//! (one such state per Env, so an agent may act in several at once).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use numpy::PyArray1;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use cosmo::burn::prelude::Device;
use cosmo::model::NavModel;
use cosmo::train::checkpoint::{load_nav, manifest_path};
use cosmo::train::data::NavData;
use cosmo::train::rollout::Greedy;
use cosmo::train::run::prepare;
use cosmo::train::runconfig::RunConfig;
use vln::env::NavEnv;
use vln::expert::Action;

use crate::env::Env;
use crate::error::{data_error, NotFoundError, Result};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Agent>()
}

/// The decoder of the batch the agent is acting in.
struct Run {
    /// The Env batch (`env::Batch::id`) it belongs to.
    batch: u64,
    /// `None` once `finish` has ended the batch.
    greedy: Option<Greedy>,
    /// `act` calls so far in the batch.
    acted: usize,
}

/// A trained cosmo (or DUET) agent, acting greedily as ``cosmo eval`` does.
///
/// Example::
///
///     agent = cosmo.Agent.load("runs/demo/demo_cosmo/best")
///     env = cosmo.Env("runs/demo/demo_cosmo/world/connectivity",
///                     "runs/demo/demo_cosmo/world/R2R/R2R_val_unseen.json")
///     for _ in range(0, len(env), env.batch_size):
///         env.reset()
///         while not env.done.all():
///             env.step(agent.act(env))
///         agent.finish(env)
///     env.write_predictions("preds.json")
#[pyclass(module = "cosmo", name = "Agent")]
pub struct Agent {
    checkpoint: PathBuf,
    model: NavModel,
    data: NavData,
    device: Device,
    max_actions: usize,
    /// instr_id -> (split, index) of the data's episode.
    episodes: HashMap<String, (String, usize)>,
    /// The decoder of each Env's batch, by Env id.
    runs: HashMap<u64, Run>,
}

/// The run config written beside a checkpoint (`run.out_dir/config.toml`).
fn config_beside(checkpoint: &Path) -> PathBuf {
    let manifest = manifest_path(checkpoint);
    manifest
        .parent()
        .map_or_else(|| PathBuf::from("config.toml"), |d| d.join("config.toml"))
}

fn action_ids(actions: &[Action]) -> Vec<i64> {
    actions
        .iter()
        .map(|a| match a {
            Action::Stop => -1,
            Action::MoveTo(k) => *k as i64,
        })
        .collect()
}

impl Agent {
    /// A decoder for the Env's batch: every episode must be one of the
    /// run's, on the same navigation graph.
    fn begin(&self, py: Python<'_>, nav: &NavEnv) -> Result<Greedy> {
        let mut tokens: Vec<&[u32]> = Vec::with_capacity(nav.len());
        for ep in nav.episodes() {
            let spec = &ep.spec;
            let (split, k) = self.episodes.get(&spec.instr_id).ok_or_else(|| {
                NotFoundError::new_err(format!(
                    "instr_id {}: not an episode of the agent's data (splits {:?}); the agent takes each instruction's tokens from its run's data",
                    spec.instr_id,
                    self.data.splits.keys().collect::<Vec<_>>()
                ))
            })?;
            let item = &self.data.splits[split][*k];
            let same_graph = self
                .data
                .graphs
                .get(&spec.scan)
                .is_some_and(|g| g.ids() == ep.graph().ids());
            if item.scan != spec.scan || !same_graph {
                return Err(data_error(
                    &self.data.conn.file_of(&spec.scan).display().to_string(),
                    &spec.instr_id,
                    format!(
                        "the Env's episode (scan {}) does not match the agent's data (scan {} of {}): build the Env from the run's connectivity and annotations",
                        spec.scan,
                        item.scan,
                        self.data.conn.dir().display()
                    ),
                )
                .into());
            }
            tokens.push(&item.tokens);
        }
        let (model, data, device) = (&self.model, &self.data, &self.device);
        let max_actions = self.max_actions;
        Ok(py.detach(|| Greedy::begin(model, data, &tokens, max_actions, device))?)
    }
}

#[pymethods]
impl Agent {
    /// Loads a checkpoint (its base path, e.g. ``runs/demo/demo_cosmo/best``, or
    /// its ``.json`` manifest) and the run's data as ``cosmo eval`` does:
    /// from ``config`` (default: the ``config.toml`` beside the checkpoint),
    /// whose ``[data]`` gives the instructions' token ids and the view
    /// features (a synthetic world is regenerated under
    /// ``run.out_dir/world``, HDF5 features are read from ``data.dir``) and
    /// whose ``finetune.max_actions`` caps an episode.
    #[staticmethod]
    #[pyo3(signature = (checkpoint, config = None))]
    fn load(py: Python<'_>, checkpoint: PathBuf, config: Option<PathBuf>) -> Result<Self> {
        let config = config.unwrap_or_else(|| config_beside(&checkpoint));
        let (cfg, data, model, device) = py.detach(|| {
            let cfg = RunConfig::from_toml_file(&config).map_err(|e| e.in_file(&config))?;
            let (cfg, data) = prepare(&cfg).map_err(|e| e.in_file(&config))?;
            let device = cosmo::device::cpu();
            let model = load_nav(&checkpoint, Some(&cfg.model), &device)?;
            Ok::<_, cosmo::error::CosmoError>((cfg, data, model, device))
        })?;
        let episodes = data
            .splits
            .iter()
            .flat_map(|(split, items)| {
                items
                    .iter()
                    .enumerate()
                    .map(move |(k, it)| (it.instr_id.clone(), (split.clone(), k)))
            })
            .collect();
        Ok(Agent {
            checkpoint,
            model,
            data,
            device,
            max_actions: cfg.finetune.max_actions,
            episodes,
            runs: HashMap::new(),
        })
    }

    /// Most actions the agent takes in an episode (the run's
    /// ``finetune.max_actions``; the Env also stops at 15).
    #[getter]
    fn max_actions(&self) -> usize {
        self.max_actions
    }

    /// The greedy action of every agent of the Env's current batch (int64
    /// [B], -1 = stop, finished agents -1), for ``env.step``. Call it once
    /// per step; the first call in a batch encodes its instructions.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        env: PyRef<'py, Env>,
    ) -> Result<Bound<'py, PyArray1<i64>>> {
        let batch = env.current()?;
        let run = match self.runs.remove(&env.id) {
            Some(r) if r.batch == batch.id => r,
            _ => Run {
                batch: batch.id,
                greedy: Some(self.begin(py, &batch.nav)?),
                acted: 0,
            },
        };
        let run = self.runs.entry(env.id).insert_entry(run).into_mut();
        let greedy = run.greedy.as_mut().ok_or_else(|| {
            PyRuntimeError::new_err("finish() has ended this batch: call env.reset() for the next")
        })?;
        if run.acted != batch.steps {
            return Err(PyRuntimeError::new_err(format!(
                "the agent acted {} time(s) in this batch but the Env was stepped {} time(s): call env.step(actions) once after each act(env)",
                run.acted, batch.steps
            ))
            .into());
        }
        let (model, data, nav) = (&self.model, &self.data, &batch.nav);
        let actions = py.detach(|| greedy.act(model, data, nav))?;
        run.acted += 1;
        Ok(PyArray1::from_vec(py, action_ids(&actions)))
    }

    /// Ends the batch as ``cosmo eval`` ends its episodes (DUET's rule):
    /// stops any agent still running, and moves each agent back to the
    /// visited node where its stop probability was highest (recorded in its
    /// trajectory; no action is spent). REVERIE: records each agent's
    /// predicted object there (``predObjId``). Call it once, after the loop.
    fn finish(&mut self, py: Python<'_>, mut env: PyRefMut<'_, Env>) -> Result<()> {
        let env_id = env.id;
        let batch = env.current_mut()?;
        let run = match self.runs.get_mut(&env_id) {
            Some(r) if r.batch == batch.id => r,
            _ => {
                return Err(PyRuntimeError::new_err(
                    "the agent has not acted in this batch: call act(env) first",
                )
                .into())
            }
        };
        let greedy = run
            .greedy
            .take()
            .ok_or_else(|| PyRuntimeError::new_err("finish() has already ended this batch"))?;
        let (model, data, nav) = (&self.model, &self.data, &mut batch.nav);
        let objects = py.detach(|| greedy.finish(model, data, nav))?;
        env.record_objects(objects)?;
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!(
            "Agent({:?}, max_actions={})",
            self.checkpoint.display().to_string(),
            self.max_actions
        )
    }
}
