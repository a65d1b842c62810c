//! ML-free core of cosmo: everything between files on disk and the network's
//! inputs, and between the network's actions and the standard metrics.
//!
//! Data flows one way: files -> graphs/annotations/features -> environment
//! -> batches -> (network, elsewhere) -> actions -> trajectories -> metrics.

pub mod check;
pub mod error;
pub mod features;
pub mod geometry;
pub mod graph;

pub use error::{Error, Result};
