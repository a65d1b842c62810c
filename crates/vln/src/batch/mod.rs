//! The one way to turn observations into network inputs: framework-free
//! padded batches (flat `Vec`s, row-major, batch first, with masks) that
//! training, evaluation, `cosmo bench train`, the Python agent and every
//! device path build here and only convert to tensors.
//!
//! - [`inputs`]: the three batches a navigation step takes ([`TextBatch`],
//!   [`PanoBatch`], [`MapBatch`]), their conventions and their checks;
//! - [`builder`]: [`text_batch`] once per episode, [`step_inputs`] once per
//!   step, with the [`EpisodeMemory`] a step needs from earlier ones.

pub mod builder;
pub mod inputs;

pub use builder::{
    object_loc, step_inputs, text_batch, EpisodeMemory, PanoRow, StepInputs, VpObjects,
};
pub use inputs::{InputError, MapBatch, NodeKind, PanoBatch, TextBatch};

use serde::{Deserialize, Serialize};

/// The order of a panorama's 36 view tokens. The RSS scan reads tokens in
/// order (and then reversed), so this changes what it computes; every other
/// block is order-free.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PanoOrder {
    /// Token t is view t: 12 headings of the lower row, then the middle and
    /// the upper row, so neighbouring tokens are neighbouring views.
    #[default]
    Views,
    /// DUET's order: the candidate views first, then the other views, each
    /// group in view-index order.
    CandidatesFirst,
}

impl PanoOrder {
    pub fn is_views(&self) -> bool {
        *self == PanoOrder::Views
    }
}
