//! CubeCL kernels of the selective scan, for burn's CubeCL backend (the
//! `gpu` feature): the recurrence in one kernel launch instead of T steps of
//! composed ops (each a handful of launches), forward and backward.
//!
//! One thread per (batch item, channel) walks the sequence and keeps that
//! channel's N states in a scratch buffer. The backward pass first stores
//! every step's states ([batch, T, E, N]; the CPU kernels recompute them
//! per channel block in a cache-sized scratch instead), then runs the
//! reverse recurrence; the sums over channels (the gradients of B and C) and
//! over the batch (of A and D) are burn's reductions afterwards.
//! Same maths as [`super::naive`] and the CPU kernels; no denormal flush.

use burn::backend::ops::FloatTensorOps;
use burn::backend::TensorMetadata;
use burn::tensor::Shape;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::tensor::CubeTensor;
use burn_cubecl::CubeBackend;
use cubecl::prelude::*;

use super::backend::{ScanBackend, ScanGradKernels};
use crate::cube_tensor::{elem_type, empty};

/// Offset of element (i, j, k) of a rank-3 input (any strides). Outputs
/// and scratch are allocated contiguous here and indexed directly.
#[cube]
fn at3<F: Float>(x: &Tensor<F>, i: usize, j: usize, k: usize) -> usize {
    i * x.stride(0) + j * x.stride(1) + k * x.stride(2)
}

/// Forward recurrence of channel (bi, e): h_t = exp(dl a) h_{t-1} + dl u b_t,
/// states in `h` ([batch, E, N]). With `full`, writes
/// y_t = C_t . h_t + d u_t into `y`; every step's states into `hs`
/// ([batch, T, E, N]) with `keep`.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn forward_kernel<F: Float>(
    u: &Tensor<F>,
    delta: &Tensor<F>,
    a: &Tensor<F>,
    b: &Tensor<F>,
    c: &Tensor<F>,
    d: &Tensor<F>,
    y: &mut Tensor<F>,
    h: &mut Tensor<F>,
    hs: &mut Tensor<F>,
    #[comptime] full: bool,
    #[comptime] keep: bool,
    #[define(F)] _dtype: ElemType,
) {
    let batch = u.shape(0);
    let steps = u.shape(1);
    let channels = u.shape(2);
    let state = a.shape(1);
    if ABSOLUTE_POS >= batch * channels {
        terminate!();
    }
    let bi = ABSOLUTE_POS / channels;
    let e = ABSOLUTE_POS % channels;
    for k in 0..state {
        let i = (bi * channels + e) * state + k;
        h[i] = F::new(0.0);
    }
    for t in 0..steps {
        let dl = delta[at3::<F>(delta, bi, t, e)];
        let uu = u[at3::<F>(u, bi, t, e)];
        let du = dl * uu;
        let mut acc = F::new(0.0);
        if full {
            acc = d[e * d.stride(0)] * uu;
        }
        for k in 0..state {
            let i = (bi * channels + e) * state + k;
            let decay = (dl * a[e * a.stride(0) + k * a.stride(1)]).exp();
            let hk = decay * h[i] + du * b[at3::<F>(b, bi, t, k)];
            h[i] = hk;
            if full {
                acc += c[at3::<F>(c, bi, t, k)] * hk;
            }
            if keep {
                hs[((bi * steps + t) * channels + e) * state + k] = hk;
            }
        }
        if full {
            let i = (bi * steps + t) * channels + e;
            y[i] = acc;
        }
    }
}

/// Reverse recurrence of channel (bi, e), from the stored states `hs`.
/// dL/dh_t = gy_t c_t + exp(dl_{t+1} a) dL/dh_{t+1}, starting from `gh0`
/// (dL/dh_T; zero for the full scan). Writes per step gu, gdelta and
/// dL/dh_t (`ghs`, [batch, T, E, N]), and per (bi, e) the batch item's
/// share of gA (`ga`, [batch, E, N]); `g` is scratch ([batch, E, N]).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn backward_kernel<F: Float>(
    u: &Tensor<F>,
    delta: &Tensor<F>,
    a: &Tensor<F>,
    b: &Tensor<F>,
    c: &Tensor<F>,
    d: &Tensor<F>,
    gy: &Tensor<F>,
    gh0: &Tensor<F>,
    hs: &Tensor<F>,
    gu: &mut Tensor<F>,
    gdelta: &mut Tensor<F>,
    ga: &mut Tensor<F>,
    ghs: &mut Tensor<F>,
    g: &mut Tensor<F>,
    #[comptime] full: bool,
    #[define(F)] _dtype: ElemType,
) {
    let batch = u.shape(0);
    let steps = u.shape(1);
    let channels = u.shape(2);
    let state = a.shape(1);
    if ABSOLUTE_POS >= batch * channels {
        terminate!();
    }
    let bi = ABSOLUTE_POS / channels;
    let e = ABSOLUTE_POS % channels;
    for k in 0..state {
        let i = (bi * channels + e) * state + k;
        if full {
            g[i] = F::new(0.0);
        } else {
            g[i] = gh0[at3::<F>(gh0, bi, e, k)];
        }
        let j = (bi * channels + e) * state + k;
        ga[j] = F::new(0.0);
    }
    // The decay of step t + 1, applied to dL/dh_{t+1} (none after the last).
    let mut t = steps;
    while t > 0 {
        t -= 1;
        let dl = delta[at3::<F>(delta, bi, t, e)];
        let uu = u[at3::<F>(u, bi, t, e)];
        let mut g_out = F::new(0.0);
        let mut g_u = F::new(0.0);
        if full {
            g_out = gy[at3::<F>(gy, bi, t, e)];
            g_u = g_out * d[e * d.stride(0)];
        }
        let mut g_dl = F::new(0.0);
        for k in 0..state {
            let ak = a[e * a.stride(0) + k * a.stride(1)];
            let i = (bi * channels + e) * state + k;
            // dL/dh_t: this step's output, plus the next step's carry (g
            // holds it already multiplied by that step's decay).
            let mut gh = g[i];
            if full {
                gh += g_out * c[at3::<F>(c, bi, t, k)];
            }
            let decay = (dl * ak).exp();
            let mut h_prev = F::new(0.0);
            if t > 0 {
                h_prev = hs[((bi * steps + t - 1) * channels + e) * state + k];
            }
            let bk = b[at3::<F>(b, bi, t, k)];
            // h_t = decay h_{t-1} + dl u b_k
            g_u += gh * dl * bk;
            g_dl += gh * (ak * decay * h_prev + uu * bk);
            let j = (bi * channels + e) * state + k;
            ga[j] = ga[j] + gh * dl * decay * h_prev;
            ghs[((bi * steps + t) * channels + e) * state + k] = gh;
            g[i] = gh * decay;
        }
        let i = (bi * steps + t) * channels + e;
        gu[i] = g_u;
        let j = (bi * steps + t) * channels + e;
        gdelta[j] = g_dl;
    }
}

type Ct = CubeTensor;

fn dims3(t: &Ct) -> [usize; 3] {
    let s = t.shape();
    assert_eq!(s.num_dims(), 3, "expected a rank-3 tensor");
    [s[0], s[1], s[2]]
}

/// One thread per (batch item, channel).
fn launch_dims(u: &Ct) -> (CubeCount, CubeDim) {
    let [batch, _, channels] = dims3(u);
    let n = batch * channels;
    let dim = CubeDim::new(&u.client, n);
    (
        cubecl::calculate_cube_count_elemwise(&u.client, n, dim),
        dim,
    )
}

/// The forward recurrence: (y, h_T, every step's states) as `full` and
/// `keep` ask (the others are 1-element placeholders).
fn forward(u: &Ct, delta: &Ct, a: &Ct, b: &Ct, cd: Option<(&Ct, &Ct)>, keep: bool) -> (Ct, Ct, Ct) {
    let [batch, steps, channels] = dims3(u);
    let state = a.shape()[1];
    // Placeholders of what a variant leaves out (its code is compiled out);
    // distinct, since a buffer bound twice in one launch may not be written.
    let unused = || empty(u, vec![1]);
    let y = match cd {
        Some(_) => empty(u, vec![batch, steps, channels]),
        None => unused(),
    };
    let h = empty(u, vec![batch, channels, state]);
    let hs = match keep {
        true => empty(u, vec![batch, steps, channels, state]),
        false => unused(),
    };
    let (no_c, no_d) = (unused(), unused());
    let (c, d) = cd.unwrap_or((&no_c, &no_d));
    let (count, dim) = launch_dims(u);
    let dtype = elem_type(u);
    forward_kernel::launch(
        &u.client,
        count,
        dim,
        u.clone().into_tensor_arg(),
        delta.clone().into_tensor_arg(),
        a.clone().into_tensor_arg(),
        b.clone().into_tensor_arg(),
        c.clone().into_tensor_arg(),
        d.clone().into_tensor_arg(),
        y.clone().into_tensor_arg(),
        h.clone().into_tensor_arg(),
        hs.clone().into_tensor_arg(),
        cd.is_some(),
        keep,
        dtype,
    );
    (y, h, hs)
}

fn contiguous<const K: usize>(ts: [Ct; K]) -> [Ct; K] {
    ts.map(into_contiguous)
}

/// Sum over `dims`, then the shape `to`.
fn sum_to(t: Ct, dims: &[usize], to: Vec<usize>) -> Ct {
    let mut t = t;
    for &d in dims {
        t = CubeBackend::float_sum_dim(t, d);
    }
    CubeBackend::float_reshape(t, Shape::from(to))
}

/// The backward pass shared by both scans: (gu, gdelta, ga, gb, dL/dh_t
/// for every step). `full`: (c, d, gy); else `gh` = dL/dh_T.
fn backward(
    u: &Ct,
    delta: &Ct,
    a: &Ct,
    b: &Ct,
    full: Option<(&Ct, &Ct, &Ct)>,
    gh: Option<&Ct>,
) -> [Ct; 5] {
    let [batch, steps, channels] = dims3(u);
    let state = a.shape()[1];
    let (_, _, hs) = forward(u, delta, a, b, None, true);
    let unused = || empty(u, vec![1]);
    let (no_c, no_d, no_gy, no_gh) = (unused(), unused(), unused(), unused());
    let (c, d, gy) = full.unwrap_or((&no_c, &no_d, &no_gy));
    let gh0 = gh.unwrap_or(&no_gh);
    let bte = vec![batch, steps, channels];
    let (gu, gdelta) = (empty(u, bte.clone()), empty(u, bte));
    let ga = empty(u, vec![batch, channels, state]);
    let ghs = empty(u, vec![batch, steps, channels, state]);
    let scratch = empty(u, vec![batch, channels, state]);
    let (count, dim) = launch_dims(u);
    let dtype = elem_type(u);
    backward_kernel::launch(
        &u.client,
        count,
        dim,
        u.clone().into_tensor_arg(),
        delta.clone().into_tensor_arg(),
        a.clone().into_tensor_arg(),
        b.clone().into_tensor_arg(),
        c.clone().into_tensor_arg(),
        d.clone().into_tensor_arg(),
        gy.clone().into_tensor_arg(),
        gh0.clone().into_tensor_arg(),
        hs.clone().into_tensor_arg(),
        gu.clone().into_tensor_arg(),
        gdelta.clone().into_tensor_arg(),
        ga.clone().into_tensor_arg(),
        ghs.clone().into_tensor_arg(),
        scratch.into_tensor_arg(),
        full.is_some(),
        dtype,
    );
    // gB_t[k] = sum_e dL/dh_t[e, k] dl_t[e] u_t[e]
    let du = CubeBackend::float_mul(delta.clone(), u.clone());
    let du = CubeBackend::float_reshape(du, Shape::from(vec![batch, steps, channels, 1]));
    let gb = sum_to(
        CubeBackend::float_mul(ghs.clone(), du),
        &[2],
        vec![batch, steps, state],
    );
    let ga = sum_to(ga, &[0], vec![channels, state]);
    [gu, gdelta, ga, gb, hs]
}

impl ScanBackend for CubeBackend {
    fn fused_selective_scan(u: Ct, delta: Ct, a: Ct, b: Ct, c: Ct, d: Ct) -> Ct {
        let [u, delta, a, b, c, d] = contiguous([u, delta, a, b, c, d]);
        forward(&u, &delta, &a, &b, Some((&c, &d)), false).0
    }

    fn fused_selective_scan_final_state(u: Ct, delta: Ct, a: Ct, b: Ct) -> Ct {
        let [u, delta, a, b] = contiguous([u, delta, a, b]);
        forward(&u, &delta, &a, &b, None, false).1
    }
}

impl ScanGradKernels for CubeBackend {
    fn fused_selective_scan_backward(inputs: [Ct; 6], gy: Ct) -> [Ct; 6] {
        let [u, delta, a, b, c, d, gy] = {
            let [u, delta, a, b, c, d] = inputs;
            contiguous([u, delta, a, b, c, d, gy])
        };
        let [batch, steps, channels] = dims3(&u);
        let state = a.shape()[1];
        let [gu, gdelta, ga, gb, hs] = backward(&u, &delta, &a, &b, Some((&c, &d, &gy)), None);
        // gC_t[k] = sum_e gy_t[e] h_t[e, k]; gD[e] = sum_{b,t} gy_t[e] u_t[e]
        let gy4 =
            CubeBackend::float_reshape(gy.clone(), Shape::from(vec![batch, steps, channels, 1]));
        let gc = sum_to(
            CubeBackend::float_mul(hs, gy4),
            &[2],
            vec![batch, steps, state],
        );
        let gd = sum_to(CubeBackend::float_mul(gy, u), &[0, 1], vec![channels]);
        [gu, gdelta, ga, gb, gc, gd]
    }

    fn fused_selective_scan_final_state_backward(inputs: [Ct; 4], gh: Ct) -> [Ct; 4] {
        let [u, delta, a, b, gh] = {
            let [u, delta, a, b] = inputs;
            contiguous([u, delta, a, b, gh])
        };
        let [gu, gdelta, ga, gb, _] = backward(&u, &delta, &a, &b, None, Some(&gh));
        [gu, gdelta, ga, gb]
    }
}
