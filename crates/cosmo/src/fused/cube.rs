//! CubeCL kernels of the fused ops, for burn's CubeCL backend (the `gpu`
//! feature): LayerNorm, masked softmax and the activations in one launch
//! each, forward and backward. burn 0.22.1 without its `fusion` feature runs
//! their composed forms as one launch per elementary op: about 8 for a
//! LayerNorm forward and 20 for its backward, 5 for GELU.
//!
//! Row ops (LayerNorm, softmax) run one cube per row: its units stride over
//! the row and meet in a tree reduction in shared memory. Element-wise ops
//! run one unit per element. The sums over rows (LayerNorm's gamma and beta
//! gradients) are burn's reductions afterwards. Same maths as the CPU
//! kernels of [`super::kernels`] and the composed ops, which are the tests'
//! oracle; no subnormal flush (that is an x86 cost).

use burn::backend::ops::{FloatTensorOps, ModuleOps};
use burn::backend::TensorMetadata;
use burn::tensor::Shape;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::tensor::CubeTensor;
use burn_cubecl::CubeBackend;
use cubecl::prelude::*;

use super::backend::{FusedBackend, FusedGradKernels};
use crate::cube_tensor::{elem_type, empty};

/// The sum (or, with `max`, the maximum) of every unit's `v` over the cube,
/// a tree in `buf` (one slot per unit); every unit gets it. All units of
/// the cube must call it.
#[cube]
fn cube_reduce<F: Float>(
    buf: &mut Shared<[F]>,
    v: F,
    #[comptime] units: usize,
    #[comptime] max: bool,
) -> F {
    let u = UNIT_POS_X as usize;
    buf[u] = v;
    sync_cube();
    let mut active = units.runtime();
    while active > 1 {
        active /= 2;
        if u < active {
            if max {
                buf[u] = cubecl::prelude::max(buf[u], buf[u + active]);
            } else {
                buf[u] = buf[u] + buf[u + active];
            }
        }
        sync_cube();
    }
    let total = buf[0];
    // No unit may overwrite slot 0 before every unit has read it.
    sync_cube();
    total
}

/// (mean, 1 / sqrt(var + eps)) of the row starting at `base`, two passes as
/// the composed op and the CPU kernel.
#[cube]
fn row_stats<F: Float>(
    x: &Tensor<F>,
    buf: &mut Shared<[F]>,
    base: usize,
    d: usize,
    eps: f32,
    #[comptime] units: usize,
) -> (F, F) {
    let u = UNIT_POS_X as usize;
    let n = F::cast_from(d);
    let mut s = F::new(0.0);
    let mut i = u;
    while i < d {
        s += x[base + i];
        i += units;
    }
    let mean = cube_reduce::<F>(buf, s, units, false) / n;
    let mut v = F::new(0.0);
    let mut i = u;
    while i < d {
        let c = x[base + i] - mean;
        v += c * c;
        i += units;
    }
    let var = cube_reduce::<F>(buf, v, units, false) / n;
    (mean, F::new(1.0) / (var + F::cast_from(eps)).sqrt())
}

/// y = (x - mean) / sqrt(var + eps) * gamma + beta, a cube per row of
/// gamma's length.
#[cube(launch)]
fn layer_norm_kernel<F: Float>(
    x: &Tensor<F>,
    gamma: &Tensor<F>,
    beta: &Tensor<F>,
    y: &mut Tensor<F>,
    eps: f32,
    #[comptime] units: usize,
    #[define(F)] _dtype: ElemType,
) {
    let d = gamma.len();
    let row = CUBE_POS;
    if row >= x.len() / d {
        terminate!();
    }
    let mut buf: Shared<[F]> = Shared::new_slice(units);
    let base = row * d;
    let (mean, rstd) = row_stats::<F>(x, &mut buf, base, d, eps, units);
    let mut i = UNIT_POS_X as usize;
    while i < d {
        y[base + i] = (x[base + i] - mean) * rstd * gamma[i] + beta[i];
        i += units;
    }
}

/// dx = rstd (gy gamma - mean(gy gamma) - xhat mean(gy gamma xhat)) per
/// row, and each row's share of dgamma, gy xhat, into `gxhat`.
#[cube(launch)]
fn layer_norm_backward_kernel<F: Float>(
    x: &Tensor<F>,
    gamma: &Tensor<F>,
    gy: &Tensor<F>,
    dx: &mut Tensor<F>,
    gxhat: &mut Tensor<F>,
    eps: f32,
    #[comptime] units: usize,
    #[define(F)] _dtype: ElemType,
) {
    let d = gamma.len();
    let row = CUBE_POS;
    if row >= x.len() / d {
        terminate!();
    }
    let mut buf: Shared<[F]> = Shared::new_slice(units);
    let base = row * d;
    let (mean, rstd) = row_stats::<F>(x, &mut buf, base, d, eps, units);
    let u = UNIT_POS_X as usize;
    let (mut a, mut c) = (F::new(0.0), F::new(0.0));
    let mut i = u;
    while i < d {
        let gg = gy[base + i] * gamma[i];
        let xh = (x[base + i] - mean) * rstd;
        a += gg;
        c += gg * xh;
        gxhat[base + i] = gy[base + i] * xh;
        i += units;
    }
    let n = F::cast_from(d);
    let a = cube_reduce::<F>(&mut buf, a, units, false) / n;
    let c = cube_reduce::<F>(&mut buf, c, units, false) / n;
    let mut i = u;
    while i < d {
        let xh = (x[base + i] - mean) * rstd;
        dx[base + i] = rstd * (gy[base + i] * gamma[i] - a - xh * c);
        i += units;
    }
}

/// softmax(x scale + mask) over rows of length n (x's last dim), a cube per
/// row. `mask` has x's shape with any strides (0 where it broadcasts); x
/// and y are contiguous.
#[cube(launch)]
fn masked_softmax_kernel<F: Float>(
    x: &Tensor<F>,
    mask: &Tensor<F>,
    y: &mut Tensor<F>,
    scale: f32,
    #[comptime] units: usize,
    #[define(F)] _dtype: ElemType,
) {
    let rank = x.rank();
    let n = x.shape(rank - 1);
    let row = CUBE_POS;
    if row >= x.len() / n {
        terminate!();
    }
    // The mask row's offset: the row's index over x's outer dims.
    let mut m0 = 0;
    let mut rest = row;
    let mut k = rank - 1;
    while k > 0 {
        k -= 1;
        m0 += (rest % x.shape(k)) * mask.stride(k);
        rest /= x.shape(k);
    }
    let ms = mask.stride(rank - 1);
    let mut buf: Shared<[F]> = Shared::new_slice(units);
    let base = row * n;
    let u = UNIT_POS_X as usize;
    let s = F::cast_from(scale);
    let mut top = F::min_value();
    let mut i = u;
    while i < n {
        // Rounded like the composed mul_scalar then add, not fused.
        let z = x[base + i] * s + mask[m0 + i * ms];
        y[base + i] = z;
        top = cubecl::prelude::max(top, z);
        i += units;
    }
    let top = cube_reduce::<F>(&mut buf, top, units, true);
    let mut sum = F::new(0.0);
    let mut i = u;
    while i < n {
        let e = (y[base + i] - top).exp();
        y[base + i] = e;
        sum += e;
        i += units;
    }
    let inv = F::new(1.0) / cube_reduce::<F>(&mut buf, sum, units, false);
    let mut i = u;
    while i < n {
        y[base + i] = y[base + i] * inv;
        i += units;
    }
}

/// dL/dz = scale y (gy - sum(gy y)) per row, for z = x scale + mask.
#[cube(launch)]
fn masked_softmax_backward_kernel<F: Float>(
    y: &Tensor<F>,
    gy: &Tensor<F>,
    dz: &mut Tensor<F>,
    scale: f32,
    #[comptime] units: usize,
    #[define(F)] _dtype: ElemType,
) {
    let n = y.shape(y.rank() - 1);
    let row = CUBE_POS;
    if row >= y.len() / n {
        terminate!();
    }
    let mut buf: Shared<[F]> = Shared::new_slice(units);
    let base = row * n;
    let u = UNIT_POS_X as usize;
    let mut dot = F::new(0.0);
    let mut i = u;
    while i < n {
        dot += gy[base + i] * y[base + i];
        i += units;
    }
    let dot = cube_reduce::<F>(&mut buf, dot, units, false);
    let s = F::cast_from(scale);
    let mut i = u;
    while i < n {
        dz[base + i] = s * y[base + i] * (gy[base + i] - dot);
        i += units;
    }
}

/// The activations, as comptime codes of [`act_kernel`].
const GELU: u32 = 0;
const SILU: u32 = 1;
const SOFTPLUS: u32 = 2;

/// burn's softplus threshold, as the CPU kernel's.
const SOFTPLUS_THRESHOLD: f32 = super::kernels::SOFTPLUS_THRESHOLD;

#[cube]
fn sigmoid<F: Float>(x: F) -> F {
    F::new(1.0) / (F::new(1.0) + (-x).exp())
}

/// One unit per element of the contiguous x: the activation `act`, or with
/// `backward` its gradient gy f'(x) (`gy` is unread forward).
#[cube(launch)]
fn act_kernel<F: Float>(
    x: &Tensor<F>,
    gy: &Tensor<F>,
    out: &mut Tensor<F>,
    beta: f32,
    #[comptime] act: u32,
    #[comptime] backward: bool,
    #[define(F)] _dtype: ElemType,
) {
    let i = ABSOLUTE_POS;
    if i >= x.len() {
        terminate!();
    }
    let v = x[i];
    let one = F::new(1.0);
    // The result; softplus keeps x itself above the threshold.
    let mut r = v;
    if act == GELU {
        // x Phi(x); d/dx = Phi(x) + x phi(x)
        let phi = F::new(0.5) * (one + (v * F::new(std::f32::consts::FRAC_1_SQRT_2)).erf());
        if backward {
            let density = (F::new(-0.5) * v * v).exp() * F::new(0.398_942_3);
            r = gy[i] * (phi + v * density);
        } else {
            r = v * phi;
        }
    } else if act == SILU {
        let s = sigmoid::<F>(v);
        if backward {
            r = gy[i] * s * (one + v * (one - s));
        } else {
            r = v * s;
        }
    } else {
        // softplus(t) = max(t, 0) + ln(1 + exp(-|t|)), / beta; x above the
        // threshold. d/dx = sigmoid(t), 1 above it.
        let b = F::cast_from(beta);
        let t = v * b;
        let over = t > F::new(SOFTPLUS_THRESHOLD);
        if backward {
            r = gy[i];
            if !over {
                r = r * sigmoid::<F>(t);
            }
        } else if !over {
            r = (cubecl::prelude::max(t, F::new(0.0)) + (-t.abs()).exp().log1p()) / b;
        }
    }
    out[i] = r;
}

type Ct = CubeTensor;

fn empty_like(t: &Ct) -> Ct {
    empty(t, t.shape())
}

/// Units per row (a cube each): a warp's width, each unit reading every
/// 32nd element; the tree takes five barriers.
const ROW_UNITS: usize = 32;

/// One cube of [`ROW_UNITS`] per row of length `n` of t; None when t has
/// no rows (nothing to launch).
fn row_launch(t: &Ct, n: usize) -> Option<(CubeCount, CubeDim)> {
    let rows = t.shape().num_elements() / n.max(1);
    if rows == 0 || n == 0 {
        return None;
    }
    let dim = CubeDim::new_1d(ROW_UNITS as u32);
    Some((
        cubecl::calculate_cube_count_elemwise(&t.client, rows * ROW_UNITS, dim),
        dim,
    ))
}

fn last_dim(t: &Ct) -> usize {
    let s = t.shape();
    assert!(s.num_dims() >= 1, "fused kernels need rank >= 1");
    s[s.num_dims() - 1]
}

/// An activation forward (`gy` None) or backward, over x's elements.
fn act(x: Ct, gy: Option<Ct>, act: u32, beta: f64) -> Ct {
    let x = into_contiguous(x);
    let out = empty_like(&x);
    let n = x.shape().num_elements();
    if n == 0 {
        return out;
    }
    let backward = gy.is_some();
    // Forward, a one-element placeholder for the unread gy.
    let gy = gy.map_or_else(|| empty(&x, [1]), into_contiguous);
    let dim = CubeDim::new(&x.client, n);
    let count = cubecl::calculate_cube_count_elemwise(&x.client, n, dim);
    act_kernel::launch(
        &x.client,
        count,
        dim,
        x.clone().into_tensor_arg(),
        gy.into_tensor_arg(),
        out.clone().into_tensor_arg(),
        beta as f32,
        act,
        backward,
        elem_type(&x),
    );
    out
}

impl FusedBackend for CubeBackend {
    fn fused_layer_norm(x: Ct, gamma: Ct, beta: Ct, epsilon: f64) -> Ct {
        let [x, gamma, beta] = [x, gamma, beta].map(into_contiguous);
        let d = gamma.shape().num_elements();
        assert_eq!(last_dim(&x), d, "gamma must be [d]");
        let y = empty_like(&x);
        let Some((count, dim)) = row_launch(&x, d) else {
            return y;
        };
        layer_norm_kernel::launch(
            &x.client,
            count,
            dim,
            x.clone().into_tensor_arg(),
            gamma.into_tensor_arg(),
            beta.into_tensor_arg(),
            y.clone().into_tensor_arg(),
            epsilon as f32,
            ROW_UNITS,
            elem_type(&x),
        );
        y
    }

    fn fused_gelu(x: Ct) -> Ct {
        act(x, None, GELU, 0.0)
    }

    fn fused_silu(x: Ct) -> Ct {
        act(x, None, SILU, 0.0)
    }

    fn fused_softplus(x: Ct, beta: f64) -> Ct {
        act(x, None, SOFTPLUS, beta)
    }

    fn fused_masked_softmax(x: Ct, mask: Ct, scale: f64) -> Ct {
        let x = into_contiguous(x);
        // A stride-0 view where the mask broadcasts: read in place.
        let mask = CubeBackend::float_expand(mask, x.shape());
        let y = empty_like(&x);
        let Some((count, dim)) = row_launch(&x, last_dim(&x)) else {
            return y;
        };
        masked_softmax_kernel::launch(
            &x.client,
            count,
            dim,
            x.clone().into_tensor_arg(),
            mask.into_tensor_arg(),
            y.clone().into_tensor_arg(),
            scale as f32,
            ROW_UNITS,
            elem_type(&x),
        );
        y
    }

    fn fused_linear(x: Ct, weight: Ct, bias: Ct) -> Ct {
        <CubeBackend as ModuleOps<CubeBackend>>::linear(x, weight, Some(bias))
    }
}

impl FusedGradKernels for CubeBackend {
    fn fused_layer_norm_backward(x: Ct, gamma: Ct, gy: Ct, epsilon: f64) -> [Ct; 3] {
        let [x, gamma, gy] = [x, gamma, gy].map(into_contiguous);
        let d = gamma.shape().num_elements();
        let (dx, gxhat) = (empty_like(&x), empty_like(&x));
        if let Some((count, dim)) = row_launch(&x, d) {
            layer_norm_backward_kernel::launch(
                &x.client,
                count,
                dim,
                x.clone().into_tensor_arg(),
                gamma.clone().into_tensor_arg(),
                gy.clone().into_tensor_arg(),
                dx.clone().into_tensor_arg(),
                gxhat.clone().into_tensor_arg(),
                epsilon as f32,
                ROW_UNITS,
                elem_type(&x),
            );
        }
        // dgamma, dbeta: the sums over rows of gy xhat and gy.
        let rows = x.shape().num_elements() / d.max(1);
        let over_rows = |t: Ct| {
            let t = CubeBackend::float_reshape(t, Shape::from(vec![rows, d]));
            CubeBackend::float_reshape(CubeBackend::float_sum_dim(t, 0), gamma.shape())
        };
        let (dg, db) = (over_rows(gxhat), over_rows(gy));
        [dx, dg, db]
    }

    fn fused_gelu_backward(x: Ct, gy: Ct) -> Ct {
        act(x, Some(gy), GELU, 0.0)
    }

    fn fused_silu_backward(x: Ct, gy: Ct) -> Ct {
        act(x, Some(gy), SILU, 0.0)
    }

    fn fused_softplus_backward(x: Ct, gy: Ct, beta: f64) -> Ct {
        act(x, Some(gy), SOFTPLUS, beta)
    }

    fn fused_masked_softmax_backward(y: Ct, gy: Ct, scale: f64) -> Ct {
        let [y, gy] = [y, gy].map(into_contiguous);
        let dz = empty_like(&y);
        let Some((count, dim)) = row_launch(&y, last_dim(&y)) else {
            return dz;
        };
        masked_softmax_backward_kernel::launch(
            &y.client,
            count,
            dim,
            y.clone().into_tensor_arg(),
            gy.into_tensor_arg(),
            dz.clone().into_tensor_arg(),
            scale as f32,
            ROW_UNITS,
            elem_type(&y),
        );
        dz
    }
}
