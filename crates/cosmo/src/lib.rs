//! COSMO and DUET in burn: selective scans (fused, with hand-written
//! backward), the encoders and heads of DESIGN §5, training and inference.
//!
//! Where to start: [`config::NavModelConfig`] (presets `cosmo`, `duet`,
//! `tiny`) builds a [`model::NavModel`], which encodes an episode's text once
//! ([`model::NavModel::begin_episode`]) and then scores the map's tokens at
//! every step ([`model::NavModel::step`]); [`vln::batch`] builds the batches it
//! reads, [`probe`] its parameter and MAC figures, and [`train`] the whole
//! training and evaluation job on the `vln` environment.
//!
//! One navigation step of the tiny model on the CPU:
//!
//! ```
//! use cosmo::burn::module::Module;
//! use cosmo::burn::prelude::*;
//! use cosmo::config::NavModelConfig;
//! use cosmo::probe::{model_info, toy_episode};
//!
//! let cfg = NavModelConfig::tiny();
//! let device = Device::flex();
//! let model = cfg.init(&device);
//!
//! // 6 instruction tokens; 5 views per node, no objects; two steps.
//! let (text, steps) = toy_episode(&cfg, 6, 5, 0, 7);
//! let mut state = model.begin_episode(&text, &device)?;
//! let (pano, map) = &steps[0];
//! let out = model.step(&mut state, pano, map)?;
//! // One fused score per map token ([stop], then the nodes).
//! assert_eq!(out.fused.dims(), [1, map.tokens]);
//!
//! // The REVERIE object-grounding head the tiny preset leaves out, by hand:
//! // Linear(16 -> 16) + LayerNorm(16) + Linear(16 -> 1).
//! let info = model_info(&cfg, &device);
//! assert_eq!(info.parameters, model.num_params());
//! assert_eq!(info.parameters_with_og_head - info.parameters, (16 * 16 + 16) + 2 * 16 + (16 + 1));
//! # Ok::<(), cosmo::error::CosmoError>(())
//! ```
pub mod bench;
pub mod blocks;
pub mod branch;
pub mod config;
pub mod cost;
#[cfg(feature = "gpu")]
mod cube_tensor;
pub mod device;
pub mod embed;
pub mod error;
pub mod fused;
pub mod heads;
pub mod layout;
pub mod model;
pub mod node;
pub mod ops;
pub mod par;
pub mod precision;
pub mod probe;
pub mod scan;
pub mod simd;
#[cfg(test)]
mod testutil;
pub mod text;
pub mod train;
pub use burn;
