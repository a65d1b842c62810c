//! The fused selective scan against two oracles: the tensor-op scan of
//! `cosmo::scan::naive` (forward and autodiff gradients, 1e-5 relative) and
//! a plain f64 loop written here (finite differences of the fused backward).

use burn::prelude::*;
use burn::tensor::Gradients;
use cosmo::scan::{self, naive};

mod common;
use common::max_abs_diff;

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
    fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.normal()).collect()
    }
}

/// Host copy of one problem: u, delta [bs, t, e] (zero at padded steps),
/// a [e, n] negative, b, c [bs, t, n], d [e], and a weight w for the loss.
#[derive(Clone)]
struct Problem {
    dims: [usize; 4],
    u: Vec<f32>,
    delta: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
    d: Vec<f32>,
}

impl Problem {
    /// `valid(bi, t)` false marks a padded step.
    fn random(seed: u64, [bs, t, e, n]: [usize; 4], valid: impl Fn(usize, usize) -> bool) -> Self {
        let mut r = Rng(seed);
        let mut u = r.normals(bs * t * e);
        let mut delta: Vec<f32> = r
            .normals(bs * t * e)
            .iter()
            .map(|x| (1.0 + x.exp()).ln())
            .collect();
        for bi in 0..bs {
            for ti in 0..t {
                if !valid(bi, ti) {
                    let row = (bi * t + ti) * e;
                    u[row..row + e].fill(0.0);
                    delta[row..row + e].fill(0.0);
                }
            }
        }
        let a = r.normals(e * n).iter().map(|x| -(0.5 * x).exp()).collect();
        Problem {
            dims: [bs, t, e, n],
            u,
            delta,
            a,
            b: r.normals(bs * t * n),
            c: r.normals(bs * t * n),
            d: r.normals(e),
        }
    }
}

/// The problem's tensors on one device, optionally tracked.
#[derive(Clone)]
struct Inputs {
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
}

impl Inputs {
    fn new(p: &Problem, dev: &Device, track: bool) -> Self {
        let [bs, t, e, n] = p.dims;
        let t3 = |v: &Vec<f32>, s: [usize; 3]| {
            let x = Tensor::<3>::from_data(TensorData::new(v.clone(), s), dev);
            if track {
                x.require_grad()
            } else {
                x
            }
        };
        let a = Tensor::<2>::from_data(TensorData::new(p.a.clone(), [e, n]), dev);
        let d = Tensor::<1>::from_data(TensorData::new(p.d.clone(), [e]), dev);
        Inputs {
            u: t3(&p.u, [bs, t, e]),
            delta: t3(&p.delta, [bs, t, e]),
            a: if track { a.require_grad() } else { a },
            b: t3(&p.b, [bs, t, n]),
            c: t3(&p.c, [bs, t, n]),
            d: if track { d.require_grad() } else { d },
        }
    }
    fn scan(&self, fused: bool) -> Tensor<3> {
        let f = if fused {
            scan::selective_scan
        } else {
            naive::selective_scan
        };
        f(
            self.u.clone(),
            self.delta.clone(),
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            self.d.clone(),
        )
    }
    fn final_state(&self, fused: bool) -> Tensor<3> {
        let f = if fused {
            scan::selective_scan_final_state
        } else {
            naive::selective_scan_final_state
        };
        f(
            self.u.clone(),
            self.delta.clone(),
            self.a.clone(),
            self.b.clone(),
        )
    }
    /// Gradients of (u, delta, a, b, c, d), absent ones empty.
    fn grads(&self, g: &Gradients) -> [Vec<f32>; 6] {
        let h = |t: Option<Tensor<3>>| t.map(host).unwrap_or_default();
        [
            h(self.u.grad(g)),
            h(self.delta.grad(g)),
            self.a.grad(g).map(host).unwrap_or_default(),
            h(self.b.grad(g)),
            h(self.c.grad(g)),
            self.d.grad(g).map(host).unwrap_or_default(),
        ]
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// max |got - want| / max |want| (NaN if either holds a NaN).
fn rel_err(got: &[f32], want: &[f32]) -> f32 {
    // A NaN in `want` is dropped here but makes the difference NaN.
    let scale = want.iter().fold(0f32, |m, x| m.max(x.abs())).max(1e-30);
    max_abs_diff(got, want) / scale
}

/// Batch item 1 is padded at the end, item 2 at the start and in the middle
/// (the [x | flip(x)] layouts of RSS/CS3 put padding in either place).
fn padded(bi: usize, t: usize, steps: usize) -> bool {
    match bi % 3 {
        0 => true,
        1 => t < steps - 3,
        _ => t >= 2 && t != steps / 2,
    }
}

const SHAPES: [[usize; 4]; 3] = [[3, 9, 37, 5], [2, 12, 40, 16], [1, 5, 16, 3]];
const NAMES: [&str; 6] = ["u", "delta", "a", "b", "c", "d"];

#[test]
fn fused_forward_matches_naive() {
    let dev = Device::flex();
    for (i, dims) in SHAPES.into_iter().enumerate() {
        let p = Problem::random(11 + i as u64, dims, |b, t| padded(b, t, dims[1]));
        let x = Inputs::new(&p, &dev, false);
        let err = rel_err(&host(x.scan(true)), &host(x.scan(false)));
        assert!(err < 1e-5, "y, dims {dims:?}: relative error {err}");
        let err = rel_err(&host(x.final_state(true)), &host(x.final_state(false)));
        assert!(err < 1e-5, "h_T, dims {dims:?}: relative error {err}");
    }
}

#[test]
fn fused_backward_matches_naive() {
    let dev = Device::flex().autodiff();
    for (i, dims) in SHAPES.into_iter().enumerate() {
        let [bs, t, e, n] = dims;
        let p = Problem::random(23 + i as u64, dims, |b, s| padded(b, s, t));
        let mut r = Rng(99);
        let wy = Tensor::<3>::from_data(TensorData::new(r.normals(bs * t * e), [bs, t, e]), &dev);
        let wh = Tensor::<3>::from_data(TensorData::new(r.normals(bs * e * n), [bs, e, n]), &dev);
        for final_state in [false, true] {
            let run = |fused: bool| {
                let x = Inputs::new(&p, &dev, true);
                let loss = if final_state {
                    (x.final_state(fused) * wh.clone()).sum()
                } else {
                    (x.scan(fused) * wy.clone()).sum()
                };
                x.grads(&loss.backward())
            };
            let (gf, gn) = (run(true), run(false));
            for k in 0..6 {
                if final_state && k >= 4 {
                    assert!(
                        gf[k].is_empty() && gn[k].is_empty(),
                        "h_T does not depend on {}",
                        NAMES[k]
                    );
                    continue;
                }
                assert!(!gn[k].is_empty(), "naive gave no gradient for {}", NAMES[k]);
                let err = rel_err(&gf[k], &gn[k]);
                assert!(
                    err < 1e-5,
                    "d{} (final_state {final_state}, dims {dims:?}): relative error {err}",
                    NAMES[k]
                );
            }
        }
    }
}

/// Views as the network produces them: b and c narrowed out of one
/// projection (strided rows, no copy) and delta transposed (copied).
#[test]
fn fused_accepts_strided_views() {
    let dev = Device::flex();
    let (bs, t, e, n) = (2, 7, 20, 4);
    let p = Problem::random(5, [bs, t, e, n], |_, _| true);
    let x = Inputs::new(&p, &dev, false);
    let bc = Tensor::cat(vec![x.c.clone(), x.b.clone(), x.c.clone()], 2);
    let b = bc.clone().narrow(2, n, n);
    let c = bc.narrow(2, 2 * n, n);
    let delta = x.delta.clone().swap_dims(1, 2).into_data();
    let delta = Tensor::<3>::from_data(delta, &dev).swap_dims(1, 2);
    let y = scan::selective_scan(
        x.u.clone(),
        delta.clone(),
        x.a.clone(),
        b.clone(),
        c,
        x.d.clone(),
    );
    assert!(rel_err(&host(y), &host(x.scan(false))) < 1e-5);
    let h = scan::selective_scan_final_state(x.u.clone(), delta, x.a.clone(), b);
    assert!(rel_err(&host(h), &host(x.final_state(false))) < 1e-5);
}

/// Padded steps (delta = u = 0) leave the state untouched: the outputs at
/// valid steps and the final state equal those of the compacted sequence.
#[test]
fn padding_leaves_results_unchanged() {
    let dev = Device::flex();
    let (t, e, n) = (11, 19, 6);
    let keep: Vec<usize> = (0..t).filter(|&s| padded(2, s, t)).collect();
    let p = Problem::random(7, [1, t, e, n], |_, s| padded(2, s, t));
    // The compact problem: valid steps only.
    let pick = |v: &Vec<f32>, w: usize| {
        keep.iter()
            .flat_map(|&s| v[s * w..(s + 1) * w].to_vec())
            .collect::<Vec<_>>()
    };
    let q = Problem {
        dims: [1, keep.len(), e, n],
        u: pick(&p.u, e),
        delta: pick(&p.delta, e),
        b: pick(&p.b, n),
        c: pick(&p.c, n),
        ..p.clone()
    };
    let (xp, xq) = (Inputs::new(&p, &dev, false), Inputs::new(&q, &dev, false));
    for fused in [true, false] {
        let (yp, yq) = (host(xp.scan(fused)), host(xq.scan(fused)));
        assert!(
            rel_err(&pick(&yp, e), &yq) < 1e-6,
            "outputs at valid steps (fused {fused})"
        );
        let (hp, hq) = (host(xp.final_state(fused)), host(xq.final_state(fused)));
        assert!(rel_err(&hp, &hq) < 1e-6, "final state (fused {fused})");
    }
}

/// The recurrence in f64 loops, independent of burn: returns
/// sum(wy * y) + sum(wh * h_T).
fn reference_loss(p: &Problem, wy: &[f32], wh: &[f32], x: &[Vec<f64>; 6]) -> f64 {
    let [bs, t, e, n] = p.dims;
    let [u, delta, a, b, c, d] = x;
    let mut loss = 0.0;
    for bi in 0..bs {
        for ei in 0..e {
            let mut h = vec![0f64; n];
            for s in 0..t {
                let i = (bi * t + s) * e + ei;
                let mut y = d[ei] * u[i];
                for k in 0..n {
                    let j = (bi * t + s) * n + k;
                    h[k] = (delta[i] * a[ei * n + k]).exp() * h[k] + delta[i] * b[j] * u[i];
                    y += c[j] * h[k];
                }
                loss += wy[i] as f64 * y;
            }
            for k in 0..n {
                loss += wh[(bi * e + ei) * n + k] as f64 * h[k];
            }
        }
    }
    loss
}

#[test]
fn fused_backward_matches_finite_differences() {
    let dev = Device::flex().autodiff();
    let dims = [2, 4, 3, 2];
    let [bs, t, e, n] = dims;
    let p = Problem::random(3, dims, |b, s| b == 0 || s != 1);
    let mut r = Rng(41);
    let (wy, wh) = (r.normals(bs * t * e), r.normals(bs * e * n));
    let x = Inputs::new(&p, &dev, true);
    let wyt = Tensor::<3>::from_data(TensorData::new(wy.clone(), [bs, t, e]), &dev);
    let wht = Tensor::<3>::from_data(TensorData::new(wh.clone(), [bs, e, n]), &dev);
    let loss = (x.scan(true) * wyt).sum() + (x.final_state(true) * wht).sum();
    let fused = x.grads(&loss.backward());
    let base: [Vec<f64>; 6] =
        [&p.u, &p.delta, &p.a, &p.b, &p.c, &p.d].map(|v| v.iter().map(|&x| x as f64).collect());
    let eps = 1e-6;
    for k in 0..6 {
        let fd: Vec<f32> = (0..base[k].len())
            .map(|i| {
                let (mut hi, mut lo) = (base.clone(), base.clone());
                hi[k][i] += eps;
                lo[k][i] -= eps;
                ((reference_loss(&p, &wy, &wh, &hi) - reference_loss(&p, &wy, &wh, &lo))
                    / (2.0 * eps)) as f32
            })
            .collect();
        let err = rel_err(&fused[k], &fd);
        assert!(
            err < 1e-4,
            "d{}: fused vs finite differences, relative error {err}",
            NAMES[k]
        );
    }
}
