//! Greedy, batched evaluation with the standard evaluator's metrics.

use std::time::Instant;

use burn::prelude::*;

use vln::metrics::{r2r_item, R2rMeans, R2rScores};
use vln::preds::Prediction;

use crate::error::CosmoError;
use crate::model::NavModel;

use super::data::{NavData, NavItem};
use super::rng::Rng;
use super::rollout::{rollout, Feedback};

pub struct EvalResult {
    pub split: String,
    pub means: R2rMeans,
    pub predictions: Vec<Prediction>,
    pub episodes: usize,
    pub seconds: f64,
}

impl EvalResult {
    pub fn episodes_per_s(&self) -> f64 {
        self.episodes as f64 / self.seconds.max(1e-9)
    }
    /// The checkpoint-selection score (DUET: SR + SPL).
    pub fn score(&self) -> f64 {
        self.means.sr + self.means.spl
    }
}

/// Viewpoints of a trajectory with consecutive repeats collapsed.
pub fn flatten(traj: &[(usize, f64, f64)]) -> Vec<usize> {
    let mut p: Vec<usize> = Vec::with_capacity(traj.len());
    for &(v, _, _) in traj {
        if p.last() != Some(&v) {
            p.push(v);
        }
    }
    p
}

/// Runs the agent greedily on (at most `limit`, 0 = all) items of `split`.
/// `model` should be the inference copy (`Module::valid`) on `device`.
pub fn evaluate(
    model: &NavModel,
    data: &NavData,
    split: &str,
    batch: usize,
    limit: usize,
    max_actions: usize,
    device: &Device,
) -> Result<EvalResult, CosmoError> {
    let items = data.split(split)?;
    let items: Vec<&NavItem> = items
        .iter()
        .take(if limit == 0 { usize::MAX } else { limit })
        .collect();
    let started = Instant::now();
    let mut scores: Vec<R2rScores> = Vec::with_capacity(items.len());
    let mut predictions = Vec::with_capacity(items.len());
    let mut rng = Rng::new(0);
    for chunk in items.chunks(batch.max(1)) {
        let out = rollout(
            model,
            data,
            chunk,
            Feedback::Greedy,
            max_actions,
            &mut rng,
            device,
        )?;
        for (ep, item) in out.env.episodes().iter().zip(chunk) {
            let g = &data.graphs[&item.scan];
            scores.push(r2r_item(g, &flatten(ep.trajectory()), &item.path));
            predictions.push(ep.prediction(None));
        }
    }
    Ok(EvalResult {
        split: split.to_string(),
        means: R2rMeans::of(&scores),
        predictions,
        episodes: items.len(),
        seconds: started.elapsed().as_secs_f64(),
    })
}
