//! Step layouts for the scans, built from prefix masks with integer tensor ops
//! (no host round trip). Valid tokens always come first in a sequence; every
//! layout keeps the valid steps first too, so padding appended to an input
//! only adds masked steps after them (Delta = 0 there: the state is untouched).

use burn::prelude::*;

/// Number of valid tokens per row of a prefix mask [B,S], as [B,T] broadcast.
fn lengths(mask: &Tensor<2, Bool>, t: usize) -> Tensor<2, Int> {
    let b = mask.dims()[0];
    mask.clone().int().sum_dim(1).expand([b, t])
}

fn steps(b: usize, t: usize, device: &Device) -> Tensor<2, Int> {
    Tensor::<1, Int>::arange(0..t as i64, device)
        .reshape([1, t])
        .expand([b, t])
}

/// Index over 2S steps laying out [x_0 .. x_(n-1), x_(n-1) .. x_0, pad..]
/// and the mask of those valid 2n steps.
pub fn bidirectional(mask: &Tensor<2, Bool>) -> (Tensor<2, Int>, Tensor<2, Bool>) {
    let [b, s] = mask.dims();
    let t = 2 * s;
    let n = lengths(mask, t);
    let j = steps(b, t, &mask.device());
    let back = (n.clone().mul_scalar(2) - j.clone()).sub_scalar(1);
    let idx = j
        .clone()
        .mask_where(j.clone().greater_equal(n.clone()), back);
    let valid = j.lower(n.mul_scalar(2));
    let idx = idx.mask_fill(valid.clone().bool_not(), 0);
    (idx, valid)
}

/// For token i < n the step 2n-1-i of the bidirectional layout (its mirror);
/// 0 for padded tokens.
pub fn mirror(mask: &Tensor<2, Bool>) -> Tensor<2, Int> {
    let [b, s] = mask.dims();
    let n = lengths(mask, s);
    let j = steps(b, s, &mask.device());
    let m = (n.mul_scalar(2) - j).sub_scalar(1);
    m.mask_fill(mask.clone().bool_not(), 0)
}

/// Reversal of the valid part: i < n -> n-1-i, padded tokens stay in place.
/// An involution, so it also maps reversed outputs back.
pub fn reverse(mask: &Tensor<2, Bool>) -> Tensor<2, Int> {
    let [b, s] = mask.dims();
    let n = lengths(mask, s);
    let j = steps(b, s, &mask.device());
    let r = (n - j.clone()).sub_scalar(1);
    j.mask_where(mask.clone(), r)
}

/// Index into cat([x, y], 1) (x padded to sx tokens) laying out the valid
/// part of x then the valid part of y, and its step mask.
pub fn concat(
    x_mask: &Tensor<2, Bool>,
    y_mask: &Tensor<2, Bool>,
) -> (Tensor<2, Int>, Tensor<2, Bool>) {
    let [b, sx] = x_mask.dims();
    let sy = y_mask.dims()[1];
    let t = sx + sy;
    let nx = lengths(x_mask, t);
    let ny = lengths(y_mask, t);
    let j = steps(b, t, &x_mask.device());
    let from_y = (j.clone() - nx.clone()).add_scalar(sx as i64);
    let idx = j
        .clone()
        .mask_where(j.clone().greater_equal(nx.clone()), from_y);
    let valid = j.lower(nx + ny);
    let idx = idx.mask_fill(valid.clone().bool_not(), 0);
    (idx, valid)
}

/// x `[B,L,E]` gathered at idx `[B,T]` along dim 1 -> `[B,T,E]`.
///
/// As a row select on [B*L, E] (whole rows copied) rather than `gather`,
/// which reads one index per element: the layouts of a navigation step's
/// scans took 0.6 ms at batch 1 that way.
pub fn gather_steps(x: Tensor<3>, idx: Tensor<2, Int>) -> Tensor<3> {
    let [b, t] = idx.dims();
    let [_, l, e] = x.dims();
    let row0 = Tensor::<1, Int>::arange(0..b as i64, &idx.device())
        .mul_scalar(l as i64)
        .reshape([b, 1]);
    let rows = (idx + row0).reshape([b * t]);
    x.reshape([b * l, e]).select(0, rows).reshape([b, t, e])
}

/// Zeroes the rows of x `[B,T,E]` where mask `[B,T]` is false.
pub fn zero_masked(x: Tensor<3>, mask: &Tensor<2, Bool>) -> Tensor<3> {
    x * mask.clone().float().unsqueeze_dim::<3>(2)
}
