//! Mixed precision, autocast-style (`run.precision`, `--precision`).
//!
//! With `f16` or `bf16`, the matrix products ([`crate::ops::linear`] and
//! [`crate::ops::matmul`]: every projection, the attention logits and
//! contexts, the heads) take their operands cast to the half type and give
//! f32 back. Everything else stays f32: the weights and the optimizer state
//! (master weights, so a checkpoint is the same file at any precision and
//! loads on any device), LayerNorm, softmax, the selective scan, the
//! activations and the losses. That is the split PyTorch's `torch.autocast`
//! makes, for the same reason: the products are where the time goes and
//! where the half types have hardware, the reductions and exponentials are
//! where their range and 8 or 11 bits of mantissa lose accuracy.
//!
//! f16 trains with a scaled loss (`crate::train::mixed`), so that small
//! gradients do not flush to zero in f16; bf16 has f32's range and needs
//! none. Backward needs no scope: burn records each cast, and a cast's
//! gradient is cast back.
//!
//! The precision is a scope of the calling thread ([`scope`]), as
//! PyTorch's autocast is: a run enters it on every thread that computes a
//! forward pass. Outside any scope it is f32, and the ops are exactly the
//! f32 ones.

use std::cell::Cell;
use std::fmt;
use std::str::FromStr;

use burn::prelude::*;
use burn::tensor::{DType, FloatDType};
use serde::{Deserialize, Serialize};

/// The type the matrix products compute in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Precision {
    /// Everything in f32.
    #[default]
    F32,
    /// Products in IEEE half (5 exponent bits, 10 mantissa bits; largest
    /// finite value 65504), with loss scaling when training.
    F16,
    /// Products in bfloat16 (f32's 8 exponent bits, 7 mantissa bits).
    Bf16,
}

/// What `--precision` and `run.precision` accept.
pub const SPELLINGS: &str = "f32, f16 or bf16";

impl Precision {
    /// The half type of the products; None for f32.
    pub fn half(self) -> Option<FloatDType> {
        match self {
            Precision::F32 => None,
            Precision::F16 => Some(FloatDType::F16),
            Precision::Bf16 => Some(FloatDType::BF16),
        }
    }

    /// Whether `device` computes in this precision's half type (burn's
    /// `supports_dtype`: bf16 on a Vulkan device, for one, is storage
    /// only, and computing in it gives the driver's garbage); the error
    /// says what it lacks and what to use instead.
    pub fn check(self, device: &Device) -> Result<(), String> {
        match self.half() {
            Some(h) if !device.supports_dtype(h) => {
                Err(format!(
                "precision {self}: the device has no {self} arithmetic (burn's supports_dtype); \
                 use {} or f32",
                if self == Precision::F16 { "bf16" } else { "f16" }
            ))
            }
            _ => Ok(()),
        }
    }
}

impl FromStr for Precision {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(Precision::F32),
            "f16" => Ok(Precision::F16),
            "bf16" => Ok(Precision::Bf16),
            _ => Err(format!("unknown precision `{s}`: expected {SPELLINGS}")),
        }
    }
}

impl TryFrom<String> for Precision {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Precision> for String {
    fn from(p: Precision) -> String {
        p.to_string()
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
            Precision::Bf16 => "bf16",
        })
    }
}

thread_local! {
    static CURRENT: Cell<Precision> = const { Cell::new(Precision::F32) };
}

/// The precision of this thread's innermost scope (f32 outside any).
pub fn current() -> Precision {
    CURRENT.with(Cell::get)
}

/// Enters `precision` on this thread until the returned guard drops, which
/// restores the one before (scopes nest; a panic unwinding through the
/// guard restores it too).
#[must_use = "the scope ends when the guard drops"]
pub fn scope(precision: Precision) -> Scope {
    Scope {
        before: CURRENT.with(|c| c.replace(precision)),
    }
}

/// The guard of [`scope`].
pub struct Scope {
    before: Precision,
}

impl Drop for Scope {
    fn drop(&mut self) {
        CURRENT.with(|c| c.set(self.before));
    }
}

/// The half type the scope casts `t` to, if any: f32 tensors under f16 or
/// bf16. Other dtypes (the f64 gradient checks) are left as they are.
pub(crate) fn half_for<const D: usize>(t: &Tensor<D>) -> Option<FloatDType> {
    current().half().filter(|_| t.dtype() == DType::F32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spellings_round_trip_and_a_typo_names_the_choices() {
        for p in [Precision::F32, Precision::F16, Precision::Bf16] {
            assert_eq!(p.to_string().parse::<Precision>(), Ok(p));
        }
        let err = "fp16".parse::<Precision>().unwrap_err();
        assert!(err.contains("`fp16`") && err.contains(SPELLINGS), "{err}");
    }

    #[test]
    fn scopes_nest_restore_on_unwind_and_stay_on_their_thread() {
        assert_eq!(current(), Precision::F32);
        {
            let _outer = scope(Precision::F16);
            {
                let _inner = scope(Precision::Bf16);
                assert_eq!(current(), Precision::Bf16);
                let other = std::thread::spawn(current).join().unwrap();
                assert_eq!(other, Precision::F32, "another thread's scope is its own");
            }
            assert_eq!(current(), Precision::F16);
            let unwound = std::panic::catch_unwind(|| {
                let _s = scope(Precision::Bf16);
                panic!("inside a scope");
            });
            assert!(unwound.is_err());
            assert_eq!(current(), Precision::F16, "the unwind restored the scope");
        }
        assert_eq!(current(), Precision::F32);
    }

    #[test]
    fn the_cpu_computes_in_both_half_types() {
        let cpu = crate::device::cpu();
        for p in [Precision::F32, Precision::F16, Precision::Bf16] {
            assert_eq!(p.check(&cpu), Ok(()), "{p}");
        }
    }
}
