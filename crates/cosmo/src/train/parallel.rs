//! Data-parallel training steps (`run.devices`, `--devices`): each step's
//! batch is split into one contiguous share per device, the shares run side
//! by side (one thread per device, each on a copy of the weights), and their
//! gradients are moved to the first device and averaged there, weighted by
//! the samples each share consumed. The first device holds the model and
//! the optimizer; the trainer clips and steps once, as with one device.
//!
//! Each share normalises its loss over its own rows, as a data-parallel
//! DUET run does on each GPU, so a batch split over K devices is not the
//! same step as the whole batch on one. With one device nothing is split,
//! copied or weighted: the step is exactly the single-device one.
//!
//! burn 0.22's all-reduce exists only for CUDA (NCCL); this works on every
//! backend, at the cost of one gradient copy per extra device and step.

use std::ops::Range;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use serde_json::{Map, Value};

use super::mixed::StepPrecision;
use super::rng::{burn_rng_lock, purpose, Rng};
use super::trainer::StepInfo;
use crate::error::CosmoError;

/// One device's share of a step: which rows of the batch it takes and
/// where it computes.
pub struct Shard<'a> {
    pub index: usize,
    pub count: usize,
    pub device: &'a Device,
}

impl Shard<'_> {
    /// Rows `index * n / count .. (index + 1) * n / count` of an n-row batch.
    pub fn range(&self, n: usize) -> Range<usize> {
        self.index * n / self.count..(self.index + 1) * n / self.count
    }

    /// This share of the batch `all`.
    pub fn take<T>(&self, all: Vec<T>) -> Vec<T> {
        let r = self.range(all.len());
        all.into_iter().skip(r.start).take(r.len()).collect()
    }
}

/// What a step gives the trainer: its loss, its gradients on the first
/// device, and what its shares reported (merged by [`merge_info`]).
pub struct StepOutput {
    pub loss: f64,
    pub grads: GradientsParams,
    pub info: StepInfo,
}

/// The seed of share `index`'s streams: share 0 uses the run's own, so a
/// run on one device draws exactly what it always drew.
fn shard_seed(seed: u64, index: usize) -> u64 {
    if index == 0 {
        seed
    } else {
        Rng::stream(seed, purpose::SHARD, index as u64).next_u64()
    }
}

/// One share's loss and gradients, on `replica`, a copy of the weights on
/// the share's device (the model itself for share 0): the forward pass in
/// `at`'s precision scope, the gradients those of the loss times
/// `at.loss_scale` (the loss returned is unscaled).
fn run_shard<M, S>(
    replica: &M,
    step: u64,
    seed: u64,
    shard: &Shard<'_>,
    dropout: bool,
    at: StepPrecision,
    step_fn: &S,
) -> Result<(f64, GradientsParams, StepInfo), CosmoError>
where
    M: Module,
    S: Fn(&M, u64, &Shard<'_>, &mut Rng) -> Result<(Tensor<1>, StepInfo), CosmoError>,
{
    let seed = shard_seed(seed, shard.index);
    // Dropout masks come from a generator the devices of one backend share:
    // shares that draw them hold its lock for their whole forward pass (and
    // so run one after another), else their masks would depend on timing.
    let held = {
        let lock = burn_rng_lock();
        shard
            .device
            .seed(Rng::stream(seed, purpose::DROPOUT, step).next_u64());
        dropout.then_some(lock)
    };
    let mut rng = Rng::stream(seed, purpose::SAMPLE, step);
    let scope = crate::precision::scope(at.precision);
    let (mut loss, info) = step_fn(replica, step, shard, &mut rng)?;
    drop((held, scope));
    if shard.index == 0 && super::failpoint::fires("loss-nan") {
        loss = loss.mul_scalar(f32::NAN);
    }
    let value = loss.clone().into_scalar::<f32>() as f64;
    let mut scale = at.loss_scale;
    // Keyed on the type, not on the scale: halvings pass through 1.
    let f16 = at.precision == crate::precision::Precision::F16;
    if f16 && shard.index == 0 && super::failpoint::fires("f16-overflow") {
        scale *= 1e30;
    }
    if scale != 1.0 {
        loss = loss.mul_scalar(scale);
    }
    let grads = GradientsParams::from_grads(loss.backward(), replica);
    Ok((value, grads, info))
}

/// Runs step `step` over `devices` (at least one; the first holds `model`);
/// see the module docs. `dropout`: whether the model draws dropout masks;
/// `at`: the precision of the forward passes and the loss scale of the
/// gradients.
pub fn step_on<M, S>(
    model: &M,
    step: u64,
    seed: u64,
    devices: &[Device],
    dropout: bool,
    at: StepPrecision,
    step_fn: &S,
) -> Result<StepOutput, CosmoError>
where
    M: Module,
    S: Fn(&M, u64, &Shard<'_>, &mut Rng) -> Result<(Tensor<1>, StepInfo), CosmoError> + Sync,
{
    let count = devices.len();
    let shard = |index| Shard {
        index,
        count,
        device: &devices[index],
    };
    if count == 1 {
        let (loss, grads, info) = run_shard(model, step, seed, &shard(0), dropout, at, step_fn)?;
        return Ok(StepOutput { loss, grads, info });
    }
    let main = &devices[0];
    let parts: Vec<Result<(f64, GradientsParams, StepInfo), CosmoError>> =
        std::thread::scope(|scope| {
            let others: Vec<_> = (1..count)
                .map(|k| {
                    let replica = model.clone().fork(&devices[k]);
                    let sh = shard(k);
                    scope.spawn(move || {
                        run_shard(&replica, step, seed, &sh, dropout, at, step_fn)
                            .map(|(l, g, i)| (l, g.to_device(main, &replica), i))
                    })
                })
                .collect();
            let first = run_shard(model, step, seed, &shard(0), dropout, at, step_fn);
            std::iter::once(first)
                .chain(others.into_iter().map(|h| {
                    h.join()
                        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
                }))
                .collect()
        });
    let parts = parts.into_iter().collect::<Result<Vec<_>, _>>()?;
    let total: usize = parts.iter().map(|(_, _, i)| i.samples).sum();
    let weights: Vec<f64> = parts
        .iter()
        .map(|(_, _, i)| i.samples as f64 / total.max(1) as f64)
        .collect();
    let loss = parts.iter().zip(&weights).map(|((l, _, _), w)| l * w).sum();
    let mut grads = Vec::with_capacity(count);
    let mut infos = Vec::with_capacity(count);
    for ((_, g, i), w) in parts.into_iter().zip(weights) {
        grads.push((g, w));
        infos.push(i);
    }
    Ok(StepOutput {
        loss,
        grads: weighted_sum(model, grads),
        info: merge_info(infos),
    })
}

/// Σ w_k g_k per parameter of `model`; a share without a gradient for a
/// parameter (its loss never reached it) counts as zero there.
pub fn weighted_sum<M: Module>(model: &M, parts: Vec<(GradientsParams, f64)>) -> GradientsParams {
    struct Sum {
        parts: Vec<(GradientsParams, f64)>,
        out: GradientsParams,
    }
    impl ModuleVisitor for Sum {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let sum = self
                .parts
                .iter_mut()
                .filter_map(|(g, w)| g.remove::<D>(p.id).map(|t| t.mul_scalar(*w)))
                .reduce(|a, b| a + b);
            if let Some(s) = sum {
                self.out.register::<D>(p.id, s);
            }
        }
    }
    let mut v = Sum {
        parts,
        out: GradientsParams::new(),
    };
    model.visit(&mut v);
    v.out
}

/// The shares' reports as one: samples add up; of the fields, integers are
/// counts and add up, other numbers are rates and are averaged weighted by
/// samples, and anything else (the task's name) is the first share's.
pub fn merge_info(infos: Vec<StepInfo>) -> StepInfo {
    let samples: usize = infos.iter().map(|i| i.samples).sum();
    let mut fields = Map::new();
    let mut rates: Vec<(String, f64)> = Vec::new();
    for info in &infos {
        let w = info.samples as f64 / samples.max(1) as f64;
        for (k, v) in &info.fields {
            match v {
                Value::Number(n) if n.is_u64() => {
                    let before = fields.get(k).and_then(Value::as_u64).unwrap_or(0);
                    fields.insert(k.clone(), Value::from(before + n.as_u64().unwrap_or(0)));
                }
                // JSON writes a NaN rate as null: it stays NaN here.
                Value::Number(_) | Value::Null => {
                    let x = w * v.as_f64().unwrap_or(f64::NAN);
                    match rates.iter_mut().find(|(name, _)| name == k) {
                        Some((_, r)) => *r += x,
                        None => rates.push((k.clone(), x)),
                    }
                }
                _ => {
                    fields.entry(k.clone()).or_insert_with(|| v.clone());
                }
            }
        }
    }
    for (k, r) in rates {
        fields.insert(k, serde_json::json!(r));
    }
    StepInfo { samples, fields }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn shares_cover_the_batch_in_order_without_overlap() {
        let device = crate::device::cpu();
        for n in [2usize, 3, 8, 9] {
            for count in 1..=n.min(4) {
                let rows: Vec<usize> = (0..count)
                    .flat_map(|index| {
                        Shard {
                            index,
                            count,
                            device: &device,
                        }
                        .take((0..n).collect())
                    })
                    .collect();
                assert_eq!(rows, (0..n).collect::<Vec<_>>(), "n {n} count {count}");
            }
        }
    }

    #[test]
    fn counts_add_up_and_rates_are_weighted_by_samples() {
        let info = |samples, acc: f64, targets: u64| {
            let mut fields = Map::new();
            fields.insert("task".into(), json!("sap"));
            fields.insert("sap_acc".into(), json!(acc));
            fields.insert("og_targets".into(), json!(targets));
            StepInfo { samples, fields }
        };
        let m = merge_info(vec![info(3, 1.0, 2), info(1, 0.0, 5)]);
        assert_eq!(m.samples, 4);
        assert_eq!(m.fields["task"], json!("sap"));
        assert_eq!(m.fields["og_targets"], json!(7));
        assert!((m.fields["sap_acc"].as_f64().unwrap() - 0.75).abs() < 1e-12);
        // A rate that is NaN in one share (null in JSON) stays NaN, which
        // JSON writes as null, whichever share it came from.
        for infos in [
            vec![info(1, f64::NAN, 0), info(1, 1.0, 0)],
            vec![info(1, 1.0, 0), info(1, f64::NAN, 0)],
        ] {
            assert_eq!(merge_info(infos).fields["sap_acc"], Value::Null);
        }
    }
}
