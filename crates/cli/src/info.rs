//! `cosmo info`: parameters and MACs of a model config on the paper's probe.

use std::path::PathBuf;

use cosmo::config::NavModelConfig;

/// The model presets (`NavModelConfig::preset`).
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum ModelArg {
    /// COSMO at the paper's sizes.
    Cosmo,
    /// DUET at D = 768.
    Duet,
    /// A CPU-test-sized COSMO (same structure, tiny widths).
    Tiny,
}

impl ModelArg {
    fn preset(self) -> NavModelConfig {
        match self {
            ModelArg::Cosmo => NavModelConfig::cosmo(),
            ModelArg::Duet => NavModelConfig::duet(),
            ModelArg::Tiny => NavModelConfig::tiny(),
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Model preset.
    #[arg(long, value_enum, default_value_t = ModelArg::Cosmo)]
    pub model: ModelArg,
    /// TOML model config (overrides --model; `preset = ...` plus overrides).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    #[arg(long, help = crate::args::JSON_HELP)]
    pub json: bool,
    /// Where the model is built for the probe (the counts do not depend on it).
    #[command(flatten)]
    pub device: crate::args::DeviceArg,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(path) => NavModelConfig::from_toml_file(path)?,
        None => args.model.preset(),
    };
    let device = args.device.open()?;
    let info = cosmo::probe::model_info(&cfg, &device);
    let on = cosmo::device::describe(&device);
    if args.json {
        let mut json = serde_json::to_value(&info)?;
        json["device"] = on.into();
        println!("{json}");
        return Ok(());
    }
    println!("device                {on}");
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
