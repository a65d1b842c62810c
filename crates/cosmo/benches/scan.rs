//! Fused vs naive selective scan at the shapes COSMO runs (E = 624, N = 16;
//! RSS over 2 * 37 steps, CS3 over 2 * 40 text steps), batch 1 and 8.
//! Prints medians over repeats and the fused speedup.
//!
//! cargo bench -p cosmo --bench scan [-- FILTER]   (FILTER e.g. "CS3 b8")
//!
//! `SCAN_BENCH_DEVICE` names the device as `--device` does (default cpu;
//! with `--features gpu`, e.g. `vulkan:cpu` times the CubeCL kernels
//! against the composed ops), `SCAN_BENCH_REPS` the fused repeats (default
//! 21; the naive ones are a third of them, at least one).

use burn::prelude::*;
use burn::tensor::Distribution;
use cosmo::scan::{self, naive};
use std::time::Instant;

const E: usize = 624;
const N: usize = 16;

struct Inputs {
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
    w: Tensor<3>,
}

fn inputs(bs: usize, t: usize, dev: &Device, track: bool) -> Inputs {
    let r = |s: [usize; 3]| Tensor::<3>::random(s, Distribution::Normal(0.0, 1.0), dev);
    let g = |x: Tensor<3>| if track { x.require_grad() } else { x };
    let delta = burn::tensor::activation::softplus(r([bs, t, E]), 1.0);
    let a = Tensor::<2>::random([E, N], Distribution::Normal(0.0, 1.0), dev)
        .abs()
        .neg();
    let d = Tensor::<1>::ones([E], dev);
    Inputs {
        u: g(r([bs, t, E])),
        delta: g(delta),
        a: if track { a.require_grad() } else { a },
        b: g(r([bs, t, N])),
        c: g(r([bs, t, N])),
        d: if track { d.require_grad() } else { d },
        w: r([bs, t, E]),
    }
}

/// Median wall time in ms of `f` (after one warm-up run); `SCAN_BENCH_MIN=1`
/// reports the minimum instead (steadier on a loaded machine).
fn median_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    if repeats == 0 {
        return f64::NAN;
    }
    f();
    let mut ts: Vec<f64> = (0..repeats)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    if std::env::var_os("SCAN_BENCH_MIN").is_some() {
        ts[0]
    } else {
        ts[repeats / 2]
    }
}

/// Waits for `t`: reads a value of it. On a GPU `into_data` returns before
/// the device is done; only reading the data waits.
fn sync(t: Tensor<3>) {
    let _ = t.sum().into_scalar::<f32>();
}

/// `SCAN_BENCH_FUSED_ONLY=1` skips the naive runs (for profiling the kernels).
fn fused_only() -> bool {
    std::env::var_os("SCAN_BENCH_FUSED_ONLY").is_some()
}

fn row(what: &str, fused: f64, naive: f64) {
    println!(
        "{what:<44} fused {fused:9.3} ms   naive {naive:9.3} ms   speedup {:6.1}x",
        naive / fused
    );
}

fn bench(bs: usize, t: usize, label: &str, dev: &Device) {
    let ad = dev.clone().autodiff();
    let x = inputs(bs, t, dev, false);
    let fused_reps: usize = std::env::var("SCAN_BENCH_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(21);
    let reps = |fused: bool| {
        if fused {
            fused_reps
        } else if fused_only() {
            0
        } else {
            (fused_reps / 3).max(1)
        }
    };

    let fwd = |fused: bool| {
        median_ms(reps(fused), || {
            let f = if fused {
                scan::selective_scan
            } else {
                naive::selective_scan
            };
            let y = f(
                x.u.clone(),
                x.delta.clone(),
                x.a.clone(),
                x.b.clone(),
                x.c.clone(),
                x.d.clone(),
            );
            sync(y);
        })
    };
    row(
        &format!("{label} b{bs} T{t}: y forward"),
        fwd(true),
        fwd(false),
    );

    let fin = |fused: bool| {
        median_ms(reps(fused), || {
            let f = if fused {
                scan::selective_scan_final_state
            } else {
                naive::selective_scan_final_state
            };
            sync(f(x.u.clone(), x.delta.clone(), x.a.clone(), x.b.clone()));
        })
    };
    row(
        &format!("{label} b{bs} T{t}: h_T forward"),
        fin(true),
        fin(false),
    );

    let xa = inputs(bs, t, &ad, true);
    let train = |fused: bool, final_state: bool| {
        median_ms(reps(fused), || {
            let x = &xa;
            let loss = if final_state {
                let f = if fused {
                    scan::selective_scan_final_state
                } else {
                    naive::selective_scan_final_state
                };
                f(x.u.clone(), x.delta.clone(), x.a.clone(), x.b.clone()).sum()
            } else {
                let f = if fused {
                    scan::selective_scan
                } else {
                    naive::selective_scan
                };
                (f(
                    x.u.clone(),
                    x.delta.clone(),
                    x.a.clone(),
                    x.b.clone(),
                    x.c.clone(),
                    x.d.clone(),
                ) * x.w.clone())
                .sum()
            };
            let g = loss.backward();
            sync(x.u.grad(&g).unwrap());
        })
    };
    row(
        &format!("{label} b{bs} T{t}: y forward+backward"),
        train(true, false),
        train(false, false),
    );
    row(
        &format!("{label} b{bs} T{t}: h_T forward+backward"),
        train(true, true),
        train(false, true),
    );
}

fn main() {
    let dev = cosmo::bench::bench_device("SCAN_BENCH_DEVICE");
    println!(
        "selective scan on {dev:?}, E = {E}, N = {N}, rayon threads = {}",
        rayon::current_num_threads()
    );
    // Optional filter, e.g. `cargo bench -p cosmo --bench scan -- b8`.
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    for bs in [1, 8] {
        for (t, label) in [(74, "RSS"), (80, "CS3")] {
            let name = format!("{label} b{bs}");
            if filter.iter().all(|f| name.contains(f.as_str())) {
                bench(bs, t, label, &dev);
            }
        }
    }
}
