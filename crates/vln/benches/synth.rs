//! Synthetic-world generation speed: houses + episodes, then every view
//! feature (36 x 1768 per viewpoint), then (with SYNTH_BENCH_WRITE=1) the
//! whole folder on disk. Medians of 3 runs; threads = rayon's default
//! (RAYON_NUM_THREADS to change). Target: 100 houses with features < 60 s.

use std::time::Instant;

use rayon::prelude::*;
use vln::synth::{generate, write::write_world, SynthConfig};

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    let houses: usize = std::env::var("SYNTH_BENCH_HOUSES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let cfg = SynthConfig {
        houses,
        ..SynthConfig::default()
    };
    let (mut gen, mut feat, mut write) = (vec![], vec![], vec![]);
    let mut vps = 0;
    for run in 0..3 {
        let t = Instant::now();
        let w = generate(&SynthConfig {
            seed: run,
            ..cfg.clone()
        });
        gen.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let keys: Vec<(usize, usize)> = (0..w.houses.len())
            .flat_map(|h| (0..w.houses[h].n()).map(move |v| (h, v)))
            .collect();
        vps = keys.len();
        let sum: f64 = keys
            .par_iter()
            .map(|&(h, v)| w.view_features(h, v)[0] as f64)
            .sum();
        std::hint::black_box(sum);
        feat.push(t.elapsed().as_secs_f64());
        if std::env::var("SYNTH_BENCH_WRITE").is_ok_and(|v| v == "1") {
            let dir = std::env::temp_dir().join(format!("synth_bench_{}", std::process::id()));
            let t = Instant::now();
            write_world(&w, &dir, None).expect("write");
            write.push(t.elapsed().as_secs_f64());
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
    let threads = rayon::current_num_threads();
    println!("synth bench: {houses} houses, {vps} viewpoints, {threads} threads, median of 3");
    println!(
        "  generate (houses + R2R + REVERIE episodes): {:.2} s",
        median(gen.clone())
    );
    println!(
        "  view features (36 x 1768 per viewpoint):   {:.2} s",
        median(feat.clone())
    );
    println!(
        "  generate + features:                       {:.2} s",
        median(gen) + median(feat)
    );
    if !write.is_empty() {
        println!(
            "  write_world (JSON + BBox + HDF5, gzip):    {:.2} s",
            median(write)
        );
    }
}
