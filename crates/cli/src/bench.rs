//! `cosmo bench`: medians of text encoding, one navigation step and one
//! training step of the paper-sized COSMO (see `cosmo::bench`); `--export`
//! writes weights, inputs and outputs for bench/torch/compare.py.

use std::path::PathBuf;

use anyhow::Context;

use cosmo::bench::{self, Repeats};
use cosmo::train::run::{prepare, train, RunOptions};
use cosmo::train::runconfig::RunConfig;

/// What `cosmo bench` measures instead of the model's step medians.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Training and evaluation throughput of a run preset (pretraining and
    /// fine-tuning samples/s, greedy evaluation episodes/s).
    Train,
}

/// One measurement of the paper-sized COSMO (`--only`).
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Part {
    /// Text encoding, batch 8.
    #[value(name = "text")]
    Text,
    /// One navigation step, batch 1.
    #[value(name = "nav1")]
    Nav1,
    /// One navigation step, batch 8.
    #[value(name = "nav8")]
    Nav8,
    /// One training step, batch 8.
    #[value(name = "train8")]
    Train8,
}

impl Part {
    fn name(self) -> &'static str {
        match self {
            Part::Text => "text",
            Part::Nav1 => "nav1",
            Part::Nav8 => "nav8",
            Part::Train8 => "train8",
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Measure something other than the model's step medians.
    #[arg(value_enum)]
    pub what: Option<What>,
    /// With `train`: the run preset (default: the demo's COSMO preset).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// With `train`: steps of each phase to time.
    #[arg(long, default_value_t = 20)]
    pub steps: u64,
    /// With `train`: the batch of both phases [default: the preset's].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=65536))]
    pub batch: Option<u64>,
    #[arg(long, help = crate::args::JSON_HELP)]
    pub json: bool,
    /// Repeats of text encoding and of each navigation step.
    #[arg(long, default_value_t = 20)]
    pub reps: usize,
    /// Repeats of the training step.
    #[arg(long, default_value_t = 3)]
    pub train_reps: usize,
    /// Write weights.safetensors, inputs.json and reference.json (for
    /// bench/torch/compare.py) to this folder first.
    #[arg(long, value_name = "DIR", alias = "export")]
    pub out: Option<PathBuf>,
    /// Measure one thing only (for profilers).
    #[arg(long, value_enum)]
    pub only: Option<Part>,
    /// Run bench/torch/compare.py: the PyTorch implementation on the same
    /// weights and inputs, outputs checked to 1e-4, and the ratio table
    /// (needs python3 with torch; it prints its own table).
    #[arg(long, conflicts_with = "json")]
    pub vs_torch: bool,
    /// Threads for both sides with --vs-torch.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    #[command(flatten)]
    pub device: crate::args::DeviceArg,
    #[command(flatten)]
    pub devices: crate::args::DevicesArg,
    #[command(flatten)]
    pub precision: crate::args::PrecisionArg,
}

/// compare.py in the checkout this binary was built from, or under the
/// current directory.
fn compare_script() -> anyhow::Result<PathBuf> {
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/torch/compare.py");
    let here = PathBuf::from("bench/torch/compare.py");
    [here, built]
        .into_iter()
        .find(|p| p.is_file())
        .context("bench/torch/compare.py not found (run from the repository root)")
}

/// One run of both implementations; compare.py drives this binary itself.
fn vs_torch(a: &Args) -> anyhow::Result<()> {
    let script = compare_script()?;
    let exe = std::env::current_exe().context("locating the cosmo binary")?;
    let status = std::process::Command::new("python3")
        .arg(&script)
        .arg("--cosmo")
        .arg(&exe)
        .args(["--threads", &a.threads.to_string()])
        .args(["--reps", &a.reps.to_string()])
        .args(["--train-reps", &a.train_reps.to_string()])
        .args([
            "--cosmo-device",
            &a.device.device.unwrap_or_default().to_string(),
        ])
        .status()
        .with_context(|| format!("running python3 {}", script.display()))?;
    anyhow::ensure!(
        status.success(),
        "{} failed ({status}); it needs python3 with torch installed",
        script.display()
    );
    Ok(())
}

/// Times `steps` pretraining and fine-tuning steps of a preset (no
/// checkpoints, in a temporary run folder) and one greedy evaluation.
fn train_throughput(a: &Args) -> anyhow::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => RunConfig::from_toml_file(p)?,
        None => RunConfig::from_toml_str(cosmo::train::demo::COSMO_TOML, "<demo preset>")?,
    };
    a.device.apply(&mut cfg);
    a.precision.apply(&mut cfg);
    if let Some(b) = a.batch {
        (cfg.pretrain.batch, cfg.finetune.batch) = (b as usize, b as usize);
    }
    let file = a.config.clone().unwrap_or_else(|| "<demo preset>".into());
    a.devices.apply(&mut cfg, &file)?;
    let dir = std::env::temp_dir().join(format!("cosmo_bench_train_{}", std::process::id()));
    cfg.run.out_dir = dir.clone();
    // Pretraining is timed whenever the config mixes tasks for it, even
    // where the run itself skips it (the demo presets).
    cfg.pretrain.steps = if cfg.pretrain.mix().iter().any(|w| *w > 0.0) {
        a.steps
    } else {
        0
    };
    cfg.finetune.steps = a.steps.max(1);
    cfg.finetune.eval_every = 0;
    cfg.finetune.eval_splits.truncate(1);
    let (cfg, data) = prepare(&cfg)?;
    let out = train(&cfg, &data, &RunOptions::scratch());
    let _ = std::fs::remove_dir_all(&dir);
    let out = out?;
    let pre = out.pretrain.as_ref().map(|p| p.samples_per_s());
    let ft = out.finetune.samples_per_s();
    let eval = out.evals.first();
    let threads = bench::threads();
    // What computed: the devices, opened again (the same ones train used).
    let names: Vec<String> = cfg
        .run
        .open_devices()?
        .iter()
        .map(cosmo::device::describe)
        .collect();
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "config": cfg.run.name, "device": cfg.run.device.to_string(),
                "devices": cfg.run.devices.iter().map(|d| d.to_string()).collect::<Vec<_>>(),
                "device_names": names,
                "precision": cfg.run.precision.to_string(),
                "threads": threads, "steps": a.steps,
                "batch": cfg.finetune.batch,
                "pretrain_samples_per_s": pre, "finetune_samples_per_s": ft,
                "eval_split": eval.map(|r| r.split.clone()),
                "eval_episodes_per_s": eval.map(|r| r.episodes_per_s()),
            })
        );
        return Ok(());
    }
    let on = match &cfg.run.devices[..] {
        [] => cfg.run.device.to_string(),
        ds => ds
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(" + "),
    };
    println!(
        "{} on {on} ({} threads, {}), {} steps per phase",
        cfg.run.name, threads, cfg.run.precision, a.steps
    );
    println!("  on           {}", names.join(" + "));
    if let Some(p) = pre {
        println!(
            "  pretraining  {p:>8.1} samples/s (batch {})",
            cfg.pretrain.batch
        );
    }
    println!(
        "  fine-tuning  {ft:>8.1} episodes/s (batch {}, teacher + sampled rollouts)",
        cfg.finetune.batch
    );
    if let Some(r) = eval {
        println!(
            "  evaluation   {:>8.1} episodes/s (greedy, {} episodes of {})",
            r.episodes_per_s(),
            r.episodes,
            r.split
        );
    }
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.what == Some(What::Train) {
        return train_throughput(&a);
    }
    anyhow::ensure!(
        a.batch.is_none() && a.devices.devices.is_empty(),
        "--batch and --devices time training: use them with `cosmo bench train`"
    );
    if a.vs_torch {
        anyhow::ensure!(
            a.precision.get() == cosmo::precision::Precision::F32,
            "--vs-torch compares f32 outputs to 1e-4: leave --precision out"
        );
        return vs_torch(&a);
    }
    if let Some(dir) = &a.out {
        bench::export(dir, &bench::bench_config())?;
        eprintln!("exported weights, inputs and outputs to {}", dir.display());
    }
    if let Some(part) = a.only {
        let part = part.name();
        let device = a.device.device.unwrap_or_default();
        let ms = bench::run_one(part, a.reps, a.train_reps, device, a.precision.get())?
            .with_context(|| format!("cosmo::bench::run_one knows no `{part}`"))?;
        if a.json {
            println!("{}", serde_json::json!({ "part": part, "median_ms": ms }));
        } else {
            println!("{part}: {ms:.2} ms (median)");
        }
        return Ok(());
    }
    let r = bench::run(
        Repeats {
            text: a.reps.div_ceil(2),
            nav: a.reps,
            train: a.train_reps,
        },
        a.device.device.unwrap_or_default(),
        a.precision.get(),
    )?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!(
        "{} on {} ({}), {} threads, {}, medians (ms)",
        r.model, r.backend, r.device, r.threads, r.precision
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
        "  training throughput, batch 8         {:>10.1}  episodes/s",
        r.train_samples_per_s_b8
    );
    println!(
        "  matmul rate: {:.1} GMAC/s at 296x312x1200, {:.1} GMAC/s at 1024^3",
        r.gemm_gmacs_ffn_b8, r.gemm_gmacs_1024
    );
    Ok(())
}
