//! The fused ops (`cosmo::fused`: LayerNorm, masked softmax, GELU) against
//! their composed forms, which burn runs as one kernel per elementary op,
//! at the shapes of a paper-sized COSMO batch-8 step: forward, and forward
//! plus backward, per application (a chain of ten before each read).
//! Medians in ms, both measured in the same run.
//!
//! cargo bench -p cosmo --bench fused
//! FUSED_BENCH_DEVICE=vulkan:cpu cargo bench -p cosmo --features gpu --bench fused
//!
//! `FUSED_BENCH_DEVICE` names the device as `--device` does (default cpu;
//! on the GPU backend the fused ops are cosmo's CubeCL kernels), and
//! `FUSED_BENCH_REPS` the repeats (default 21).

use burn::module::Param;
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;
use burn::tensor::{activation, Distribution};
use cosmo::bench::{bench_device, median_ms};
use cosmo::fused;

/// One op, fused or composed, on an input x (tracked or not).
type Op<'a> = &'a dyn Fn(Tensor<4>, bool) -> Tensor<4>;

/// Waits for the device: reads a value (on a GPU `into_data` alone returns
/// before the work is done).
fn sync<const D: usize>(t: Tensor<D>) {
    let _ = t.sum().into_scalar::<f32>();
}

/// Applications of an op per timed run: one read of the result waits for
/// the device, a fixed cost (a reduction and a copy to the host, several
/// ms on lavapipe) that a single op would drown in.
const CHAIN: usize = 10;

/// `op` applied CHAIN times in a row.
fn chain(op: Op, x: Tensor<4>, tracked: bool) -> Tensor<4> {
    (0..CHAIN).fold(x, |x, _| op(x, tracked))
}

/// Forward, then forward+backward, of one application: medians in ms of a
/// chain of CHAIN, divided by CHAIN.
fn time(op: Op, shape: [usize; 4], dev: &Device, reps: usize) -> [f64; 2] {
    let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), dev);
    let fwd = median_ms(reps, || x.clone(), |x| sync(chain(op, x, false)));
    let ad = dev.clone().autodiff();
    let xa = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &ad);
    let w = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &ad);
    let both = median_ms(
        reps,
        || xa.clone().require_grad(),
        |x| {
            let g = (chain(op, x.clone(), true) * w.clone()).sum().backward();
            sync(x.grad(&g).expect("x has a gradient"));
        },
    );
    [fwd, both].map(|ms| ms / CHAIN as f64)
}

fn row(what: &str, fused: [f64; 2], composed: [f64; 2]) {
    println!(
        "{what:<40} forward {:8.3} vs {:8.3} ms ({:5.1}x)   forward+backward {:8.3} vs {:8.3} ms ({:5.1}x)",
        fused[0],
        composed[0],
        composed[0] / fused[0],
        fused[1],
        composed[1],
        composed[1] / fused[1],
    );
}

fn main() {
    let dev = bench_device("FUSED_BENCH_DEVICE");
    let reps: usize = std::env::var("FUSED_BENCH_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(21);
    println!("fused vs composed on {dev:?}, medians of {reps} (ms)");
    // Paper-sized COSMO, batch 8: 80 text tokens, hidden 312, FFN 1200, 12
    // heads; DUET's hidden 768.
    for hidden in [312, 768] {
        let ln = |dev: &Device| -> LayerNorm {
            let mut ln = LayerNormConfig::new(hidden).init(dev);
            // A leaf of its own (a mapped param is not: its tape would be
            // consumed by the first backward).
            ln.gamma = Param::from_tensor(Tensor::full([hidden], 1.5, dev));
            ln
        };
        let (ln, ln_ad) = (ln(&dev), ln(&dev.clone().autodiff()));
        let pick = |tracked: bool| if tracked { ln_ad.clone() } else { ln.clone() };
        let fused_op = |x: Tensor<4>, t: bool| fused::layer_norm(&pick(t), x);
        let composed = |x: Tensor<4>, t: bool| pick(t).forward(x);
        let shape = [8, 1, 80, hidden];
        row(
            &format!("LayerNorm [8, 80, {hidden}]"),
            time(&fused_op, shape, &dev, reps),
            time(&composed, shape, &dev, reps),
        );
    }
    let shape = [8, 12, 80, 80];
    let mask = |dev: &Device| {
        // Keys past 60 padded, broadcast over heads and queries.
        let m: Vec<f32> = (0..80).map(|k| if k < 60 { 0.0 } else { -1e9 }).collect();
        Tensor::<1>::from_floats(m.as_slice(), dev)
            .reshape([1, 1, 1, 80])
            .expand([8, 1, 1, 80])
    };
    let (mask, mask_ad) = (mask(&dev), mask(&dev.clone().autodiff()));
    let pick = |tracked: bool| {
        if tracked {
            mask_ad.clone()
        } else {
            mask.clone()
        }
    };
    let fused_op = |x: Tensor<4>, t: bool| fused::masked_softmax_fused(x, 0.125, pick(t));
    let composed = |x: Tensor<4>, t: bool| fused::composed_masked_softmax(x, 0.125, pick(t));
    row(
        "masked softmax [8, 12, 80, 80]",
        time(&fused_op, shape, &dev, reps),
        time(&composed, shape, &dev, reps),
    );
    let shape = [8, 1, 80, 1200];
    row(
        "GELU [8, 80, 1200]",
        time(&|x, _| fused::gelu(x), shape, &dev, reps),
        time(&|x, _| activation::gelu(x), shape, &dev, reps),
    );
}
