//! REVERIE's training draws: DUET's multi-endpoint resampling in
//! fine-tuning, the annotated path in pretraining. (The synthetic world's
//! REVERIE data, episodes with target objects and per-viewpoint object
//! rows, is built with the R2R data by [`NavData::from_synth_task`].)

use super::data::{NavData, NavItem};
use super::rng::Rng;

/// DUET's multi-endpoint resampling: the episode's ground truth becomes the
/// shortest path from its start to one of the target's goal viewpoints,
/// drawn uniformly with `rng`, and the expert steers to that endpoint only.
/// Items without a target (or without a reachable goal) stay as they are.
pub fn resample_endpoint(data: &NavData, item: &NavItem, rng: &mut Rng) -> NavItem {
    let Some(t) = &item.target else {
        return item.clone();
    };
    let g = &data.graphs[&item.scan];
    let start = item.path[0];
    let reachable: Vec<usize> = t
        .goals
        .iter()
        .copied()
        .filter(|&v| g.distance(start, v).is_finite())
        .collect();
    if reachable.is_empty() {
        return item.clone();
    }
    let end = reachable[rng.below(reachable.len())];
    let mut out = item.clone();
    out.path = g.path(start, end).expect("reachable");
    out.goals = vec![end];
    out
}

/// The batch a fine-tuning step trains on: REVERIE items resampled with
/// the step's ENDPOINT stream (a pure function of the step, so resume
/// stays exact); R2R items unchanged.
pub fn finetune_draw(data: &NavData, items: &[&NavItem], seed: u64, step: u64) -> Vec<NavItem> {
    let mut rng = Rng::stream(seed, super::rng::purpose::ENDPOINT, step);
    items
        .iter()
        .map(|it| resample_endpoint(data, it, &mut rng))
        .collect()
}

/// Pretraining follows the annotated path: the expert steers to its end.
pub fn along_path(item: &NavItem) -> NavItem {
    let mut out = item.clone();
    if out.target.is_some() {
        out.goals = vec![*item.path.last().expect("paths are non-empty")];
    }
    out
}
