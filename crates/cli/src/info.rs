//! `cosmo info`: parameters and MACs of a model config on the paper's probe.

use std::path::PathBuf;

use anyhow::Context;
use cosmo::config::NavModelConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Model preset: cosmo, duet or tiny.
    #[arg(long, default_value = "cosmo")]
    pub model: String,
    /// TOML model config (overrides --model; `preset = ...` plus overrides).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(path) => NavModelConfig::from_toml_file(path)?,
        None => NavModelConfig::preset(&args.model).with_context(|| {
            format!(
                "unknown --model `{}` (expected cosmo, duet or tiny)",
                args.model
            )
        })?,
    };
    let info = cosmo::probe::model_info(&cfg, &cosmo::burn::prelude::Device::flex());
    if args.json {
        println!("{}", serde_json::to_string(&info)?);
        return Ok(());
    }
    println!(
        "parameters            {:>12} ({:.2} M; {:.2} M with the OG head)",
        info.parameters,
        info.parameters as f64 / 1e6,
        info.parameters_with_og_head as f64 / 1e6
    );
    for (k, v) in &info.parameters_by_module {
        println!("  {k:<20}{v:>12}");
    }
    println!(
        "MACs (text + 1 step)  {:>12} ({:.3} G; branch text parts {:.3} G)",
        info.macs,
        info.macs as f64 / 1e9,
        info.macs_text_parts as f64 / 1e9
    );
    for (k, v) in &info.macs_by_module {
        println!("  {k:<20}{v:>12}");
    }
    Ok(())
}
