//! Mixed-precision training (`run.precision`, see [`crate::precision`]):
//! the dynamic loss scale of f16.
//!
//! An f16 gradient below 6e-8 is zero, and a product's backward in f16 sees
//! gradients of the loss's size divided by the batch and the sequence. The
//! trainer backpropagates `loss * scale` and divides the gradients by
//! `scale` before clipping (in f32: the weights' gradients are f32). A
//! step whose gradients overflowed (an infinite or NaN norm from a finite
//! loss) is skipped and the scale halved; after [`GROWTH_INTERVAL`] good
//! steps in a row it doubles. These are the rules and constants of
//! PyTorch's `torch.amp.GradScaler`. The scale is trainer state: a
//! checkpoint keeps it, so a resumed f16 run goes on exactly.

use serde::{Deserialize, Serialize};

use crate::precision::Precision;

/// The first scale, 2^16.
pub const INITIAL_SCALE: f64 = 65536.0;
/// Good steps in a row before the scale doubles.
pub const GROWTH_INTERVAL: u64 = 2000;
/// Overflowed steps in a row after which the run has diverged rather than
/// met a scale too high: 24 halvings take 2^16 to 2^-8.
pub const MAX_OVERFLOWS_IN_A_ROW: u64 = 24;

#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LossScale {
    pub scale: f64,
    /// Good steps since the scale last changed.
    pub good_steps: u64,
}

impl Default for LossScale {
    fn default() -> Self {
        LossScale {
            scale: INITIAL_SCALE,
            good_steps: 0,
        }
    }
}

impl LossScale {
    /// The scale a run at `precision` starts with: f16's alone has one.
    pub fn for_precision(precision: Precision) -> Option<LossScale> {
        (precision == Precision::F16).then(LossScale::default)
    }

    /// After a step: its gradients were finite, or they overflowed.
    pub fn update(&mut self, finite: bool) {
        if finite {
            self.good_steps += 1;
            if self.good_steps >= GROWTH_INTERVAL {
                self.scale *= 2.0;
                self.good_steps = 0;
            }
        } else {
            self.scale *= 0.5;
            self.good_steps = 0;
        }
    }
}

/// How a step computes: the precision scope of its forward passes and the
/// factor its loss is multiplied by before backward (1 but under f16).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepPrecision {
    pub precision: Precision,
    pub loss_scale: f64,
}

impl StepPrecision {
    /// f32 throughout, the loss unscaled.
    pub const F32: StepPrecision = StepPrecision {
        precision: Precision::F32,
        loss_scale: 1.0,
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overflows_halve_the_scale_and_good_runs_double_it() {
        let mut s = LossScale::for_precision(Precision::F16).unwrap();
        assert_eq!(s.scale, 65536.0);
        s.update(false);
        s.update(false);
        assert_eq!(
            s,
            LossScale {
                scale: 16384.0,
                good_steps: 0
            }
        );
        for _ in 0..GROWTH_INTERVAL - 1 {
            s.update(true);
        }
        assert_eq!(s.scale, 16384.0, "not yet");
        s.update(false);
        for _ in 0..GROWTH_INTERVAL - 1 {
            s.update(true);
        }
        assert_eq!(s.scale, 8192.0, "the overflow restarted the count");
        s.update(true);
        assert_eq!(
            s,
            LossScale {
                scale: 16384.0,
                good_steps: 0
            }
        );
        assert_eq!(LossScale::for_precision(Precision::Bf16), None);
        assert_eq!(LossScale::for_precision(Precision::F32), None);
    }
}
