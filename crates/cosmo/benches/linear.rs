//! `cosmo::fused::linear` against burn's `Linear::forward` at the shapes of
//! a paper-sized step (rows x d_in x d_out), one thread, medians in ms, both
//! measured in the same run. Off the side-by-side pools, so no column block
//! goes to a second core: this is the unpacked product alone.
//! Run: RAYON_NUM_THREADS=1 cargo bench -p cosmo --bench linear

use burn::nn::LinearConfig;
use burn::prelude::*;
use burn::tensor::Distribution;
use cosmo::bench::median_ms;

fn main() {
    let device = Device::flex();
    println!("rows x d_in x d_out: cosmo::fused::linear vs Linear::forward (ms)");
    for (rows, k, n) in [
        (10, 312, 312),
        (37, 312, 312),
        (37, 1200, 312),
        (37, 312, 1200),
        (48, 1200, 312),
        (64, 1200, 312),
        (200, 312, 1200),
        (296, 1200, 312),
    ] {
        let layer = LinearConfig::new(k, n).init(&device);
        let x = Tensor::<3>::random([1, rows, k], Distribution::Default, &device);
        let time = |f: &dyn Fn() -> Tensor<3>| {
            median_ms(
                2000,
                || (),
                |_| {
                    let _ = f().sum().into_scalar::<f32>();
                },
            )
        };
        let ours = time(&|| cosmo::fused::linear(&layer, x.clone()));
        let burns = time(&|| layer.forward(x.clone()));
        println!(
            "{rows:4} x {k:4} x {n:4}: {ours:.4} vs {burns:.4} ({:.2}x)",
            burns / ours
        );
    }
}
