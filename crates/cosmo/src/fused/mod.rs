//! Fused element-wise ops: LayerNorm over the last dim, exact GELU and
//! softmax(x * scale + additive mask) over the last dim, each one pass
//! forward and one pass backward instead of a chain of composed ops that
//! each allocate a tensor.
//!
//! f32 tensors run the CPU kernels of [`kernels`] ([`FusedBackend`], for Flex
//! and Autodiff<Flex> with hand-written backward passes); other dtypes (the
//! f64 gradient checks) and shapes the kernels do not cover fall back to
//! burn's composed ops, which are also the test oracle.
//!
//! burn 0.22.1 itself has fused forward kernels for Flex (`layer_norm`,
//! `softmax`, `gelu` via libm's scalar erff), but under Autodiff only GELU
//! has its own backward: LayerNorm and softmax are differentiated through
//! their decomposition (about ten tensors per LayerNorm).

mod backend;
pub mod kernels;

pub use backend::{FusedBackend, FusedGradKernels};

use burn::backend::Dispatch;
use burn::module::{Content, DisplaySettings, ModuleDisplay};
use burn::nn::LayerNorm;
use burn::prelude::*;
use burn::tensor::{activation, DType};

fn f32s(ts: &[DType]) -> bool {
    ts.iter().all(|&d| d == DType::F32)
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
    if !f32s(&[x.dtype(), gamma.dtype(), beta.dtype()]) || x.dims()[D - 1] != gamma.dims()[0] {
        return ln.forward(x);
    }
    Tensor::from_dispatch(Dispatch::fused_layer_norm(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        eps,
    ))
}

/// Exact GELU, x Phi(x), as `burn::tensor::activation::gelu`.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !f32s(&[x.dtype()]) {
        return activation::gelu(x);
    }
    Tensor::from_dispatch(Dispatch::fused_gelu(x.into_dispatch()))
}

/// softmax(x * scale + mask_add) over the last dim through the fused op (with
/// its hand-written backward) where it applies; `mask_add` broadcasts to x on
/// every dim but the last, which must match (else composed ops).
///
/// Not used by the networks yet: wired into attention, it made a demo-sized
/// fine-tuning run (D = 64, 4 heads) 1.9x slower overall, with matmul time
/// up about 8x for a reason not yet found, while it saved 6-9% of a
/// paper-sized training step. Attention uses [`composed_masked_softmax`]
/// until that is understood; this stays, tested, for the fused attention
/// kernel that is the next step.
pub fn masked_softmax_fused<const D: usize>(
    x: Tensor<D>,
    scale: f64,
    mask_add: Tensor<D>,
) -> Tensor<D> {
    let (dx, dm) = (x.dims(), mask_add.dims());
    let fits = dm[D - 1] == dx[D - 1] && (0..D).all(|i| dm[i] == dx[i] || dm[i] == 1);
    if !fits || !f32s(&[x.dtype(), mask_add.dtype()]) {
        return composed_masked_softmax(x, scale, mask_add);
    }
    Tensor::from_dispatch(Dispatch::fused_masked_softmax(
        x.into_dispatch(),
        mask_add.into_dispatch(),
        scale,
    ))
}

/// The composed form of [`masked_softmax`] (fallback and test oracle).
pub fn composed_masked_softmax<const D: usize>(
    x: Tensor<D>,
    scale: f64,
    mask_add: Tensor<D>,
) -> Tensor<D> {
    activation::softmax(x.mul_scalar(scale) + mask_add, D - 1)
}
