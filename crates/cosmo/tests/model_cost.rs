//! `cosmo info` figures on the paper's probe against DESIGN §5's independent
//! count: COSMO 24.49 M params (24.59 M with OG) within 2%, 0.476 G MACs
//! within 5%; DUET 180.49 M (181.08 M with OG) within 2%, 5.09 G within 5%.

use burn::prelude::*;
use cosmo::config::NavModelConfig;
use cosmo::probe::model_info;

fn within(got: f64, want: f64, tol: f64) -> bool {
    ((got - want) / want).abs() <= tol
}

fn check(cfg: NavModelConfig, params: f64, params_og: f64, macs: f64) {
    let info = model_info(&cfg, &Device::flex());
    let (p, po, m) = (
        info.parameters as f64 / 1e6,
        info.parameters_with_og_head as f64 / 1e6,
        info.macs as f64 / 1e9,
    );
    eprintln!(
        "params {p:.3} M (with OG {po:.3} M), MACs {m:.4} G\n{:#?}",
        info.macs_by_module
    );
    assert!(
        within(p, params, 0.02),
        "parameters {p:.3} M, expected {params} M +-2%"
    );
    assert!(
        within(po, params_og, 0.02),
        "parameters with OG {po:.3} M, expected {params_og} M +-2%"
    );
    assert!(
        within(m, macs, 0.05),
        "MACs {m:.4} G, expected {macs} G +-5%"
    );
    // The breakdown adds up and names every part of the step.
    assert_eq!(info.macs_by_module.values().sum::<u64>(), info.macs);
    assert_eq!(
        info.parameters_by_module.values().sum::<usize>(),
        info.parameters
    );
    for part in [
        "text",
        "view_embedding",
        "node_encoder",
        "global",
        "local",
        "heads",
    ] {
        assert!(
            info.macs_by_module.keys().any(|k| k.starts_with(part)),
            "no MACs under {part}"
        );
    }
}

#[test]
fn cosmo_matches_the_spec_figures() {
    check(NavModelConfig::cosmo(), 24.49, 24.59, 0.476);
}

#[test]
fn duet_matches_the_spec_figures() {
    check(NavModelConfig::duet(), 180.49, 181.08, 5.09);
}
