//! Pretraining tasks (DESIGN §6): MLM on the text encoder, SAP (action
//! prediction along ground-truth prefixes, every prefix of a path scored in
//! one teacher-forced pass), MRC on masked views when the features carry
//! class logits (see [`super::mrc`]), and OG for REVERIE (object
//! grounding at the end of a teacher-forced walk along the annotated path).
//! One task per step, drawn by the mix ratios.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use vln::batch::text_batch;

use crate::error::CosmoError;
use crate::model::NavModel;
use crate::ops;

use super::data::{NavData, NavItem};
use super::rng::Rng;
use super::rollout::{rollout, rollout_og, Feedback, OgLoss};
use super::runconfig::PretrainSection;
use super::vocab::Specials;

/// The navigation model plus the heads only pretraining uses.
#[derive(Module, Debug)]
pub struct PretrainModel {
    pub nav: NavModel,
    /// Hidden -> vocabulary logits over the text encoder's outputs.
    pub mlm: Linear,
    /// Hidden -> view class logits (MRC), when MRC is in the mix.
    pub mrc: Option<Linear>,
}

impl PretrainModel {
    /// `mrc_classes` > 0 adds the MRC head.
    pub fn new(
        nav: NavModel,
        hidden: usize,
        vocab: usize,
        mrc_classes: usize,
        device: &Device,
    ) -> Self {
        PretrainModel {
            nav,
            mlm: LinearConfig::new(hidden, vocab).init(device),
            mrc: (mrc_classes > 0).then(|| LinearConfig::new(hidden, mrc_classes).init(device)),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PretrainTask {
    Mlm,
    Sap,
    Og,
    Mrc,
}

impl PretrainTask {
    pub fn name(self) -> &'static str {
        match self {
            PretrainTask::Mlm => "mlm",
            PretrainTask::Sap => "sap",
            PretrainTask::Og => "og",
            PretrainTask::Mrc => "mrc",
        }
    }
}

/// The task of a step, by mix ratio (OG and MRC last, so mixes without
/// them draw as before).
pub fn draw_task(cfg: &PretrainSection, rng: &mut Rng) -> PretrainTask {
    // The mix is checked positive when the preset is read; MLM otherwise.
    match rng.weighted(&cfg.mix()).unwrap_or(0) {
        0 => PretrainTask::Mlm,
        1 => PretrainTask::Sap,
        2 => PretrainTask::Og,
        _ => PretrainTask::Mrc,
    }
}

/// `logit_dim`: width of the features' class logits (MRC needs them).
pub fn check_tasks(cfg: &PretrainSection, file: &str, logit_dim: usize) -> Result<(), CosmoError> {
    if cfg.mrc > 0.0 && logit_dim == 0 {
        return Err(CosmoError::Config {
            file: file.into(),
            key: "pretrain.mrc".into(),
            detail: "MRC needs view features with class logits (synthetic `data.synth.logit_dim` > 0, or a 768+1000 feature file): set it to 0 or use such features".into(),
        });
    }
    if cfg.mix().iter().sum::<f64>() <= 0.0 {
        return Err(CosmoError::Config {
            file: file.into(),
            key: "pretrain".into(),
            detail: "mlm, sap, og or mrc needs a positive ratio".into(),
        });
    }
    Ok(())
}

/// BERT masking: 15% of the word tokens (at least one), of which 80% become
/// `[MASK]`, 10% a random word (ids `sp.first_word..vocab`), 10% stay;
/// returns (inputs, labels or -1).
pub fn mask_tokens(
    tokens: &[u32],
    vocab: usize,
    sp: Specials,
    rng: &mut Rng,
) -> (Vec<u32>, Vec<i64>) {
    let words: Vec<usize> = (0..tokens.len())
        .filter(|&i| !sp.is_marker(tokens[i]))
        .collect();
    let mut chosen: Vec<usize> = words
        .iter()
        .copied()
        .filter(|_| rng.uniform() < 0.15)
        .collect();
    if chosen.is_empty() && !words.is_empty() {
        chosen.push(words[rng.below(words.len())]);
    }
    let mut inputs = tokens.to_vec();
    let mut labels = vec![-1i64; tokens.len()];
    for i in chosen {
        labels[i] = tokens[i] as i64;
        let u = rng.uniform();
        if u < 0.8 {
            inputs[i] = sp.mask;
        } else if u < 0.9 {
            let first = sp.first_word as usize;
            inputs[i] = (first + rng.below(vocab.saturating_sub(first).max(1))) as u32;
        }
    }
    (inputs, labels)
}

/// MLM loss of a batch: mean cross-entropy over the masked positions.
pub fn mlm_loss(
    model: &PretrainModel,
    items: &[&NavItem],
    vocab: usize,
    sp: Specials,
    rng: &mut Rng,
    device: &Device,
) -> Tensor<1> {
    let masked: Vec<(Vec<u32>, Vec<i64>)> = items
        .iter()
        .map(|it| mask_tokens(&it.tokens, vocab, sp, rng))
        .collect();
    let inputs: Vec<&[u32]> = masked.iter().map(|(i, _)| i.as_slice()).collect();
    let text = text_batch(&inputs, sp.pad);
    let (b, l) = (text.batch, text.len);
    let mut labels = vec![0i64; b * l];
    let mut weights = vec![0f32; b * l];
    let n: usize = masked
        .iter()
        .map(|(_, lab)| lab.iter().filter(|x| **x >= 0).count())
        .sum();
    for (r, (_, lab)) in masked.iter().enumerate() {
        for (k, &y) in lab.iter().enumerate() {
            if y >= 0 {
                labels[r * l + k] = y;
                weights[r * l + k] = 1.0 / n.max(1) as f32;
            }
        }
    }
    let ids = Tensor::<1, Int>::from_data(TensorData::new(text.ids.clone(), [b * l]), device)
        .reshape([b, l]);
    let mask = Tensor::<1, Bool>::from_data(TensorData::new(text.mask.clone(), [b * l]), device)
        .reshape([b, l]);
    let enc = model.nav.text.forward(ids, &mask);
    let logits = ops::linear(&model.mlm, enc).reshape([b * l, vocab]);
    let y =
        Tensor::<1, Int>::from_data(TensorData::new(labels, [b * l]), device).reshape([b * l, 1]);
    let w = Tensor::<1>::from_data(TensorData::new(weights, [b * l]), device);
    (log_softmax(logits, 1).gather(1, y).reshape([b * l]).neg() * w).sum()
}

/// A copy of `item` whose teacher-forced walk first takes a detour, with
/// probability `share`: to a viewpoint of its house off the ground-truth
/// path, drawn uniformly among those reachable from the start (DUET's SAP
/// `neg_others` draws). The rollout labels every step with the expert's
/// action toward the goal, so these walks teach the way back to the path,
/// which on-path prefixes never show. `share = 0` draws nothing.
pub fn with_detour(data: &NavData, item: &NavItem, share: f64, rng: &mut Rng) -> NavItem {
    let mut out = item.clone();
    if share <= 0.0 || rng.uniform() >= share {
        return out;
    }
    let g = &data.graphs[&item.scan];
    let start = item.path[0];
    let off_path: Vec<usize> = (0..g.len())
        .filter(|v| !item.path.contains(v) && g.distance(start, *v).is_finite())
        .collect();
    if !off_path.is_empty() {
        out.detour = Some(off_path[rng.below(off_path.len())]);
    }
    out
}

/// SAP loss: teacher-forced rollout along the expert (= shortest, as the
/// synthetic paths are) route, every step's action scored; a `detours`
/// share of the items first walk off the path ([`with_detour`]).
pub fn sap_loss(
    model: &PretrainModel,
    data: &NavData,
    items: &[&NavItem],
    max_actions: usize,
    detours: f64,
    rng: &mut Rng,
    device: &Device,
) -> Result<(Tensor<1>, f64), CosmoError> {
    let drawn: Vec<NavItem> = items
        .iter()
        .map(|it| with_detour(data, it, detours, rng))
        .collect();
    let drawn: Vec<&NavItem> = drawn.iter().collect();
    let r = rollout(
        &model.nav,
        data,
        &drawn,
        Feedback::Teacher,
        max_actions,
        rng,
        device,
    )?;
    let acc = r.agree as f64 / r.decisions.max(1) as f64;
    Ok((
        r.loss.unwrap_or_else(|| Tensor::<1>::zeros([1], device)),
        acc,
    ))
}

/// OG loss: a teacher-forced walk to the path's end (REVERIE items as
/// [`super::reverie::along_path`] sets them), the target's cross-entropy
/// over the final viewpoint's objects; returns it with the accuracy.
pub fn og_loss(
    model: &PretrainModel,
    data: &NavData,
    items: &[&NavItem],
    max_actions: usize,
    rng: &mut Rng,
    device: &Device,
) -> Result<(Tensor<1>, f64), CosmoError> {
    let r = rollout_og(
        &model.nav,
        data,
        items,
        Feedback::Teacher,
        max_actions,
        OgLoss::AtStop,
        rng,
        device,
    )?;
    let acc = r.og_correct as f64 / r.og_targets.max(1) as f64;
    Ok((
        r.og_loss.unwrap_or_else(|| Tensor::<1>::zeros([1], device)),
        acc,
    ))
}
