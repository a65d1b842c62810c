//! The fused LayerNorm, GELU, SiLU, softplus and masked softmax of
//! `cosmo::fused` against burn's composed ops (values and every gradient,
//! 1e-5 relative + 1e-6 absolute per element, f32), the LayerNorm backward
//! against central finite differences of the fused forward, and the
//! inference linear against burn's `Linear`.

use burn::module::Param;
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;
use burn::tensor::activation;
use cosmo::fused;
use cosmo::ops::MASKED;

/// Deterministic inputs: a small LCG, so failures reproduce.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 + 0.5) / (1u64 << 24) as f32
    }
    fn normal(&mut self) -> f32 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f32::consts::TAU * b).cos()
    }
    fn normals(&mut self, n: usize, mean: f32, sd: f32) -> Vec<f32> {
        (0..n).map(|_| mean + sd * self.normal()).collect()
    }
}

fn tensor<const D: usize>(v: Vec<f32>, shape: [usize; D], dev: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), dev)
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// Every element within 1e-6 + 1e-5 |want|.
#[track_caller]
fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_close_tol(what, got, want, 1e-6);
}

/// Every element within `abs` + 1e-5 |want|.
#[track_caller]
fn assert_close_tol(what: &str, got: &[f32], want: &[f32], abs: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length mismatch");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= abs + 1e-5 * w.abs(),
            "{what}[{i}]: fused {g}, composed {w}"
        );
    }
}

fn ad() -> Device {
    Device::flex().autodiff()
}

// ---------------------------------------------------------------- LayerNorm

/// A LayerNorm on `dev` with random gamma, beta (tracked on autodiff).
fn layer_norm(r: &mut Rng, d: usize, eps: f64, dev: &Device) -> LayerNorm {
    let mut ln = LayerNormConfig::new(d).with_epsilon(eps).init(dev);
    ln.gamma = Param::from_tensor(tensor(r.normals(d, 1.0, 0.5), [d], dev));
    ln.beta = Some(Param::from_tensor(tensor(r.normals(d, 0.0, 0.5), [d], dev)));
    ln
}

/// Shapes: rows of 312 (the width), 37 (not a multiple of 16), 7, and one
/// large enough to run in parallel.
const LN_SHAPES: [[usize; 3]; 4] = [[2, 5, 312], [3, 7, 37], [1, 4, 7], [4, 24, 400]];

#[test]
fn layer_norm_epsilon_is_read_back() {
    for eps in [1e-12, 1e-5, 3.25e-7] {
        let ln = LayerNormConfig::new(4)
            .with_epsilon(eps)
            .init(&Device::flex());
        assert_eq!(fused::layer_norm_epsilon(&ln), Some(eps));
    }
}

#[test]
fn layer_norm_matches_composed() {
    for (k, [b, t, d]) in LN_SHAPES.into_iter().enumerate() {
        let mut r = Rng(7 + k as u64);
        let n = b * t * d;
        // an offset mean, so centring matters
        let xv = r.normals(n, 0.7, 2.0);
        for eps in [1e-12, 1e-5] {
            // inference (burn's own Flex kernel is the oracle here)
            let dev = Device::flex();
            let ln = layer_norm(&mut Rng(k as u64), d, eps, &dev);
            let x = tensor(xv.clone(), [b, t, d], &dev);
            assert_close(
                &format!("y {:?} eps {eps}", [b, t, d]),
                &host(fused::layer_norm(&ln, x.clone())),
                &host(ln.forward(x)),
            );

            // training: values and dx, dgamma, dbeta
            let dev = ad();
            let w = tensor(r.normals(n, 0.0, 1.0), [b, t, d], &dev);
            let run = |fused_op: bool| {
                let ln = layer_norm(&mut Rng(k as u64), d, eps, &dev);
                let x = tensor(xv.clone(), [b, t, d], &dev).require_grad();
                let y = if fused_op {
                    fused::layer_norm(&ln, x.clone())
                } else {
                    ln.forward(x.clone())
                };
                let g = (y.clone() * w.clone()).sum().backward();
                [
                    host(y),
                    host(x.grad(&g).unwrap()),
                    host(ln.gamma.val().grad(&g).unwrap()),
                    host(ln.beta.as_ref().unwrap().val().grad(&g).unwrap()),
                ]
            };
            let (f, c) = (run(true), run(false));
            // dgamma, dbeta are sums over rows: two f32 implementations differ
            // by the rounding of an R-term sum (both are about that far from
            // the f64 value), so their absolute tolerance grows as sqrt(R).
            let rows = b * t;
            let wide = 1e-6 * (rows as f32).sqrt();
            let exact = ln_param_grads_f64(&xv, &host(w.clone()), d, eps);
            for (i, name) in ["y", "dx", "dgamma", "dbeta"].iter().enumerate() {
                let what = format!("{name} {:?} eps {eps}", [b, t, d]);
                if i < 2 {
                    assert_close(&what, &f[i], &c[i]);
                } else {
                    assert_close_tol(&what, &f[i], &c[i], wide);
                    assert_close_tol(&format!("{what} vs f64"), &f[i], &exact[i - 2], wide);
                }
            }
        }
    }
}

/// (dgamma, dbeta) of sum(w * layer_norm(x)) in f64.
fn ln_param_grads_f64(x: &[f32], w: &[f32], d: usize, eps: f64) -> [Vec<f32>; 2] {
    let (mut dg, mut db) = (vec![0f64; d], vec![0f64; d]);
    for (xr, wr) in x.chunks(d).zip(w.chunks(d)) {
        let mean = xr.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
        let var = xr.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
        for j in 0..d {
            dg[j] += wr[j] as f64 * (xr[j] as f64 - mean) / (var + eps).sqrt();
            db[j] += wr[j] as f64;
        }
    }
    let f = |v: Vec<f64>| v.into_iter().map(|v| v as f32).collect();
    [f(dg), f(db)]
}

/// Central differences of sum(w * layer_norm(x)) in f64 on the host, from
/// the fused forward, against the fused backward, for x, gamma and beta.
#[test]
fn layer_norm_backward_matches_finite_differences() {
    let (rows, d) = (3, 21);
    let mut r = Rng(3);
    let xv = r.normals(rows * d, 0.3, 1.5);
    let gv = r.normals(d, 1.0, 0.5);
    let bv = r.normals(d, 0.0, 0.5);
    let wv = r.normals(rows * d, 0.0, 1.0);
    let loss = |x: &[f32], g: &[f32], b: &[f32]| -> f64 {
        let dev = Device::flex();
        let mut ln = LayerNormConfig::new(d).with_epsilon(1e-5).init(&dev);
        ln.gamma = Param::from_tensor(tensor(g.to_vec(), [d], &dev));
        ln.beta = Some(Param::from_tensor(tensor(b.to_vec(), [d], &dev)));
        let y = host(fused::layer_norm(&ln, tensor(x.to_vec(), [rows, d], &dev)));
        y.iter().zip(&wv).map(|(y, w)| *y as f64 * *w as f64).sum()
    };

    let dev = ad();
    let mut ln = LayerNormConfig::new(d).with_epsilon(1e-5).init(&dev);
    ln.gamma = Param::from_tensor(tensor(gv.clone(), [d], &dev));
    ln.beta = Some(Param::from_tensor(tensor(bv.clone(), [d], &dev)));
    let x = tensor(xv.clone(), [rows, d], &dev).require_grad();
    let y = fused::layer_norm(&ln, x.clone());
    let g = (y * tensor(wv.clone(), [rows, d], &dev)).sum().backward();
    let analytic = [
        host(x.grad(&g).unwrap()),
        host(ln.gamma.val().grad(&g).unwrap()),
        host(ln.beta.as_ref().unwrap().val().grad(&g).unwrap()),
    ];

    let h = 1e-2f32;
    let inputs = [xv, gv, bv];
    for (which, name) in ["x", "gamma", "beta"].iter().enumerate() {
        for i in (0..inputs[which].len()).step_by(4) {
            let at = |s: f32| {
                let mut p = inputs.clone();
                p[which][i] += s;
                loss(&p[0], &p[1], &p[2])
            };
            let fd = (at(h) - at(-h)) / (2.0 * h as f64);
            let an = analytic[which][i] as f64;
            assert!(
                (fd - an).abs() <= 1e-3 + 1e-3 * an.abs(),
                "d{name}[{i}]: finite differences {fd}, backward {an}"
            );
        }
    }
}

// --------------------------------------------------------------------- GELU

#[test]
fn gelu_matches_composed() {
    for (k, shape) in [[3, 7, 37], [2, 1, 16], [4, 16, 640]]
        .into_iter()
        .enumerate()
    {
        let n: usize = shape.iter().product();
        let mut r = Rng(11 + k as u64);
        let mut xv = r.normals(n, 0.0, 3.0);
        // the far tails and zero
        xv[0] = -12.0;
        xv[1] = 9.0;
        xv[2] = 0.0;
        xv[3] = -5.5;
        let dev = Device::flex();
        let x = tensor(xv.clone(), shape, &dev);
        assert_close(
            &format!("gelu {shape:?}"),
            &host(fused::gelu(x.clone())),
            &host(activation::gelu(x)),
        );

        let dev = ad();
        let w = tensor(r.normals(n, 0.0, 1.0), shape, &dev);
        let run = |fused_op: bool| {
            let x = tensor(xv.clone(), shape, &dev).require_grad();
            let y = if fused_op {
                fused::gelu(x.clone())
            } else {
                activation::gelu(x.clone())
            };
            let g = (y.clone() * w.clone()).sum().backward();
            [host(y), host(x.grad(&g).unwrap())]
        };
        let (f, c) = (run(true), run(false));
        assert_close(&format!("gelu {shape:?} (autodiff)"), &f[0], &c[0]);
        assert_close(&format!("dgelu {shape:?}"), &f[1], &c[1]);
    }
}

/// GELU's far negative tail: no subnormal values or gradients (exp's clamp
/// keeps phi(x) >= ~5e-39 there, so a small dL/dy made dx subnormal).
#[test]
fn gelu_has_no_subnormals() {
    let xv: Vec<f32> = (0..400).map(|i| -11.0 - 0.01 * i as f32).collect();
    let dev = ad();
    let x = tensor(xv, [400], &dev).require_grad();
    let y = fused::gelu(x.clone());
    let g = y.clone().mul_scalar(0.01).sum().backward();
    for (what, v) in [("y", host(y)), ("dx", host(x.grad(&g).unwrap()))] {
        assert!(!v.iter().any(|v| v.is_subnormal()), "subnormal gelu {what}");
    }
}

// --------------------------------------------------------- SiLU, softplus

/// Fused `op` against burn's composed `want`, values and gradients, on the
/// shapes of the GELU test (the last runs in parallel) with far tails, zero
/// and (for softplus) both sides of the threshold.
fn check_activation(
    name: &str,
    fused_op: impl Fn(Tensor<3>) -> Tensor<3>,
    composed: impl Fn(Tensor<3>) -> Tensor<3>,
) {
    for (k, shape) in [[3, 7, 37], [2, 1, 16], [4, 16, 640]]
        .into_iter()
        .enumerate()
    {
        let n: usize = shape.iter().product();
        let mut r = Rng(91 + k as u64);
        let mut xv = r.normals(n, 0.0, 4.0);
        xv[..10].copy_from_slice(&[
            -100.0, -30.0, -12.0, 0.0, 9.0, 19.99, 20.0, 20.01, 45.0, 100.0,
        ]);
        let dev = Device::flex();
        let x = tensor(xv.clone(), shape, &dev);
        let what = format!("{name} {shape:?}");
        assert_close(&what, &host(fused_op(x.clone())), &host(composed(x)));

        let dev = ad();
        let w = tensor(r.normals(n, 0.0, 1.0), shape, &dev);
        let run = |fused: bool| {
            let x = tensor(xv.clone(), shape, &dev).require_grad();
            let y = if fused {
                fused_op(x.clone())
            } else {
                composed(x.clone())
            };
            let g = (y.clone() * w.clone()).sum().backward();
            [host(y), host(x.grad(&g).unwrap())]
        };
        let (f, c) = (run(true), run(false));
        assert_close(&format!("{what} (autodiff)"), &f[0], &c[0]);
        assert_close(&format!("d{what}"), &f[1], &c[1]);
        let sub = f.iter().flatten().filter(|v| v.is_subnormal()).count();
        assert_eq!(sub, 0, "{what}: subnormal values or gradients");
    }
}

#[test]
fn silu_matches_composed() {
    check_activation("silu", fused::silu, activation::silu);
}

#[test]
fn softplus_matches_composed() {
    check_activation(
        "softplus",
        |x| fused::softplus(x, 1.0),
        |x| activation::softplus(x, 1.0),
    );
    // beta != 1 moves the threshold to x > 20 / beta
    check_activation(
        "softplus b2",
        |x| fused::softplus(x, 2.0),
        |x| activation::softplus(x, 2.0),
    );
}

// ----------------------------------------------------------- masked softmax

/// Additive padding mask [b, 1, 1, s] as attention builds it: item 1 has a
/// padded tail, item 2 (if any) is fully masked, the rest unmasked; `neg`
/// is the masked value.
fn padding_mask(b: usize, s: usize, neg: f32) -> Vec<f32> {
    let mut m = vec![0f32; b * s];
    for bi in 0..b {
        for j in 0..s {
            let masked = match bi % 3 {
                1 => j >= s / 2,
                2 => true,
                _ => false,
            };
            if masked {
                m[bi * s + j] = neg;
            }
        }
    }
    m
}

#[test]
fn masked_softmax_matches_composed() {
    // [B, H, Sq, Sk]: Sk 37 not a multiple of 16; the last is large enough
    // to run in parallel.
    let shapes = [[3, 2, 5, 37], [3, 1, 1, 16], [2, 4, 80, 80]];
    for (k, [b, h, q, s]) in shapes.into_iter().enumerate() {
        let n = b * h * q * s;
        let mut r = Rng(31 + k as u64);
        let xv = r.normals(n, 0.0, 4.0);
        let scale = 1.0 / 8f64.sqrt();
        for neg in [MASKED, -1e30] {
            let mv = padding_mask(b, s, neg);
            let what = format!("{:?} mask {neg}", [b, h, q, s]);

            let dev = Device::flex();
            let x = tensor(xv.clone(), [b, h, q, s], &dev);
            let m = tensor(mv.clone(), [b, 1, 1, s], &dev);
            let want = host(fused::composed_masked_softmax(x.clone(), scale, m.clone()));
            // a fully masked row comes out uniform, as in the composed op
            if b > 2 {
                let row = &want[2 * h * q * s..][..s];
                assert!(row.iter().all(|p| (p - 1.0 / s as f32).abs() < 1e-6));
            }
            assert_close(
                &format!("p {what}"),
                &host(fused::masked_softmax_fused(x, scale, m)),
                &want,
            );

            let dev = ad();
            let w = tensor(r.normals(n, 0.0, 1.0), [b, h, q, s], &dev);
            let run = |fused_op: bool| {
                let x = tensor(xv.clone(), [b, h, q, s], &dev).require_grad();
                let m = tensor(mv.clone(), [b, 1, 1, s], &dev);
                let p = if fused_op {
                    fused::masked_softmax_fused(x.clone(), scale, m)
                } else {
                    fused::composed_masked_softmax(x.clone(), scale, m)
                };
                let g = (p.clone() * w.clone()).sum().backward();
                [host(p), host(x.grad(&g).unwrap())]
            };
            let (f, c) = (run(true), run(false));
            assert_close(&format!("p {what} (autodiff)"), &f[0], &c[0]);
            assert_close(&format!("dx {what}"), &f[1], &c[1]);
        }
    }
}

/// A tracked additive term (padding mask plus a learned [B, 1, Sq, Sk]
/// bias, as the graph encoder passes) gets its gradient summed over heads.
#[test]
fn masked_softmax_bias_gradient_matches_composed() {
    let (b, h, q, s) = (3, 4, 6, 21);
    let mut r = Rng(5);
    let xv = r.normals(b * h * q * s, 0.0, 3.0);
    let bv = r.normals(b * q * s, 0.0, 1.0);
    let mv = padding_mask(b, s, MASKED);
    let dev = ad();
    let w = tensor(r.normals(b * h * q * s, 0.0, 1.0), [b, h, q, s], &dev);
    let run = |fused_op: bool| {
        let x = tensor(xv.clone(), [b, h, q, s], &dev).require_grad();
        let bias = tensor(bv.clone(), [b, 1, q, s], &dev).require_grad();
        let add = tensor(mv.clone(), [b, 1, 1, s], &dev) + bias.clone();
        let p = if fused_op {
            fused::masked_softmax_fused(x.clone(), 0.5, add)
        } else {
            fused::composed_masked_softmax(x.clone(), 0.5, add)
        };
        let g = (p.clone() * w.clone()).sum().backward();
        [
            host(p),
            host(x.grad(&g).unwrap()),
            host(bias.grad(&g).unwrap()),
        ]
    };
    let (f, c) = (run(true), run(false));
    for (i, name) in ["p", "dx", "dbias"].iter().enumerate() {
        assert_close(name, &f[i], &c[i]);
    }
}

/// Masked (and vanishing) probabilities come out as exact zeros, never
/// subnormals: a subnormal in p or its gradient makes every later matmul
/// that reads it (p @ V, dp = g V^T, dV = p^T g) take x86's microcode assist
/// per operation, which is what made attention with the fused softmax slower.
#[test]
fn masked_softmax_has_no_subnormals() {
    let (b, h, q, s) = (3, 4, 9, 40);
    let n = b * h * q * s;
    let mut r = Rng(77);
    let xv = r.normals(n, 0.0, 4.0);
    let mv = padding_mask(b, s, MASKED);
    let sub = |v: &[f32]| v.iter().filter(|x| x.is_subnormal()).count();
    let dev = ad();
    let w = tensor(r.normals(n, 0.0, 1.0), [b, h, q, s], &dev);
    let x = tensor(xv.clone(), [b, h, q, s], &dev).require_grad();
    let m = tensor(mv.clone(), [b, 1, 1, s], &dev);
    let p = fused::masked_softmax_fused(x.clone(), 0.125, m);
    let g = (p.clone() * w).sum().backward();
    let (p, dx) = (host(p), host(x.grad(&g).unwrap()));
    assert_eq!(sub(&p), 0, "subnormal probabilities");
    assert_eq!(sub(&dx), 0, "subnormal gradients");
    // item 1's padded tail is exactly zero, with a zero gradient
    let row = &p[h * q * s..][..s];
    assert!(row[s / 2..].iter().all(|&v| v == 0.0), "{row:?}");
    let row = &dx[h * q * s..][..s];
    assert!(row[s / 2..].iter().all(|&v| v == 0.0), "{row:?}");
}

#[test]
fn linear_matches_burns_linear() {
    let dev = Device::flex();
    let mut r = Rng(11);
    // Widths on and off the 16-column split, rows on both sides of the
    // 48-row switch to burn's own product, and a layer without bias.
    for (rows, k, n, bias) in [
        (5, 7, 3, true),
        (37, 312, 312, true),
        (37, 64, 1200, true),
        (60, 40, 50, true),
        (6, 20, 64, false),
    ] {
        let layer = burn::nn::LinearConfig::new(k, n).with_bias(bias).init(&dev);
        let x = tensor(r.normals(2 * rows * k, 0.0, 1.0), [2, rows, k], &dev);
        // A transposed view as well: the fused path copies it dense first.
        let xt = tensor(r.normals(2 * rows * k, 0.0, 1.0), [2, k, rows], &dev).swap_dims(1, 2);
        for x in [x, xt] {
            let got = host(fused::linear(&layer, x.clone()));
            let want = host(layer.forward(x));
            assert_close_tol(&format!("linear {rows}x{k}x{n}"), &got, &want, 1e-5);
        }
    }
}
