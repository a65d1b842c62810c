//! Learning-rate schedule (linear warmup, then linear decay to zero, as
//! DUET's `get_linear_schedule_with_warmup`), AdamW, and clipping by the
//! global gradient norm (torch's `clip_grad_norm_`; burn's own clipping works
//! per tensor).

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use super::runconfig::OptimSection;

/// Learning rate at 0-based step `step` of `total`.
pub fn lr_at(o: &OptimSection, step: u64, total: u64) -> f64 {
    if o.warmup > 0 && step < o.warmup {
        return o.lr * (step + 1) as f64 / o.warmup as f64;
    }
    let rest = total.saturating_sub(o.warmup).max(1);
    let done = step.saturating_sub(o.warmup);
    o.lr * (1.0 - done as f64 / rest as f64).max(0.0)
}

pub fn adamw(o: &OptimSection) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(o.weight_decay as f32)
        .with_epsilon(1e-6)
        .init()
}

/// Ids of the float parameters in visiting order.
pub fn param_ids<M: Module>(m: &M) -> Vec<(ParamId, usize)> {
    struct V(Vec<(ParamId, usize)>);
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0.push((p.id, D));
        }
    }
    let mut v = V(Vec::new());
    m.visit(&mut v);
    v.0
}

/// Draws every lazily initialised parameter now. burn initialises a
/// parameter at its first use, so without this the initial weights would
/// come from whatever seed the random generator holds at the first forward
/// pass (for runs side by side: another thread's).
pub fn materialize<M: Module>(m: &M) {
    struct V;
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let _ = p.val();
        }
    }
    m.visit(&mut V);
}

fn norm_sq_of<const D: usize>(g: &GradientsParams, id: ParamId) -> Option<Tensor<1>> {
    g.get::<D>(id).map(|t| t.square().sum())
}

fn scale<const D: usize>(g: &mut GradientsParams, id: ParamId, f: f64) {
    if let Some(t) = g.remove::<D>(id) {
        g.register::<D>(id, t.mul_scalar(f));
    }
}

/// Divides all gradients by `loss_scale` (the factor the loss was
/// multiplied by before backward; 1 without one) and scales them so that
/// their global L2 norm is at most `max_norm` (no clipping for
/// `max_norm <= 0`), one pass for both; returns the unscaled norm before
/// clipping (not finite where a gradient is not).
pub fn clip_global_norm<M: Module>(
    model: &M,
    grads: &mut GradientsParams,
    max_norm: f64,
    loss_scale: f64,
) -> f64 {
    let ids = param_ids(model);
    let squares: Vec<Tensor<1>> = ids
        .iter()
        .filter_map(|(id, rank)| match rank {
            1 => norm_sq_of::<1>(grads, *id),
            2 => norm_sq_of::<2>(grads, *id),
            3 => norm_sq_of::<3>(grads, *id),
            4 => norm_sq_of::<4>(grads, *id),
            _ => None,
        })
        .collect();
    // One read of the device for all parameters (on a GPU each read is a
    // sync), summed in f64 in parameter order.
    let total: f64 = if squares.is_empty() {
        0.0
    } else {
        Tensor::cat(squares, 0)
            .into_data()
            .iter::<f32>()
            .map(f64::from)
            .sum()
    };
    let norm = total.sqrt() / loss_scale;
    let clip = if max_norm > 0.0 && norm > max_norm {
        max_norm / (norm + 1e-6)
    } else {
        1.0
    };
    let f = clip / loss_scale;
    if f != 1.0 && norm.is_finite() {
        for (id, rank) in &ids {
            match rank {
                1 => scale::<1>(grads, *id, f),
                2 => scale::<2>(grads, *id, f),
                3 => scale::<3>(grads, *id, f),
                4 => scale::<4>(grads, *id, f),
                _ => {}
            }
        }
    }
    norm
}
