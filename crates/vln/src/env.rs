//! The batched navigation environment (DESIGN §3, rendering off). Each
//! episode starts at a viewpoint with a heading; an action is Stop or a move
//! to any node of the agent's topological map, travelled along the shortest
//! path of the observed map graph with every intermediate viewpoint
//! recorded. Episodes end on Stop, after `max_actions` actions, or when no
//! unvisited map node is left.

use std::sync::Arc;

use crate::expert::{expert_action, Action};
use crate::geometry::{view_index_facing, Candidate};
use crate::graph::{Connectivity, ScanGraph};
use crate::preds::{Prediction, TrajPoint};
use crate::topo::TopoMap;
use crate::{Error, Result};

/// The reference action budget.
pub const MAX_ACTIONS: usize = 15;

/// What an episode needs, built from an annotation item (R2R or REVERIE).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSpec {
    pub instr_id: String,
    pub scan: String,
    pub start: String,
    /// Initial heading (radians).
    pub heading: f64,
    /// Ground-truth path (may hold only the start, e.g. on test splits).
    pub path: Vec<String>,
    /// Goal viewpoints for the expert: R2R `[path.last]`, REVERIE obj2vps;
    /// empty when unknown (no expert).
    pub goals: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Running,
    Stopped,
    /// Hit the action budget.
    OutOfActions,
    /// No unvisited map node left.
    Exhausted,
}

/// One agent's episode state.
#[derive(Debug, Clone)]
pub struct Episode {
    pub spec: EpisodeSpec,
    graph: Arc<ScanGraph>,
    goals: Vec<usize>,
    map: TopoMap,
    heading: f64,
    elevation: f64,
    /// (graph viewpoint, heading, elevation) after every move, start first.
    trajectory: Vec<(usize, f64, f64)>,
    actions: usize,
    status: Status,
}

/// What the agent sees at its current viewpoint.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    pub viewpoint: &'a str,
    /// Graph index of the current viewpoint.
    pub vp: usize,
    pub heading: f64,
    pub elevation: f64,
    /// The view the agent faces (middle row).
    pub view_index: usize,
    pub candidates: &'a [Candidate],
    pub map: &'a TopoMap,
    pub graph: &'a ScanGraph,
    /// Actions taken so far.
    pub step: usize,
}

impl Episode {
    pub fn new(conn: &Connectivity, spec: EpisodeSpec) -> Result<Self> {
        let graph = conn.scan(&spec.scan)?;
        let idx = |vp: &str, field: &str| {
            graph.index_of(vp).ok_or_else(|| {
                Error::invalid(
                    conn.file_of(&spec.scan),
                    format!("{} field {field}", spec.instr_id),
                    format!(
                        "viewpoint {vp} is not an included viewpoint of scan {}",
                        spec.scan
                    ),
                )
            })
        };
        let start = idx(&spec.start, "start")?;
        let goals = spec
            .goals
            .iter()
            .map(|g| idx(g, "goals"))
            .collect::<Result<Vec<_>>>()?;
        let map = TopoMap::new(graph.clone(), start);
        let status = if map.has_ghosts() {
            Status::Running
        } else {
            Status::Exhausted
        };
        Ok(Episode {
            heading: spec.heading,
            elevation: 0.0,
            trajectory: vec![(start, spec.heading, 0.0)],
            spec,
            graph,
            goals,
            map,
            actions: 0,
            status,
        })
    }

    pub fn graph(&self) -> &Arc<ScanGraph> {
        &self.graph
    }
    pub fn map(&self) -> &TopoMap {
        &self.map
    }
    pub fn goals(&self) -> &[usize] {
        &self.goals
    }
    pub fn status(&self) -> Status {
        self.status
    }
    pub fn done(&self) -> bool {
        self.status != Status::Running
    }
    pub fn actions_taken(&self) -> usize {
        self.actions
    }
    pub fn trajectory(&self) -> &[(usize, f64, f64)] {
        &self.trajectory
    }

    pub fn observe(&self) -> Observation<'_> {
        let vp = self.map.current_viewpoint();
        Observation {
            viewpoint: self.graph.id(vp),
            vp,
            heading: self.heading,
            elevation: self.elevation,
            view_index: view_index_facing(self.heading),
            candidates: self.graph.candidates(vp),
            map: &self.map,
            graph: &self.graph,
            step: self.actions,
        }
    }

    /// The expert's action now (Stop once done).
    pub fn expert(&self) -> Action {
        if self.done() {
            return Action::Stop;
        }
        expert_action(&self.graph, &self.map, &self.goals)
    }

    /// Applies one action; actions on a finished episode are ignored.
    pub fn step(&mut self, action: Action) -> Result<()> {
        if self.done() {
            return Ok(());
        }
        match action {
            Action::Stop => self.status = Status::Stopped,
            Action::MoveTo(target) => {
                let cur = self.map.current();
                if target >= self.map.len() || target == cur {
                    return Err(Error::invalid(
                        &self.spec.scan,
                        &self.spec.instr_id,
                        format!("MoveTo({target}): expected a map node other than the current one ({cur}) below {}", self.map.len()),
                    ));
                }
                self.walk_map_path(cur, target);
                self.actions += 1;
                let vp = self.map.node(target).viewpoint;
                self.map.visit(vp, self.actions + 1);
                if !self.map.has_ghosts() {
                    self.status = Status::Exhausted;
                }
            }
        }
        if self.status == Status::Running && self.actions >= MAX_ACTIONS {
            self.status = Status::OutOfActions;
        }
        Ok(())
    }

    /// DUET's end of an episode: a finished agent walks on along the map's
    /// shortest path to the visited map node `node` (the one where its stop
    /// probability was highest), without spending an action.
    pub fn end_at(&mut self, node: usize) -> Result<()> {
        let cur = self.map.current();
        if !self.done() || node >= self.map.len() || !self.map.node(node).visited {
            return Err(Error::invalid(
                &self.spec.scan,
                &self.spec.instr_id,
                format!("end_at({node}): expected a finished episode and one of its visited map nodes (current {cur})"),
            ));
        }
        self.walk_map_path(cur, node);
        let vp = self.map.node(node).viewpoint;
        self.map.visit(vp, self.actions + 1);
        Ok(())
    }

    /// Walks the map's shortest path from node `from` to node `to`, recording
    /// every viewpoint passed, facing along the edge just travelled, level.
    fn walk_map_path(&mut self, from: usize, to: usize) {
        let path = self.map.path(from, to);
        for w in path.windows(2) {
            let (a, b) = (self.map.node(w[0]).viewpoint, self.map.node(w[1]).viewpoint);
            self.heading = self.graph.direction(a, b).0;
            self.elevation = 0.0;
            self.trajectory.push((b, self.heading, 0.0));
        }
    }

    /// The trajectory in prediction form (official format when written).
    pub fn prediction(&self, pred_obj_id: Option<String>) -> Prediction {
        Prediction {
            instr_id: self.spec.instr_id.clone(),
            trajectory: self
                .trajectory
                .iter()
                .map(|&(v, h, e)| TrajPoint {
                    viewpoint: self.graph.id(v).to_string(),
                    heading: Some(h),
                    elevation: Some(e),
                })
                .collect(),
            pred_obj_id,
        }
    }
}

/// A batch of episodes stepped together.
#[derive(Debug, Clone)]
pub struct NavEnv {
    episodes: Vec<Episode>,
}

impl NavEnv {
    pub fn new(conn: &Connectivity, specs: Vec<EpisodeSpec>) -> Result<Self> {
        let episodes = specs
            .into_iter()
            .map(|s| Episode::new(conn, s))
            .collect::<Result<Vec<_>>>()?;
        Ok(NavEnv { episodes })
    }
    pub fn len(&self) -> usize {
        self.episodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }
    pub fn episode(&self, i: usize) -> &Episode {
        &self.episodes[i]
    }
    pub fn observe(&self) -> Vec<Observation<'_>> {
        self.episodes.iter().map(Episode::observe).collect()
    }
    pub fn expert_actions(&self) -> Vec<Action> {
        self.episodes.iter().map(Episode::expert).collect()
    }
    /// Applies one action per episode (ignored for finished ones).
    pub fn step(&mut self, actions: &[Action]) -> Result<()> {
        if actions.len() != self.episodes.len() {
            return Err(Error::invalid(
                "env",
                "actions",
                format!(
                    "expected {} actions, got {}",
                    self.episodes.len(),
                    actions.len()
                ),
            ));
        }
        for (e, &a) in self.episodes.iter_mut().zip(actions) {
            e.step(a)?;
        }
        Ok(())
    }
    /// [`Episode::end_at`] for episode `i`.
    pub fn end_at(&mut self, i: usize, node: usize) -> Result<()> {
        self.episodes[i].end_at(node)
    }
    pub fn all_done(&self) -> bool {
        self.episodes.iter().all(Episode::done)
    }
}
