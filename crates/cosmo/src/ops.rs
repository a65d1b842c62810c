//! Tensor ops the blocks share, each adding its multiply-accumulates to
//! [`crate::cost`] from the shapes it runs on. The two matrix products,
//! [`linear`] and [`matmul`], compute in the half type of the thread's
//! [`crate::precision`] scope, if any.

use burn::nn::{LayerNorm, Linear};
use burn::prelude::*;

/// Additive value for masked attention logits and action scores: large enough
/// that exp() underflows to exactly 0, finite so that 0 * masked stays 0.
pub const MASKED: f32 = -1.0e9;

/// `linear` that counts rows x d_in x d_out MACs. Under a half precision
/// scope the product is x and the weight cast to the half type, the bias
/// added in f32 after it.
pub fn linear<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    let [d_in, d_out] = layer.weight.dims();
    let rows = x.shape().num_elements() / d_in.max(1);
    crate::cost::add((rows * d_in * d_out) as u64);
    let Some(h) = crate::precision::half_for(&x) else {
        return crate::fused::linear(layer, x);
    };
    // One product over all rows, as [rows, d_in] x [d_in, d_out]: its weight
    // gradient is then one sum over every row, rounded once, not a sum
    // over batches of per-batch products each rounded to the half type.
    let mut out = x.dims();
    out[D - 1] = d_out;
    let dtype = x.dtype();
    let x2: Tensor<2> = x.reshape([rows, d_in]);
    let y2 = x2.cast(h).matmul(layer.weight.val().cast(h)).cast(dtype);
    let y: Tensor<D> = y2.reshape(out);
    match &layer.bias {
        Some(b) => y + b.val().unsqueeze(),
        None => y,
    }
}

/// Batched matmul [.., m, k] x [.., k, n] that counts m*k*n per batch; in
/// the half type of a precision scope, the result f32.
pub fn matmul<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> Tensor<D> {
    let da = a.dims();
    let n = b.dims()[D - 1];
    let batch: usize = da[..D - 2].iter().product();
    crate::cost::add((batch * da[D - 2] * da[D - 1] * n) as u64);
    match crate::precision::half_for(&a) {
        Some(h) => {
            let dtype = a.dtype();
            a.cast(h).matmul(b.cast(h)).cast(dtype)
        }
        None => a.matmul(b),
    }
}

/// Depthwise causal convolution over time: x `[B,T,E]`, w `[E,K]`, bias `[E]`:
/// y_t = bias + sum_k `w[k]` * x_(t-K+1+k), zeros before the start.
pub fn causal_conv1d(x: Tensor<3>, w: Tensor<2>, bias: Tensor<1>) -> Tensor<3> {
    let [b, t, e] = x.dims();
    let k = w.dims()[1];
    crate::cost::add((b * t * e * k) as u64);
    let pad = Tensor::<3>::zeros([b, k - 1, e], &x.device());
    let xp = Tensor::cat(vec![pad, x], 1);
    let mut y = bias.reshape([1, 1, e]).expand([b, t, e]);
    for j in 0..k {
        let wj = w.clone().narrow(1, j, 1).reshape([1, 1, e]);
        y = y + xp.clone().narrow(1, j, t) * wj;
    }
    y
}

/// Selective scan y `[B,T,E]` (see [`crate::scan`]); counts 3 MACs per (t, e, n):
/// delta*A, delta*B*u and C.h.
pub fn selective_scan(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
) -> Tensor<3> {
    let [bs, t, e] = u.dims();
    let n = a.dims()[1];
    crate::cost::add((3 * bs * t * e * n) as u64);
    crate::scan::selective_scan(u, delta, a, b, c, d)
}

/// Final state h_T `[B,E,N]` of the scan; counts 2 MACs per (t, e, n).
pub fn selective_scan_final_state(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
) -> Tensor<3> {
    let [bs, t, e] = u.dims();
    let n = a.dims()[1];
    crate::cost::add((2 * bs * t * e * n) as u64);
    crate::scan::selective_scan_final_state(u, delta, a, b)
}

/// Mean over dim 1 of x `[B,S,D]` restricted to mask `[B,S]` (true = valid).
pub fn masked_mean(x: Tensor<3>, mask: Tensor<2, Bool>) -> Tensor<2> {
    let m = mask.float().unsqueeze_dim::<3>(2);
    let count = m.clone().sum_dim(1).clamp_min(1.0);
    (x * m).sum_dim(1).div(count).squeeze_dim::<2>(1)
}

/// Exact (erf) GELU; fused for f32 (see [`crate::fused`]).
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    crate::fused::gelu(x)
}

/// `ln.forward(x)` over the last dim; fused for f32 (see [`crate::fused`]).
pub fn layer_norm<const D: usize>(ln: &LayerNorm, x: Tensor<D>) -> Tensor<D> {
    crate::fused::layer_norm(ln, x)
}

/// softmax(logits * scale + mask_add) over the last dim, mask_add
/// broadcasting on the other dims, through the fused kernel
/// (`crate::fused::masked_softmax_fused`, hand-written backward; its
/// masked entries are exact zeros, not the subnormals that once made the
/// following matmuls 8x slower; figures there).
pub fn masked_softmax<const D: usize>(
    logits: Tensor<D>,
    scale: f64,
    mask_add: Tensor<D>,
) -> Tensor<D> {
    crate::fused::masked_softmax_fused(logits, scale, mask_add)
}
