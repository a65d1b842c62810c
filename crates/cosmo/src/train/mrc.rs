//! MRC, masked region classification (DESIGN §6): some views of a panorama
//! have their features zeroed, and the model predicts each masked view's
//! class distribution (softmax of the feature file's ImageNet logits) from
//! its local-branch output. The loss is KL(target || prediction) averaged
//! over the masked views, as DUET.
//!
//! The panorama is the one at a viewpoint drawn from the ground-truth path,
//! seen at the start of a one-step episode there (the instruction encoded
//! as usual): one model step per item, the cheapest of the tasks.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{log_softmax, softmax};

use vln::batch::{text_batch, EpisodeMemory, StepInputs};
use vln::env::{EpisodeSpec, NavEnv};
use vln::geometry::NUM_VIEWS;

use crate::error::{CosmoError, RUN_CONFIG};
use crate::model::NavModel;
use crate::ops;

use super::adapter::step_inputs;
use super::data::{vln_err, NavData, NavItem};
use super::rng::Rng;

/// Fraction of a panorama's views masked (at least one), as DUET's 15%.
pub const MASK_PROB: f64 = 0.15;

/// Views to mask in one panorama: each with probability [`MASK_PROB`], at
/// least one.
pub fn draw_masked_views(rng: &mut Rng) -> Vec<usize> {
    let mut v: Vec<usize> = (0..NUM_VIEWS)
        .filter(|_| rng.uniform() < MASK_PROB)
        .collect();
    if v.is_empty() {
        v.push(rng.below(NUM_VIEWS));
    }
    v
}

/// KL(softmax(target) || softmax(pred)) per row of [N, C] logits, averaged
/// over rows.
pub fn kl_to_soft_targets(pred_logits: Tensor<2>, target_logits: Tensor<2>) -> Tensor<1> {
    let n = pred_logits.dims()[0];
    let t = softmax(target_logits.clone(), 1);
    let log_t = log_softmax(target_logits, 1);
    let log_p = log_softmax(pred_logits, 1);
    (t * (log_t - log_p)).sum().div_scalar(n.max(1) as f64)
}

/// MRC loss of a batch and the share of masked views whose predicted top
/// class is the target's.
pub fn mrc_loss(
    nav: &NavModel,
    head: &Linear,
    data: &NavData,
    items: &[&NavItem],
    rng: &mut Rng,
    device: &Device,
) -> Result<(Tensor<1>, f64), CosmoError> {
    let classes = data.logit_dim();
    if classes == 0 {
        return Err(CosmoError::Config {
            file: RUN_CONFIG.into(),
            key: "pretrain.mrc".into(),
            detail: "MRC needs view features with class logits (synthetic logit_dim > 0, or a 768+1000 feature file)".into(),
        });
    }
    let specs: Vec<EpisodeSpec> = items
        .iter()
        .map(|it| {
            let k = rng.below(it.path.len());
            let mut s = data.spec(it);
            s.start = s.path[k].clone();
            s.path.drain(..k);
            s
        })
        .collect();
    let env = NavEnv::new(&data.conn, specs).map_err(vln_err)?;
    let mut memory = vec![EpisodeMemory::default(); env.len()];
    let max_step_id = nav.step_embedding.weight.dims()[0] - 1;
    let obs = env.observe();
    let (StepInputs { mut pano, map }, _) =
        step_inputs(data, nav.pano_order, &obs, &mut memory, 1, max_step_id)?;
    let (b, v, f) = (pano.batch, pano.tokens, pano.feat_dim);
    let mut rows = Vec::new();
    let mut targets = Vec::new();
    for (r, o) in obs.iter().enumerate() {
        let logits = data.view_logits(o.graph.scan(), o.vp)?;
        for view in draw_masked_views(rng) {
            let t = memory[r].token_of(o.map.current(), view);
            pano.feats[(r * v + t) * f..(r * v + t + 1) * f].fill(0.0);
            rows.push((r * (v + 1) + 1 + t) as i64);
            targets.extend_from_slice(&logits[view * classes..(view + 1) * classes]);
        }
    }
    drop(obs);
    let tokens: Vec<&[u32]> = items.iter().map(|it| it.tokens.as_slice()).collect();
    let mut state = nav.begin_episode(&text_batch(&tokens, data.specials.pad), device)?;
    let out = nav.step(&mut state, &pano, &map)?;
    let d = out.local_tokens.dims()[2];
    let n = rows.len();
    let picked = out.local_tokens.reshape([b * (v + 1), d]).select(
        0,
        Tensor::<1, Int>::from_data(TensorData::new(rows, [n]), device),
    );
    let pred = ops::linear(head, picked);
    let target = Tensor::<1>::from_data(TensorData::new(targets, [n * classes]), device)
        .reshape([n, classes]);
    let agree = pred
        .clone()
        .argmax(1)
        .equal(target.clone().argmax(1))
        .int()
        .sum()
        .into_scalar::<i64>() as f64;
    Ok((kl_to_soft_targets(pred, target), agree / n.max(1) as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kl_matches_a_hand_computed_value() {
        let device = crate::device::cpu();
        let p = Tensor::<1>::from_data(TensorData::new(vec![0.0f32, 0.0], [2]), &device)
            .reshape([1, 2]);
        let t = Tensor::<1>::from_data(TensorData::new(vec![(3f32).ln(), 0.0], [2]), &device)
            .reshape([1, 2]);
        // target (3/4, 1/4) against uniform: 3/4 ln(3/2) + 1/4 ln(1/2).
        let want = 0.75 * (1.5f64).ln() + 0.25 * (0.5f64).ln();
        let got = kl_to_soft_targets(p, t.clone()).into_scalar::<f32>() as f64;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        let zero = kl_to_soft_targets(t.clone(), t).into_scalar::<f32>();
        assert!(zero.abs() < 1e-6);
    }

    #[test]
    fn masks_at_least_one_view_and_about_fifteen_percent() {
        let mut rng = Rng::stream(3, 99, 0);
        let draws: Vec<Vec<usize>> = (0..2000).map(|_| draw_masked_views(&mut rng)).collect();
        assert!(draws
            .iter()
            .all(|d| !d.is_empty() && d.iter().all(|&v| v < NUM_VIEWS)));
        let mean = draws.iter().map(Vec::len).sum::<usize>() as f64 / 2000.0;
        assert!((mean - 0.15 * 36.0).abs() < 0.3, "{mean}");
    }
}
