//! Mixed precision (`cosmo::precision`) on COSMO_TEST_DEVICE (the CPU, and
//! lavapipe in CI's GPU build): under an f16 or bf16 scope a matrix product
//! is the product of its operands rounded to the half type (rounded by the
//! `half` crate, summed in f64), rounded once more; outside a scope it is
//! the f32 one; gradients come back f32; the tiny COSMO and DUET follow
//! their f32 outputs and gradients to the half type's accuracy. A type the
//! device cannot compute in is refused by name.

use cosmo::bench;
use cosmo::burn::module::{Module, ModuleVisitor, Param};
use cosmo::burn::nn::LinearConfig;
use cosmo::burn::prelude::*;
use cosmo::burn::tensor::DType;
use cosmo::config::NavModelConfig;
use cosmo::model::NavModel;
use cosmo::ops;
use cosmo::precision::{self, Precision};
use cosmo::train::mixed::LossScale;

mod common;
use common::{episode_outputs, host, test_device, tiny_duet};

/// Model init draws from burn's process-wide generator: one test at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const HALVES: [Precision; 2] = [Precision::F16, Precision::Bf16];

/// The half types `device` computes in; the others must be refused.
fn halves_on(device: &Device) -> Vec<Precision> {
    HALVES
        .into_iter()
        .filter(|p| match p.check(device) {
            Ok(()) => true,
            Err(e) => {
                assert!(e.contains(&format!("no {p} arithmetic")), "{e}");
                eprintln!("skipped on this device: {e}");
                false
            }
        })
        .collect()
}

/// `v` rounded to `p`'s half type (round to nearest even).
fn round(p: Precision, v: f32) -> f64 {
    match p {
        Precision::F16 => half::f16::from_f32(v).to_f64(),
        Precision::Bf16 => half::bf16::from_f32(v).to_f64(),
        Precision::F32 => v as f64,
    }
}

/// The unit roundoff of `p`'s half type: half an ulp of 1.
fn unit_roundoff(p: Precision) -> f64 {
    match p {
        Precision::F16 => 2f64.powi(-11),
        Precision::Bf16 => 2f64.powi(-8),
        Precision::F32 => 2f64.powi(-24),
    }
}

/// Checks `got` (rows x cols, row-major) against the oracle `a @ b`
/// (rows x k and k x cols) of operands rounded to `p`, the sum rounded to
/// `p` too, plus `bias`. Allowed: one rounding of the result and a sum in
/// f32 (what any backend's f32 or wider accumulator gives).
#[allow(clippy::too_many_arguments)]
fn assert_rounded_product(
    what: &str,
    p: Precision,
    got: &[f32],
    a: &[f32],
    b: &[f32],
    bias: &[f32],
    (rows, k, cols): (usize, usize, usize),
) {
    let u = unit_roundoff(p);
    let mut worst = 0f64;
    for i in 0..rows {
        for j in 0..cols {
            let (mut sum, mut mag) = (0f64, 0f64);
            for t in 0..k {
                let prod = round(p, a[i * k + t]) * round(p, b[t * cols + j]);
                sum += prod;
                mag += prod.abs();
            }
            let want = round(p, sum as f32) + bias.get(j).copied().unwrap_or(0.0) as f64;
            let err = (got[i * cols + j] as f64 - want).abs();
            // The result's rounding (one ulp: the f32 sum may sit across a
            // rounding boundary from the f64 one) and the f32 sum's error.
            let tol = 2.0 * u * sum.abs() + 1e-6 * mag + 1e-6;
            assert!(
                err <= tol,
                "{what} ({p}) [{i}, {j}]: {} vs the rounded operands' {want} (tol {tol})",
                got[i * cols + j]
            );
            worst = worst.max(err);
        }
    }
    eprintln!("{what} ({p}): worst {worst:.3e}");
}

#[test]
fn a_linear_in_a_half_scope_is_the_product_of_rounded_operands() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dev = test_device();
    let (rows, k, cols) = (2 * 7, 40, 24);
    let layer = LinearConfig::new(k, cols).init(&dev);
    let xs = bench::filler(rows * k, 3);
    let x = Tensor::<3>::from_data(TensorData::new(xs.clone(), [2, 7, k]), &dev);
    let w = host(layer.weight.val());
    let bias = host(layer.bias.as_ref().unwrap().val());
    let f32_y = host(ops::linear(&layer, x.clone()));
    for p in halves_on(&dev) {
        let y = {
            let _scope = precision::scope(p);
            ops::linear(&layer, x.clone())
        };
        assert_eq!(y.dtype(), DType::F32, "{p}: the result is f32");
        let y = host(y);
        assert_rounded_product("linear", p, &y, &xs, &w, &bias, (rows, k, cols));
        // And it is not the f32 product.
        assert_ne!(y, f32_y, "{p}: the product was not rounded");
    }
    assert_eq!(
        host(ops::linear(&layer, x)),
        f32_y,
        "outside the scope the f32 linear"
    );
}

#[test]
fn a_batched_matmul_in_a_half_scope_is_the_product_of_rounded_operands() {
    let dev = test_device();
    let (batch, m, k, n) = (3, 5, 33, 6);
    let (av, bv) = (
        bench::filler(batch * m * k, 5),
        bench::filler(batch * k * n, 9),
    );
    let a = Tensor::<3>::from_data(TensorData::new(av.clone(), [batch, m, k]), &dev);
    let b = Tensor::<3>::from_data(TensorData::new(bv.clone(), [batch, k, n]), &dev);
    for p in halves_on(&dev) {
        let y = {
            let _scope = precision::scope(p);
            host(ops::matmul(a.clone(), b.clone()))
        };
        for i in 0..batch {
            assert_rounded_product(
                &format!("matmul batch {i}"),
                p,
                &y[i * m * n..(i + 1) * m * n],
                &av[i * m * k..(i + 1) * m * k],
                &bv[i * k * n..(i + 1) * k * n],
                &[],
                (m, k, n),
            );
        }
    }
}

#[test]
fn a_linears_gradients_in_a_half_scope_are_products_of_rounded_operands() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dev = test_device().autodiff();
    let (batch, seq, k, n) = (2, 37, 16, 24);
    let rows = batch * seq;
    let layer = LinearConfig::new(k, n).init(&dev);
    let w = host(layer.weight.val());
    let (xs, rs) = (bench::filler(rows * k, 3), bench::filler(rows * n, 11));
    // x^T and w^T, row-major, for the oracle.
    let xt: Vec<f32> = (0..k * rows)
        .map(|i| xs[(i % rows) * k + i / rows])
        .collect();
    let wt: Vec<f32> = (0..n * k).map(|i| w[(i % k) * n + i / k]).collect();
    for p in halves_on(&dev) {
        let x = Tensor::<3>::from_data(TensorData::new(xs.clone(), [batch, seq, k]), &dev)
            .require_grad();
        let r = Tensor::<3>::from_data(TensorData::new(rs.clone(), [batch, seq, n]), &dev);
        let y = {
            let _scope = precision::scope(p);
            ops::linear(&layer, x.clone())
        };
        // d/dy of sum(y * r) is r: dW = x^T r over all rows, dx = r w^T.
        let g = (y * r).sum().backward();
        let dw = layer.weight.val().grad(&g).unwrap();
        let dx = x.grad(&g).unwrap();
        assert_eq!((dw.dtype(), dx.dtype()), (DType::F32, DType::F32), "{p}");
        assert_rounded_product("dW", p, &host(dw), &xt, &rs, &[], (k, rows, n));
        assert_rounded_product("dx", p, &host(dx), &rs, &wt, &[], (rows, n, k));
    }
}

/// The largest difference of `a` from `b`, tensor by tensor, relative to
/// that tensor's largest entry (at least 1e-3 of the largest of all, so
/// that a tensor of near-zero values is not judged by its noise); NaN if
/// any difference is. Masked scores (-1e9) must be masked in both.
fn rel_diff(a: &[Vec<f32>], b: &[Vec<f32>]) -> f64 {
    assert_eq!(a.len(), b.len());
    let masked = |v: f32| v.abs() >= 1e8;
    let largest = |t: &[f32]| -> f64 {
        t.iter()
            .filter(|v| !masked(**v))
            .map(|v| v.abs() as f64)
            .fold(0.0, f64::max)
    };
    let floor = 1e-3 * b.iter().map(|t| largest(t)).fold(0.0, f64::max);
    let mut worst = 0f64;
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.len(), y.len());
        let scale = largest(y).max(floor).max(1e-30);
        for (u, v) in x.iter().zip(y) {
            if masked(*v) {
                assert_eq!(u, v, "a masked score is masked at any precision");
                continue;
            }
            let d = (*u as f64 - *v as f64).abs() / scale;
            if d.is_nan() {
                return f64::NAN;
            }
            worst = worst.max(d);
        }
    }
    worst
}

/// ||a - b|| / ||b|| over all entries at once, and the cosine of a and b.
fn l2_rel_and_cosine(a: &[Vec<f32>], b: &[Vec<f32>]) -> (f64, f64) {
    let (mut diff, mut aa, mut bb, mut ab) = (0f64, 0f64, 0f64, 0f64);
    for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
        let (x, y) = (*x as f64, *y as f64);
        diff += (x - y).powi(2);
        (aa, bb, ab) = (aa + x * x, bb + y * y, ab + x * y);
    }
    ((diff / bb).sqrt(), ab / (aa * bb).sqrt())
}

/// A batch-2 teacher-forced episode's loss and its parameters' gradients
/// (each f32), in visiting order: those of the loss times `loss_scale`,
/// divided by it, as the trainer computes them.
fn loss_and_grads(
    model: &NavModel,
    cfg: &NavModelConfig,
    dev: &Device,
    loss_scale: f64,
) -> (f32, Vec<Vec<f32>>) {
    struct V<'a>(&'a cosmo::burn::tensor::Gradients, Vec<Vec<f32>>, f64);
    impl ModuleVisitor for V<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(g) = p.val().grad(self.0) {
                assert_eq!(g.dtype(), DType::F32, "a weight's gradient is f32");
                self.1.push(host(g.div_scalar(self.2)));
            }
        }
    }
    let loss = bench::episode_loss(model, &bench::train_episode(cfg, 2), dev);
    let value = host(loss.clone())[0];
    let grads = loss.mul_scalar(loss_scale).backward();
    let mut v = V(&grads, Vec::new(), loss_scale);
    model.visit(&mut v);
    (value, v.1)
}

#[test]
fn tiny_cosmo_and_duet_in_half_precision_follow_their_f32_outputs_and_gradients() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dev = test_device();
    let ad = dev.clone().autodiff();
    for (name, cfg) in [("cosmo", NavModelConfig::tiny()), ("duet", tiny_duet())] {
        let tracked = {
            let _rng = cosmo::train::rng::burn_rng_lock();
            let cpu = cosmo::device::cpu();
            cpu.seed(7);
            let m = cfg.init(&cpu.autodiff());
            cosmo::train::schedule::materialize(&m);
            m.fork(&ad)
        };
        let model = tracked.valid();
        let outputs = episode_outputs(&model, &cfg, &dev);
        let (loss, grads) = loss_and_grads(&tracked, &cfg, &ad, 1.0);
        for p in halves_on(&dev) {
            let _scope = precision::scope(p);
            let u = unit_roundoff(p);
            // Observed on the CPU: about 3u.
            let d = rel_diff(&episode_outputs(&model, &cfg, &dev), &outputs);
            eprintln!("{name} {p}: outputs {d:.2e} ({:.1} u)", d / u);
            assert!(
                d <= 32.0 * u,
                "{name} {p}: outputs differ by {d} of their scale"
            );
            assert!(d >= u, "{name} {p}: the outputs are the f32 ones");
            // The trainer's scale: 2^16, halved while the gradients overflow.
            let mut scale = LossScale::for_precision(p).map_or(1.0, |s| s.scale);
            let (half_loss, half_grads) = loop {
                let (l, g) = loss_and_grads(&tracked, &cfg, &ad, scale);
                if g.iter().flatten().all(|v| v.is_finite()) {
                    break (l, g);
                }
                scale /= 2.0;
                assert!(scale >= 1.0, "{name} {p}: the gradients overflow unscaled");
            };
            let dl = ((half_loss - loss) / loss).abs() as f64;
            assert!(dl <= 32.0 * u, "{name} {p}: loss {half_loss} vs {loss}");
            // The gradients are not a smooth function of the weights: the
            // heads' ReLUs switch. Moving every f32 weight by 1e-4 of
            // itself moves tiny DUET's gradients by 11% (L2) already, as
            // f16's rounding does; 1e-5 moves them by 1.5e-4. So the bound
            // is on their direction, not on each entry.
            let (l2, cos) = l2_rel_and_cosine(&half_grads, &grads);
            eprintln!("{name} {p}: loss scale {scale}, loss {dl:.2e}, gradients L2 {l2:.2e}, cosine {cos:.5}");
            assert!(
                l2 <= 0.25 && cos >= 0.97,
                "{name} {p}: gradients L2 {l2}, cosine {cos}"
            );
        }
    }
}
