//! `cosmo._native`: the compiled half of the `cosmo-vln` Python
//! distribution. One flat module; the pure-Python packages `MatterSim` and
//! `cosmo` (python/py_src) re-export its names under their public homes.
//!
//! Each file mirrors one Python-facing area and registers its names here:
//! `mattersim` (the upstream-compatible simulator), `score`, `env`,
//! `tokenizer`, `agent`, `synth`. Errors cross the boundary in `error`.

use pyo3::prelude::*;

mod agent;
mod env;
mod error;
mod mattersim;
mod score;
mod synth;
mod tokenizer;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    error::register(m)?;
    mattersim::register(m)?;
    score::register(m)?;
    env::register(m)?;
    tokenizer::register(m)?;
    agent::register(m)?;
    synth::register(m)?;
    Ok(())
}
