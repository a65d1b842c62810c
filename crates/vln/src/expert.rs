//! The teacher (DESIGN §3): stop at a goal, otherwise go to the unvisited
//! map node v minimising d(cur, v) + d(v, goal) on the full scan graph.
//! R2R has one goal (the path's end); REVERIE a goal set (obj2vps).

use crate::graph::ScanGraph;
use crate::topo::TopoMap;

/// An agent's decision at one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Stop,
    /// Travel to this map node (index into the episode's [`TopoMap`]).
    MoveTo(usize),
}

/// Distance from graph viewpoint `v` to the nearest goal.
pub fn distance_to_goals(graph: &ScanGraph, v: usize, goals: &[usize]) -> f64 {
    goals
        .iter()
        .map(|&g| graph.distance(v, g))
        .fold(f64::INFINITY, f64::min)
}

/// The expert's action for the map's current state; ties go to the lowest
/// map index. With no ghost node left it stops.
pub fn expert_action(graph: &ScanGraph, map: &TopoMap, goals: &[usize]) -> Action {
    let cur = map.current_viewpoint();
    if goals.contains(&cur) {
        return Action::Stop;
    }
    let mut best: Option<(f64, usize)> = None;
    for i in map.ghosts() {
        let v = map.node(i).viewpoint;
        let cost = graph.distance(cur, v) + distance_to_goals(graph, v, goals);
        if best.is_none_or(|(b, _)| cost < b) {
            best = Some((cost, i));
        }
    }
    match best {
        Some((_, i)) => Action::MoveTo(i),
        None => Action::Stop,
    }
}
