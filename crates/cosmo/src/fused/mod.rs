//! Fused element-wise ops: LayerNorm over the last dim, exact GELU, SiLU,
//! softplus and softmax(x * scale + additive mask) over the last dim, each
//! one pass forward and one pass backward instead of a chain of composed ops
//! that each allocate a tensor. Beside them, the inference linear of
//! [`mod@linear`] (gemm without its weight copy, shared over two cores).
//!
//! f32 tensors on the CPU run the kernels of [`kernels`] ([`FusedBackend`],
//! for Flex and `Autodiff<Flex>` with hand-written backward passes), on the
//! GPU backend (the `gpu` feature) CubeCL kernels of the same maths. Other
//! dtypes (the f64 gradient checks), shapes the kernels do not cover and
//! LibTorch ([`crate::device`]) fall back to burn's composed ops, which are
//! also the test oracle.
//!
//! burn 0.22.1 itself has fused forward kernels for Flex (`layer_norm`,
//! `softmax`, `gelu` via libm's scalar erff), but under Autodiff only GELU
//! has its own backward: LayerNorm and softmax are differentiated through
//! their decomposition (about ten tensors per LayerNorm).
//!
//! The exp-based kernels (GELU, SiLU, softplus, softmax) return no
//! subnormals (they flush to 0 below 1e-30, gradients below f32's smallest
//! normal):
//! `simd::exp` clamps its input at -87.3, so without the flush a masked
//! softmax entry (logit -1e9) came out as ~1e-38 / sum, a subnormal, and
//! every matmul reading the probabilities (p @ V forward, dV and dp
//! backward) paid x86's per-operation microcode assist for them. That was
//! the 1.9x demo-size slowdown first seen with the fused softmax in
//! attention (matmul time up ~8x); it was not layout, allocation or
//! threading: the output is a fresh contiguous tensor like the composed one.

mod backend;
#[cfg(feature = "gpu")]
mod cube;
pub mod kernels;
pub mod linear;

pub use backend::{FusedBackend, FusedGradKernels};

use burn::backend::Dispatch;
use burn::module::{Content, DisplaySettings, ModuleDisplay};
use burn::nn::LayerNorm;
use burn::prelude::*;
use burn::tensor::{activation, DType};

fn f32s(ts: &[DType]) -> bool {
    ts.iter().all(|&d| d == DType::F32)
}

/// The fused kernels apply: f32 tensors on a backend with them (all but
/// LibTorch).
fn fusable<const D: usize>(x: &Tensor<D>, ts: &[DType]) -> bool {
    f32s(ts) && !crate::device::is_torch(&x.device())
}

/// The epsilon of a burn `LayerNorm`. The field is private in burn 0.22.1;
/// its display content is the one public view of it (formatted with `{}`,
/// which round-trips f64 exactly).
pub fn layer_norm_epsilon(ln: &LayerNorm) -> Option<f64> {
    ln.custom_content(Content::new(DisplaySettings::default()))?
        .attributes
        .into_iter()
        .find(|a| a.name == "epsilon")?
        .value
        .parse()
        .ok()
}

/// `ln.forward(x)`, fused where it applies (f32, with a bias).
pub fn layer_norm<const D: usize>(ln: &LayerNorm, x: Tensor<D>) -> Tensor<D> {
    let (Some(beta), Some(eps)) = (ln.beta.as_ref(), layer_norm_epsilon(ln)) else {
        return ln.forward(x);
    };
    let (gamma, beta) = (ln.gamma.val(), beta.val());
    if !fusable(&x, &[x.dtype(), gamma.dtype(), beta.dtype()]) || x.dims()[D - 1] != gamma.dims()[0]
    {
        return ln.forward(x);
    }
    Tensor::from_dispatch(Dispatch::fused_layer_norm(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        eps,
    ))
}

/// `layer.forward(x)`: at inference, f32 with a bias, without gemm's weight
/// copy (see [`mod@linear`]); otherwise (and under autodiff) burn's own.
pub fn linear<const D: usize>(layer: &burn::nn::Linear, x: Tensor<D>) -> Tensor<D> {
    let Some(bias) = layer.bias.as_ref() else {
        return layer.forward(x);
    };
    let (w, b) = (layer.weight.val(), bias.val());
    if !fusable(&x, &[x.dtype(), w.dtype(), b.dtype()]) || x.dims()[D - 1] != w.dims()[0] {
        return layer.forward(x);
    }
    Tensor::from_dispatch(Dispatch::fused_linear(
        x.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
    ))
}

/// Exact GELU, x Phi(x), as `burn::tensor::activation::gelu`.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !fusable(&x, &[x.dtype()]) {
        // Written out with erf rather than burn's gelu: on backends without
        // their own gelu_backward (the GPU's) burn differentiates the tanh
        // approximation (off by ~1e-3), while erf's backward is exact.
        let phi = x
            .clone()
            .div_scalar(std::f64::consts::SQRT_2)
            .erf()
            .add_scalar(1.0);
        return x * phi.mul_scalar(0.5);
    }
    Tensor::from_dispatch(Dispatch::fused_gelu(x.into_dispatch()))
}

/// SiLU, x sigmoid(x), as `burn::tensor::activation::silu`.
///
/// With [`softplus`], used by the Mamba blocks instead of burn's composed
/// ops (sigmoid and mul; exp, log1p and masks, each a tensor and libm's
/// scalar expf/log1pf). A/B, busy 2-core machine, medians of 3 alternating
/// runs, fused vs composed: demo fine-tuning 31.7 vs 26.6 samples/s,
/// pretraining 54.5 vs 50.3; paper-sized training step 1.42 vs 1.49 s,
/// navigation step b1 10.6 vs 11.5 ms, b8 55.3 vs 60.2 ms, text encoding
/// b8 46.5 vs 54.1 ms.
pub fn silu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !fusable(&x, &[x.dtype()]) {
        return activation::silu(x);
    }
    Tensor::from_dispatch(Dispatch::fused_silu(x.into_dispatch()))
}

/// ln(1 + exp(beta x)) / beta (x where beta x > 20), as
/// `burn::tensor::activation::softplus`.
pub fn softplus<const D: usize>(x: Tensor<D>, beta: f64) -> Tensor<D> {
    if !fusable(&x, &[x.dtype()]) || beta <= 0.0 {
        return activation::softplus(x, beta);
    }
    Tensor::from_dispatch(Dispatch::fused_softplus(x.into_dispatch(), beta))
}

/// softmax(x * scale + mask_add) over the last dim through the fused op (with
/// its hand-written backward) where it applies; `mask_add` broadcasts to x on
/// every dim but the last, which must match (else composed ops).
///
/// Attention uses it (`ops::masked_softmax`). Before the subnormal flush (see
/// the module docs) it halved demo-sized training throughput; with it, A/B
/// against [`composed_masked_softmax`] on the busy 2-core machine (medians
/// of 3 alternating runs): demo fine-tuning 26.0 vs 21.2 samples/s (12.6
/// unflushed), pretraining 48.0 vs 37.9 (17.7), paper-sized training step
/// 1.51 vs 1.56 s, navigation step b1 11.2 vs 12.6 ms (5 runs).
pub fn masked_softmax_fused<const D: usize>(
    x: Tensor<D>,
    scale: f64,
    mask_add: Tensor<D>,
) -> Tensor<D> {
    let (dx, dm) = (x.dims(), mask_add.dims());
    let fits = dm[D - 1] == dx[D - 1] && (0..D).all(|i| dm[i] == dx[i] || dm[i] == 1);
    if !fits || !fusable(&x, &[x.dtype(), mask_add.dtype()]) {
        return composed_masked_softmax(x, scale, mask_add);
    }
    Tensor::from_dispatch(Dispatch::fused_masked_softmax(
        x.into_dispatch(),
        mask_add.into_dispatch(),
        scale,
    ))
}

/// The composed form of [`masked_softmax_fused`] (fallback and test oracle).
pub fn composed_masked_softmax<const D: usize>(
    x: Tensor<D>,
    scale: f64,
    mask_add: Tensor<D>,
) -> Tensor<D> {
    activation::softmax(x.mul_scalar(scale) + mask_add, D - 1)
}
