//! `cosmo bench`: medians of text encoding, one navigation step and one
//! training step of the paper-sized COSMO (see `cosmo::bench`); `--export`
//! writes weights, inputs and outputs for bench/torch/compare.py.

use std::path::PathBuf;

use anyhow::Context;

use cosmo::bench::{self, Repeats};

#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Repeats of text encoding and of each navigation step.
    #[arg(long, default_value_t = 20)]
    pub reps: usize,
    /// Repeats of the training step.
    #[arg(long, default_value_t = 3)]
    pub train_reps: usize,
    /// Write weights.safetensors, inputs.json and reference.json here first.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Measure one thing only (for profilers): text, nav1, nav8 or train8.
    #[arg(long)]
    pub only: Option<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(dir) = &a.export {
        bench::export(dir, &bench::bench_config())?;
        eprintln!("exported weights, inputs and outputs to {}", dir.display());
    }
    if let Some(part) = &a.only {
        let ms = bench::run_one(part, a.reps, a.train_reps).with_context(|| {
            format!("unknown --only `{part}` (expected text, nav1, nav8 or train8)")
        })?;
        println!("{part}: {ms:.2} ms (median)");
        return Ok(());
    }
    let r = bench::run(Repeats {
        text: a.reps.div_ceil(2),
        nav: a.reps,
        train: a.train_reps,
    });
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!(
        "{} on {}, {} threads, medians (ms)",
        r.model, r.backend, r.threads
    );
    let rows = [
        (
            "text encoding, batch 1 (40 tokens)",
            r.text_encode_ms_b1,
            r.repeats.text,
        ),
        (
            "text encoding, batch 8",
            r.text_encode_ms_b8,
            r.repeats.text,
        ),
        ("navigation step, batch 1", r.nav_step_ms_b1, r.repeats.nav),
        ("navigation step, batch 8", r.nav_step_ms_b8, r.repeats.nav),
        (
            "training step, batch 8 (6 steps)",
            r.train_step_ms_b8,
            r.repeats.train,
        ),
    ];
    for (name, ms, n) in rows {
        println!("  {name:<36}{ms:>10.2}  (median of {n})");
    }
    println!(
        "  matmul rate: {:.1} GMAC/s at 296x312x1200, {:.1} GMAC/s at 1024^3",
        r.gemm_gmacs_ffn_b8, r.gemm_gmacs_1024
    );
    Ok(())
}
