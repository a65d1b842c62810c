//! ML-free core of cosmo: everything between files on disk and the network's
//! inputs, and between the network's actions and the standard metrics.
//!
//! Data flows one way: files -> graphs/annotations/features -> environment
//! -> batches -> (network, elsewhere) -> actions -> trajectories -> metrics.

pub mod error;

pub use error::{Error, Result};
