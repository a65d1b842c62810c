//! What one episode's picture shows, as plain data: built from the navigation
//! core's types by `episode`, or by hand in tests.

/// A viewpoint seen from above.
#[derive(Debug, Clone, PartialEq)]
pub struct MapNode {
    pub id: String,
    /// World position of the camera (m).
    pub x: f64,
    pub y: f64,
    /// Height of the floor under the camera (camera z minus camera height), used
    /// to split the house into floors.
    pub floor_z: f64,
}

/// One episode: the house graph, the two paths, the goal and the words.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeScene {
    /// First header line, e.g. "4332_0 · scan 8194nk5LbLH".
    pub title: String,
    pub nodes: Vec<MapNode>,
    /// Undirected edges as node indices.
    pub edges: Vec<(usize, usize)>,
    /// Ground-truth path, node indices.
    pub truth: Vec<usize>,
    /// The agent's viewpoints in visiting order, consecutive repeats removed.
    pub predicted: Vec<usize>,
    /// Where the episode counts as reached: REVERIE's goal viewpoints of the
    /// target object; empty means the last ground-truth viewpoint.
    pub goals: Vec<usize>,
    /// Legend text for the goal marker ("goal" or "goal viewpoints of the target").
    pub goal_label: String,
    /// Success as the benchmark defines it; None when not known.
    pub success: Option<bool>,
    /// Why it succeeded or failed, in words ("stopped 4.2 m from the goal").
    pub outcome_note: String,
    /// Episode metrics as (name, formatted value), shown in the header in order.
    pub metrics: Vec<(String, String)>,
    pub instruction: String,
}

impl EpisodeScene {
    /// The goal markers to draw: `goals`, or the ground-truth end.
    pub fn goal_nodes(&self) -> Vec<usize> {
        if self.goals.is_empty() {
            self.truth.last().copied().into_iter().collect()
        } else {
            self.goals.clone()
        }
    }

    /// Checks that every index names a node, so drawing never panics.
    pub fn validate(&self) -> crate::Result<()> {
        let n = self.nodes.len();
        let bad = |what: &str, i: usize| {
            crate::Error::invalid(
                "episode scene",
                self.title.clone(),
                format!("{what} refers to node {i}, but the graph has {n} nodes"),
            )
        };
        for &(a, b) in &self.edges {
            if a >= n || b >= n {
                return Err(bad("an edge", a.max(b)));
            }
        }
        for (what, list) in [
            ("the ground-truth path", &self.truth),
            ("the predicted path", &self.predicted),
            ("the goal set", &self.goals),
        ] {
            if let Some(&i) = list.iter().find(|&&i| i >= n) {
                return Err(bad(what, i));
            }
        }
        Ok(())
    }
}
