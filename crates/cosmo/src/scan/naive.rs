//! Reference selective scan written only with burn tensor ops.
//!
//! Works on any backend and is differentiated by autodiff. It is the oracle
//! the fused kernels are tested against, and the fallback for tensors the
//! fused kernels do not handle (dtypes other than f32).

use burn::prelude::*;

/// Per-step decay `exp(delta * a)` and input `delta * u * b`, both [batch, T, E, N].
fn discretize(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
) -> (Tensor<4>, Tensor<4>) {
    let [e, n] = a.dims();
    let decay = (delta.clone().unsqueeze_dim::<4>(3) * a.reshape([1, 1, e, n])).exp();
    let input = (delta * u).unsqueeze_dim::<4>(3) * b.unsqueeze_dim::<4>(2);
    (decay, input)
}

fn step(h: Tensor<3>, decay: &Tensor<4>, input: &Tensor<4>, t: usize) -> Tensor<3> {
    let dt = decay.clone().narrow(1, t, 1).squeeze_dim::<3>(1);
    let it = input.clone().narrow(1, t, 1).squeeze_dim::<3>(1);
    dt * h + it
}

/// Naive [`super::selective_scan`]: same shapes, same contract.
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
    let device = u.device();
    let skip = u.clone() * d.reshape([1, 1, e]);
    if t == 0 {
        return skip;
    }
    let (decay, input) = discretize(u, delta, a, b);
    let mut h = Tensor::<3>::zeros([bs, e, n], &device);
    let mut ys = Vec::with_capacity(t);
    for i in 0..t {
        h = step(h, &decay, &input, i);
        // y_t[e] = sum_n h[e, n] c_t[n]
        let ct = c.clone().narrow(1, i, 1).swap_dims(1, 2); // [bs, N, 1]
        ys.push(h.clone().matmul(ct).reshape([bs, 1, e]));
    }
    Tensor::cat(ys, 1) + skip
}

/// Naive [`super::selective_scan_final_state`]: h_T, [batch, E, N].
pub fn selective_scan_final_state(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
) -> Tensor<3> {
    let [bs, t, e] = u.dims();
    let n = a.dims()[1];
    let mut h = Tensor::<3>::zeros([bs, e, n], &u.device());
    if t == 0 {
        return h;
    }
    let (decay, input) = discretize(u, delta, a, b);
    for i in 0..t {
        h = step(h, &decay, &input, i);
    }
    h
}
