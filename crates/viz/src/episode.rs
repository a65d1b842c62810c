//! From the navigation core's types (graph, reference path, prediction) to a
//! drawable scene plus the episode's metrics, computed by the core's evaluator.

use vln::graph::ScanGraph;
use vln::metrics::score::ItemScores;
use vln::metrics::{r2r_item, reverie_item};
use vln::preds::Prediction;

use crate::scene::{EpisodeScene, MapNode};
use crate::{Error, Result};

/// REVERIE's target: the object to find and the viewpoints that see it.
#[derive(Debug, Clone, Copy)]
pub struct Target<'a> {
    pub obj_id: &'a str,
    pub goals: &'a [String],
}

/// Everything known about one episode.
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    pub graph: &'a ScanGraph,
    pub instr_id: &'a str,
    /// Ground-truth path as viewpoint ids.
    pub truth: &'a [String],
    pub prediction: &'a Prediction,
    pub instruction: &'a str,
    /// Present for REVERIE episodes.
    pub target: Option<Target<'a>>,
}

/// A scene ready to draw, and the numbers behind its header.
#[derive(Debug, Clone)]
pub struct BuiltEpisode {
    pub scene: EpisodeScene,
    pub scores: ItemScores,
    /// Distance (m) from where the agent stopped to the nearest goal viewpoint,
    /// along the graph: NE for R2R; the same idea for REVERIE.
    pub goal_distance: f64,
}

fn index(g: &ScanGraph, instr_id: &str, what: &str, vps: &[&str]) -> Result<Vec<usize>> {
    vps.iter()
        .enumerate()
        .map(|(k, vp)| {
            g.index_of(vp).ok_or_else(|| {
                Error::invalid(
                    what,
                    instr_id,
                    format!("viewpoint {vp} (position {k}) is not in scan {}", g.scan()),
                )
            })
        })
        .collect()
}

/// Builds the picture's scene and scores the episode. Moves between viewpoints
/// that are not neighbours are drawn as straight lines (the official scorer
/// rejects such a trajectory; a picture of it is how one finds the bug).
pub fn build_episode(ep: &Episode) -> Result<BuiltEpisode> {
    let g = ep.graph;
    let pred_vps = ep.prediction.viewpoints();
    if pred_vps.is_empty() {
        return Err(Error::invalid(
            "prediction",
            ep.instr_id,
            "empty trajectory: expected at least the start viewpoint",
        ));
    }
    if ep.truth.is_empty() {
        return Err(Error::invalid(
            "annotation",
            ep.instr_id,
            "empty ground-truth path",
        ));
    }
    let predicted = index(g, ep.instr_id, "prediction", &pred_vps)?;
    let truth_ids: Vec<&str> = ep.truth.iter().map(String::as_str).collect();
    let truth = index(g, ep.instr_id, "annotation", &truth_ids)?;

    let nodes = (0..g.len())
        .map(|i| {
            let p = g.position(i);
            MapNode {
                id: g.id(i).to_string(),
                x: p[0],
                y: p[1],
                floor_z: p[2] - g.height(i),
            }
        })
        .collect();
    let edges = (0..g.len())
        .flat_map(|i| {
            g.neighbours(i)
                .iter()
                .filter(move |&&(j, _)| j > i)
                .map(move |&(j, _)| (i, j))
        })
        .collect();

    let last = *predicted.last().unwrap();
    let (scores, goals, goal_distance, metrics, goal_label) = match ep.target {
        None => {
            let s = r2r_item(g, &predicted, &truth);
            let metrics = vec![
                ("NE".to_string(), format!("{:.2} m", s.ne)),
                ("OE".to_string(), format!("{:.2} m", s.oe)),
                ("SPL".to_string(), format!("{:.2}", s.spl)),
                ("nDTW".to_string(), format!("{:.2}", s.ndtw)),
                ("CLS".to_string(), format!("{:.2}", s.cls)),
                ("TL".to_string(), format!("{:.1} m", s.tl)),
                (
                    "truth".to_string(),
                    format!("{:.1} m", vln::metrics::path_length(g, &truth)),
                ),
                ("steps".to_string(), format!("{}", s.steps)),
            ];
            (
                ItemScores::R2r(s),
                vec![],
                s.ne,
                metrics,
                "goal".to_string(),
            )
        }
        Some(t) => {
            // As the scorer: a goal viewpoint missing from the graph is an error.
            let goals = vln::metrics::bbox::goal_indices(g, t.obj_id, t.goals)
                .map_err(|m| Error::invalid("annotation", ep.instr_id, m))?;
            if goals.is_empty() {
                return Err(Error::invalid(
                    "annotation",
                    ep.instr_id,
                    format!(
                        "target object {} has no goal viewpoint in scan {}",
                        t.obj_id,
                        g.scan()
                    ),
                ));
            }
            let hit = ep.prediction.pred_obj_id.as_deref() == Some(t.obj_id);
            let s = reverie_item(g, &predicted, &truth, &goals, hit);
            let dist = goals
                .iter()
                .map(|&v| g.distance(last, v))
                .fold(f64::INFINITY, f64::min);
            let predicted_obj = ep.prediction.pred_obj_id.as_deref().unwrap_or("none");
            let metrics = vec![
                ("to goal".to_string(), format!("{dist:.2} m")),
                ("OSR".to_string(), format!("{}", s.osr)),
                ("SPL".to_string(), format!("{:.2}", s.spl)),
                (
                    "object".to_string(),
                    format!("{predicted_obj} (target {}, RGS {})", t.obj_id, s.rgs),
                ),
                ("RGSPL".to_string(), format!("{:.2}", s.rgspl)),
                ("TL".to_string(), format!("{:.1} m", s.tl)),
                ("steps".to_string(), format!("{}", s.steps)),
            ];
            (
                ItemScores::Reverie(s),
                goals,
                dist,
                metrics,
                "goal viewpoints of the target".to_string(),
            )
        }
    };
    let success = match scores {
        ItemScores::R2r(s) => s.sr > 0.5,
        ItemScores::Reverie(s) => s.sr > 0.5,
    };
    let outcome_note = match (ep.target, success) {
        (None, _) => format!("stopped {goal_distance:.1} m from the goal (success: < 3 m)"),
        (Some(_), true) => "stopped where the target is visible".to_string(),
        (Some(_), false) => format!("stopped {goal_distance:.1} m from the nearest goal viewpoint"),
    };
    let scene = EpisodeScene {
        title: format!("{} · scan {}", ep.instr_id, g.scan()),
        nodes,
        edges,
        truth,
        predicted,
        goals,
        goal_label,
        success: Some(success),
        outcome_note,
        metrics,
        instruction: ep.instruction.to_string(),
    };
    Ok(BuiltEpisode {
        scene,
        scores,
        goal_distance,
    })
}
