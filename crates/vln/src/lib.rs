//! ML-free core of cosmo: everything between files on disk and the network's
//! inputs, and between the network's actions and the standard metrics.
//!
//! Data flows one way: files -> graphs/annotations/features -> environment
//! -> batches -> (network, elsewhere) -> actions -> trajectories -> metrics.

pub mod annotations;
pub mod atomic;
pub mod baselines;
pub mod batch;
pub mod check;
pub mod env;
pub mod error;
pub mod expert;
pub mod features;
pub mod geometry;
pub mod graph;
pub mod loader;
pub mod mattersim;
pub mod metrics;
pub mod preds;
pub mod synth;
pub mod tokenizer;
pub mod topo;

pub use error::{Error, Result};
