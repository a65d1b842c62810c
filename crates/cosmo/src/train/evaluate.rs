//! Greedy, batched evaluation with the standard evaluator's metrics
//! (REVERIE: also SR / SPL by goal viewpoints, RGS and RGSPL from the
//! predicted object, the highest OG score at the final viewpoint).

use std::time::Instant;

use burn::prelude::*;

use vln::metrics::{r2r_item, reverie_item, R2rMeans, R2rScores, ReverieMeans, ReverieScores};
use vln::preds::Prediction;

use crate::error::CosmoError;
use crate::model::NavModel;

use super::data::{NavData, NavItem};
use super::rng::Rng;
use super::rollout::{rollout, Feedback};
use super::runconfig::Task;

pub struct EvalResult {
    pub split: String,
    /// R2R metrics against the annotated path (REVERIE too: NE, nDTW..).
    pub means: R2rMeans,
    /// REVERIE data: SR, OSR, SPL by the target's goal viewpoints, RGS, RGSPL.
    pub reverie: Option<ReverieMeans>,
    pub predictions: Vec<Prediction>,
    pub episodes: usize,
    pub seconds: f64,
}

impl EvalResult {
    pub fn episodes_per_s(&self) -> f64 {
        self.episodes as f64 / self.seconds.max(1e-9)
    }
    /// The checkpoint-selection score (DUET and DESIGN §6: SR + SPL; for
    /// REVERIE its own SR and SPL, by goal viewpoints).
    pub fn score(&self) -> f64 {
        match &self.reverie {
            Some(m) => m.sr + m.spl,
            None => self.means.sr + self.means.spl,
        }
    }

    /// One line of headline numbers.
    pub fn summary(&self) -> String {
        match &self.reverie {
            Some(m) => format!(
                "{}: SR {:.1} SPL {:.1} OSR {:.1} RGS {:.1} RGSPL {:.1} TL {:.2} ({} episodes, {:.1} episodes/s)",
                self.split, m.sr, m.spl, m.osr, m.rgs, m.rgspl, m.tl, self.episodes, self.episodes_per_s()
            ),
            None => format!(
                "{}: SR {:.1} SPL {:.1} OSR {:.1} NE {:.2} nDTW {:.1} TL {:.2} ({} episodes, {:.1} episodes/s)",
                self.split,
                self.means.sr,
                self.means.spl,
                self.means.osr,
                self.means.ne,
                self.means.ndtw,
                self.means.tl,
                self.episodes,
                self.episodes_per_s()
            ),
        }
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
    let items = data.eval_split(split, "split")?;
    let items: Vec<&NavItem> = items
        .iter()
        .take(if limit == 0 { usize::MAX } else { limit })
        .collect();
    let started = Instant::now();
    let mut scores: Vec<R2rScores> = Vec::with_capacity(items.len());
    let mut rev: Vec<ReverieScores> = Vec::new();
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
        for ((ep, item), pred) in out.env.episodes().iter().zip(chunk).zip(out.pred_objs) {
            let g = &data.graphs[&item.scan];
            let p = flatten(ep.trajectory());
            scores.push(r2r_item(g, &p, &item.path));
            if let Some(t) = &item.target {
                let hit = pred.as_deref() == Some(t.obj_id.as_str());
                rev.push(reverie_item(g, &p, &item.path, &t.goals, hit));
            }
            predictions.push(ep.prediction(pred));
        }
    }
    Ok(EvalResult {
        split: split.to_string(),
        means: R2rMeans::of(&scores),
        reverie: (data.task == Task::Reverie).then(|| ReverieMeans::of(&rev)),
        predictions,
        episodes: items.len(),
        seconds: started.elapsed().as_secs_f64(),
    })
}
