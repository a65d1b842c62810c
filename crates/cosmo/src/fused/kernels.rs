//! Row kernels on plain f32 slices: LayerNorm, GELU, SiLU, softplus and
//! masked softmax, forward and backward. Reductions keep `W = 16` partial sums (one AVX-512
//! register) so that LLVM vectorises them without reassociating floats.
//! Work is split over rows with rayon only above [`PAR_MIN`] elements: below
//! that, the task hand-off costs more than the kernel.

// Lane loops index several rows at once; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

use crate::simd::dispatch;
use crate::simd::exp::{exp, fma, log1p_01};
use rayon::prelude::*;

const W: usize = 16;
/// Elements from which a kernel is worth splitting over threads.
pub const PAR_MIN: usize = 1 << 15;
/// Elements per rayon task (rows are never split).
const TASK: usize = 1 << 13;

/// Rows per task for rows of length `d`.
fn rows_per_task(d: usize) -> usize {
    (TASK / d.max(1)).max(1)
}

fn parallel(len: usize) -> bool {
    len >= PAR_MIN && rayon::current_num_threads() > 1
}

/// sum_i f(i) over 0..n with W partial sums.
#[inline(always)]
fn lane_sum(n: usize, f: impl Fn(usize) -> f32) -> f32 {
    let mut acc = [0f32; W];
    let full = n / W * W;
    let mut i = 0;
    while i < full {
        for j in 0..W {
            acc[j] += f(i + j);
        }
        i += W;
    }
    let mut tail = 0f32;
    for k in full..n {
        tail += f(k);
    }
    acc.iter().sum::<f32>() + tail
}

#[inline(always)]
fn lane_max(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; W];
    let mut ch = x.chunks_exact(W);
    for c in &mut ch {
        for j in 0..W {
            acc[j] = acc[j].max(c[j]);
        }
    }
    let m = ch
        .remainder()
        .iter()
        .fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    acc.iter().fold(m, |a, &b| a.max(b))
}

// ---------------------------------------------------------------- LayerNorm

/// (mean, 1 / sqrt(var + eps)) of one row; two passes, as the composed op.
#[inline(always)]
fn ln_stats(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len();
    let mean = lane_sum(n, |i| x[i]) / n as f32;
    let var = lane_sum(n, |i| {
        let c = x[i] - mean;
        c * c
    }) / n as f32;
    (mean, 1.0 / (var + eps).sqrt())
}

#[inline(always)]
fn ln_rows_fwd<const F: bool>(x: &[f32], g: &[f32], b: &[f32], y: &mut [f32], eps: f32) {
    let d = g.len();
    for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
        let (mean, rstd) = ln_stats(xr, eps);
        let (g, b) = (&g[..d], &b[..d]);
        for i in 0..d {
            yr[i] = fma::<F>((xr[i] - mean) * rstd, g[i], b[i]);
        }
    }
}

/// y = (x - mean) / sqrt(var + eps) * g + b over rows of length `g.len()`.
pub fn layer_norm(x: &[f32], g: &[f32], b: &[f32], eps: f32) -> Vec<f32> {
    let d = g.len();
    assert_eq!(b.len(), d, "beta must match gamma");
    assert_eq!(x.len() % d.max(1), 0, "rows must have gamma's length");
    let mut y = vec![0f32; x.len()];
    if d == 0 {
        return y;
    }
    if parallel(x.len()) {
        let c = rows_per_task(d) * d;
        y.par_chunks_mut(c)
            .zip(x.par_chunks(c))
            .for_each(|(y, x)| dispatch!(F => ln_rows_fwd::<F>(x, g, b, y, eps)));
    } else {
        dispatch!(F => ln_rows_fwd::<F>(x, g, b, &mut y, eps));
    }
    y
}

/// dx for the rows, accumulating dgamma and dbeta into `dg`, `db`.
#[inline(always)]
fn ln_rows_bwd<const F: bool>(
    x: &[f32],
    g: &[f32],
    gy: &[f32],
    dx: &mut [f32],
    dg: &mut [f32],
    db: &mut [f32],
    eps: f32,
) {
    let d = g.len();
    let (dg, db) = (&mut dg[..d], &mut db[..d]);
    for ((xr, gr), dxr) in x
        .chunks_exact(d)
        .zip(gy.chunks_exact(d))
        .zip(dx.chunks_exact_mut(d))
    {
        let (mean, rstd) = ln_stats(xr, eps);
        let (xr, gr, g) = (&xr[..d], &gr[..d], &g[..d]);
        // dx = rstd (gy g - mean(gy g) - xhat mean(gy g xhat))
        let a = lane_sum(d, |i| gr[i] * g[i]) / d as f32;
        let c = lane_sum(d, |i| gr[i] * g[i] * ((xr[i] - mean) * rstd)) / d as f32;
        for i in 0..d {
            let xh = (xr[i] - mean) * rstd;
            dxr[i] = rstd * (fma::<F>(gr[i], g[i], -a) - xh * c);
            dg[i] = fma::<F>(gr[i], xh, dg[i]);
            db[i] += gr[i];
        }
    }
}

/// (dx, dgamma, dbeta) of [`layer_norm`] given dL/dy.
pub fn layer_norm_backward(
    x: &[f32],
    g: &[f32],
    gy: &[f32],
    eps: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let d = g.len();
    assert_eq!(gy.len(), x.len(), "dL/dy must match x");
    let mut dx = vec![0f32; x.len()];
    let (mut dg, mut db) = (vec![0f32; d], vec![0f32; d]);
    if d == 0 {
        return (dx, dg, db);
    }
    if parallel(x.len()) {
        // Per-task partial dgamma/dbeta, summed afterwards: no shared writes.
        let c = rows_per_task(d).max(x.len() / d / (4 * rayon::current_num_threads())) * d;
        let parts: Vec<(Vec<f32>, Vec<f32>)> = dx
            .par_chunks_mut(c)
            .zip(x.par_chunks(c).zip(gy.par_chunks(c)))
            .map(|(dx, (x, gy))| {
                let (mut pg, mut pb) = (vec![0f32; d], vec![0f32; d]);
                dispatch!(F => ln_rows_bwd::<F>(x, g, gy, dx, &mut pg, &mut pb, eps));
                (pg, pb)
            })
            .collect();
        for (pg, pb) in parts {
            dg.iter_mut().zip(&pg).for_each(|(a, b)| *a += b);
            db.iter_mut().zip(&pb).for_each(|(a, b)| *a += b);
        }
    } else {
        dispatch!(F => ln_rows_bwd::<F>(x, g, gy, &mut dx, &mut dg, &mut db, eps));
    }
    (dx, dg, db)
}

// --------------------------------------------------------------------- GELU

const FRAC_1_SQRT_2: f32 = std::f32::consts::FRAC_1_SQRT_2;
/// 1 / sqrt(2 pi)
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// erfc(z) for z >= 0: Numerical Recipes' Chebyshev fit, relative error
/// < 1.2e-7 over the whole range, so the GELU tail for negative x keeps its
/// precision (1 + erf(-z) would cancel). One exp and one division, both
/// vectorised, instead of libm's scalar erff.
#[inline(always)]
fn erfc_pos<const F: bool>(z: f32) -> f32 {
    let t = 1.0 / fma::<F>(0.5, z, 1.0);
    let mut p = 0.170_872_77f32;
    p = fma::<F>(p, t, -0.822_152_23);
    p = fma::<F>(p, t, 1.488_515_9);
    p = fma::<F>(p, t, -1.135_203_98);
    p = fma::<F>(p, t, 0.278_868_07);
    p = fma::<F>(p, t, -0.186_288_06);
    p = fma::<F>(p, t, 0.096_784_18);
    p = fma::<F>(p, t, 0.374_091_96);
    p = fma::<F>(p, t, 1.000_023_7);
    p = fma::<F>(p, t, -1.265_512_2);
    t * exp::<F>(fma::<F>(-z, z, p))
}

/// erf(x), max abs error about 1e-7 (tested against f64 erf).
#[inline(always)]
pub fn erf<const F: bool>(x: f32) -> f32 {
    let e = erfc_pos::<F>(x.abs());
    let r = 1.0 - e;
    if x < 0.0 {
        -r
    } else {
        r
    }
}

/// Phi(x) = 0.5 (1 + erf(x / sqrt 2)), without cancellation for x < 0.
#[inline(always)]
fn cdf<const F: bool>(x: f32) -> f32 {
    let h = 0.5 * erfc_pos::<F>(x.abs() * FRAC_1_SQRT_2);
    if x < 0.0 {
        h
    } else {
        1.0 - h
    }
}

fn map_chunks(x: &[f32], f: impl Fn(&[f32], &mut [f32]) + Sync) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    if parallel(x.len()) {
        y.par_chunks_mut(TASK)
            .zip(x.par_chunks(TASK))
            .for_each(|(y, x)| f(x, y));
    } else {
        f(x, &mut y);
    }
    y
}

#[inline(always)]
fn gelu_chunk<const F: bool>(x: &[f32], y: &mut [f32]) {
    let y = &mut y[..x.len()];
    for i in 0..x.len() {
        // flushed: exp's clamp leaves Phi(x < -13) subnormal, not 0
        y[i] = flush(x[i] * cdf::<F>(x[i]));
    }
}

#[inline(always)]
fn gelu_bwd_chunk<const F: bool>(x: &[f32], gy: &[f32], dx: &mut [f32]) {
    let (gy, dx) = (&gy[..x.len()], &mut dx[..x.len()]);
    for i in 0..x.len() {
        let v = x[i];
        let pdf = INV_SQRT_2PI * exp::<F>(-0.5 * v * v);
        dx[i] = flush(gy[i] * fma::<F>(v, pdf, cdf::<F>(v)));
    }
}

/// Exact (erf) GELU.
pub fn gelu(x: &[f32]) -> Vec<f32> {
    map_chunks(x, |x, y| dispatch!(F => gelu_chunk::<F>(x, y)))
}

/// dL/dx of [`gelu`]: gy (Phi(x) + x phi(x)).
pub fn gelu_backward(x: &[f32], gy: &[f32]) -> Vec<f32> {
    assert_eq!(gy.len(), x.len(), "dL/dy must match x");
    let mut dx = vec![0f32; x.len()];
    if parallel(x.len()) {
        dx.par_chunks_mut(TASK)
            .zip(x.par_chunks(TASK).zip(gy.par_chunks(TASK)))
            .for_each(|(dx, (x, gy))| dispatch!(F => gelu_bwd_chunk::<F>(x, gy, dx)));
    } else {
        dispatch!(F => gelu_bwd_chunk::<F>(x, gy, &mut dx));
    }
    dx
}

// ------------------------------------------------------- SiLU and softplus

/// burn's softplus threshold (`DEFAULT_SOFTPLUS_THRESHOLD`): above it, x.
pub const SOFTPLUS_THRESHOLD: f32 = 20.0;

/// 1 / (1 + exp(-x)), zero below 1e-30 (exp's clamp would leave a subnormal).
#[inline(always)]
fn sigmoid<const F: bool>(x: f32) -> f32 {
    flush(1.0 / (1.0 + exp::<F>(-x)))
}

#[inline(always)]
fn silu_chunk<const F: bool>(x: &[f32], y: &mut [f32]) {
    let y = &mut y[..x.len()];
    for i in 0..x.len() {
        y[i] = x[i] * sigmoid::<F>(x[i]);
    }
}

#[inline(always)]
fn silu_bwd_chunk<const F: bool>(x: &[f32], gy: &[f32], dx: &mut [f32]) {
    let (gy, dx) = (&gy[..x.len()], &mut dx[..x.len()]);
    for i in 0..x.len() {
        // d/dx x s(x) = s (1 + x (1 - s))
        let s = sigmoid::<F>(x[i]);
        dx[i] = gy[i] * s * fma::<F>(x[i], 1.0 - s, 1.0);
    }
}

/// softplus(t) = max(t, 0) + ln(1 + exp(-|t|)) for t = beta x <= threshold
/// (x above), / beta; the exp argument is never positive, so no overflow.
#[inline(always)]
fn softplus_chunk<const F: bool>(x: &[f32], y: &mut [f32], beta: f32) {
    let y = &mut y[..x.len()];
    for i in 0..x.len() {
        let t = x[i] * beta;
        let sp = flush(t.max(0.0) + log1p_01::<F>(exp::<F>(-t.abs()))) / beta;
        y[i] = if t > SOFTPLUS_THRESHOLD { x[i] } else { sp };
    }
}

#[inline(always)]
fn softplus_bwd_chunk<const F: bool>(x: &[f32], gy: &[f32], dx: &mut [f32], beta: f32) {
    let (gy, dx) = (&gy[..x.len()], &mut dx[..x.len()]);
    for i in 0..x.len() {
        let t = x[i] * beta;
        let d = if t > SOFTPLUS_THRESHOLD {
            1.0
        } else {
            sigmoid::<F>(t)
        };
        dx[i] = gy[i] * d;
    }
}

fn zip_chunks(x: &[f32], gy: &[f32], f: impl Fn(&[f32], &[f32], &mut [f32]) + Sync) -> Vec<f32> {
    assert_eq!(gy.len(), x.len(), "dL/dy must match x");
    let mut dx = vec![0f32; x.len()];
    if parallel(x.len()) {
        dx.par_chunks_mut(TASK)
            .zip(x.par_chunks(TASK).zip(gy.par_chunks(TASK)))
            .for_each(|(dx, (x, gy))| f(x, gy, dx));
    } else {
        f(x, gy, &mut dx);
    }
    dx
}

/// SiLU, x sigmoid(x).
pub fn silu(x: &[f32]) -> Vec<f32> {
    map_chunks(x, |x, y| dispatch!(F => silu_chunk::<F>(x, y)))
}

/// dL/dx of [`silu`].
pub fn silu_backward(x: &[f32], gy: &[f32]) -> Vec<f32> {
    zip_chunks(
        x,
        gy,
        |x, gy, dx| dispatch!(F => silu_bwd_chunk::<F>(x, gy, dx)),
    )
}

/// ln(1 + exp(beta x)) / beta, x itself where beta x > [`SOFTPLUS_THRESHOLD`]
/// (burn's `activation::softplus`).
pub fn softplus(x: &[f32], beta: f32) -> Vec<f32> {
    map_chunks(x, |x, y| dispatch!(F => softplus_chunk::<F>(x, y, beta)))
}

/// dL/dx of [`softplus`]: gy sigmoid(beta x), gy above the threshold.
pub fn softplus_backward(x: &[f32], gy: &[f32], beta: f32) -> Vec<f32> {
    zip_chunks(
        x,
        gy,
        |x, gy, dx| dispatch!(F => softplus_bwd_chunk::<F>(x, gy, dx, beta)),
    )
}

// ----------------------------------------------------------- masked softmax

/// One softmax row of z = x scale + m (z written to y first).
#[inline(always)]
fn softmax_row<const F: bool>(x: &[f32], m: &[f32], scale: f32, y: &mut [f32]) {
    let n = x.len();
    let (m, y) = (&m[..n], &mut y[..n]);
    // Rounded like the composed mul_scalar then add, not fused.
    for i in 0..n {
        y[i] = x[i] * scale + m[i];
    }
    let max = lane_max(y);
    for i in 0..n {
        y[i] = exp::<F>(y[i] - max);
    }
    let inv = 1.0 / lane_sum(n, |i| y[i]);
    for v in y.iter_mut() {
        *v = flush(*v * inv);
    }
}

/// Zero below 1e-30. exp clamps its input, so a masked logit (-1e9) comes
/// out as ~1.2e-38 and, times 1/sum, as a subnormal; every later matmul
/// reading p (p @ V, and the dV, dp products backward) then pays x86's
/// ~100-cycle microcode assist per multiply-add that touches one. That was
/// the 1.9x demo-size slowdown. No probability this small matters.
#[inline(always)]
fn flush(x: f32) -> f32 {
    if x.abs() < 1e-30 {
        0.0
    } else {
        x
    }
}

/// softmax(x scale + mask) over rows of length `n`; row r reads its mask
/// row at `mask[mrow[r]..][..n]` (broadcast rows share an offset).
pub fn masked_softmax(x: &[f32], n: usize, mask: &[f32], mrow: &[usize], scale: f32) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    if n == 0 {
        return y;
    }
    let run = |r0: usize, x: &[f32], y: &mut [f32]| {
        dispatch!(F => {
            for (k, (xr, yr)) in x.chunks_exact(n).zip(y.chunks_exact_mut(n)).enumerate() {
                let o = mrow[r0 + k];
                softmax_row::<F>(xr, &mask[o..o + n], scale, yr);
            }
        })
    };
    if parallel(x.len()) {
        let rows = rows_per_task(n);
        y.par_chunks_mut(rows * n)
            .zip(x.par_chunks(rows * n))
            .enumerate()
            .for_each(|(t, (y, x))| run(t * rows, x, y));
    } else {
        run(0, x, &mut y);
    }
    y
}

#[inline(always)]
fn softmax_bwd_rows<const F: bool>(y: &[f32], gy: &[f32], dz: &mut [f32], n: usize, scale: f32) {
    for ((yr, gr), dr) in y
        .chunks_exact(n)
        .zip(gy.chunks_exact(n))
        .zip(dz.chunks_exact_mut(n))
    {
        let (gr, dr) = (&gr[..n], &mut dr[..n]);
        let dot = lane_sum(n, |i| gr[i] * yr[i]);
        for i in 0..n {
            // subnormal products (tiny y times a small gradient) flushed too
            let d = scale * yr[i] * (gr[i] - dot);
            dr[i] = if d.abs() < f32::MIN_POSITIVE { 0.0 } else { d };
        }
    }
}

/// scale * dL/dz of z -> softmax(z) given its output y and dL/dy.
pub fn masked_softmax_backward(y: &[f32], gy: &[f32], n: usize, scale: f32) -> Vec<f32> {
    assert_eq!(gy.len(), y.len(), "dL/dy must match y");
    let mut dz = vec![0f32; y.len()];
    if n == 0 {
        return dz;
    }
    if parallel(y.len()) {
        let c = rows_per_task(n) * n;
        dz.par_chunks_mut(c)
            .zip(y.par_chunks(c).zip(gy.par_chunks(c)))
            .for_each(|(dz, (y, gy))| dispatch!(F => softmax_bwd_rows::<F>(y, gy, dz, n, scale)));
    } else {
        dispatch!(F => softmax_bwd_rows::<F>(y, gy, &mut dz, n, scale));
    }
    dz
}

#[cfg(test)]
mod tests {
    use crate::testutil::worst;

    #[test]
    fn erf_is_accurate() {
        let mut errs = Vec::new();
        let mut x = -6.0f32;
        while x < 6.0 {
            // erf via f64 series/continued fraction is not in std: use the
            // complementary identity with a high-order f64 reference.
            let want = erf_f64(x as f64);
            for got in [super::erf::<false>(x), super::erf::<true>(x)] {
                errs.push((got as f64 - want).abs());
            }
            x += 0.00731;
        }
        let worst = worst(errs);
        assert!(worst < 1e-6, "worst abs error {worst}");
    }

    /// erf by its Taylor series (|x| < 3) or asymptotic-free continued
    /// fraction for erfc (|x| >= 3), both to ~1e-15.
    fn erf_f64(x: f64) -> f64 {
        let a = x.abs();
        let r = if a < 3.0 {
            let (mut term, mut sum, mut k) = (a, a, 0.0f64);
            while term.abs() > 1e-17 * sum.abs().max(1e-300) {
                k += 1.0;
                term *= -a * a / k;
                sum += term / (2.0 * k + 1.0);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // Lentz-free backward evaluation of erfc's continued fraction.
            let mut f = 0.0f64;
            for k in (1..200).rev() {
                f = (k as f64 / 2.0) / (a + f);
            }
            1.0 - (-a * a).exp() / (std::f64::consts::PI.sqrt() * (a + f))
        };
        r.copysign(x)
    }
}
