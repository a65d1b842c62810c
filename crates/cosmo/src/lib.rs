//! COSMO and DUET in burn: selective scans (fused, with hand-written
//! backward), the encoders and heads of DESIGN §5, training and inference.
pub mod bench;
pub mod blocks;
pub mod branch;
pub mod config;
pub mod cost;
pub mod embed;
pub mod error;
pub mod fused;
pub mod heads;
pub mod inputs;
pub mod layout;
pub mod model;
pub mod node;
pub mod ops;
pub mod par;
pub mod probe;
pub mod scan;
pub mod simd;
#[cfg(test)]
mod testutil;
pub mod text;
pub mod train;
pub use burn;
