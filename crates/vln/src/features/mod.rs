//! DUET/HAMT feature files: per-viewpoint panorama features and REVERIE
//! object features in HDF5, read lazily through a bounded, thread-safe cache,
//! and written in the same layout (for synthetic worlds).
//!
//! Layout read and written (DESIGN §2): one root dataset per viewpoint, named
//! `"<scan>_<vp>"` ([`feature_key`]).
//! - Views: shape (36, 768) or (36, 1768): 768 ViT-B/16 features, then
//!   optionally 1000 ImageNet logits (exposed for the MRC pretraining task);
//!   float32 or float64 (narrowed to f32), any chunking/gzip; rows in
//!   view-index order.
//! - Objects: shape (n, 768[+1000]) with attributes `directions` (n, 2:
//!   heading, elevation), `sizes` (n, 2: w, h), `bboxes` (n, 4, optional),
//!   `obj_ids` (n, integers or strings). A viewpoint without a dataset has no
//!   objects (DUET's convention); at most [`MAX_OBJECTS`] are kept.
//!
//! The reader is `hdf5-pure`: pure Rust, so nothing needs a system HDF5.

mod h5;
mod lru;
mod objects;
mod views;
mod write;

pub use objects::{ObjectFeatureStore, ObjectFeatures};
pub use views::{ViewFeatureStore, ViewFeatures};
pub use write::{write_object_features, write_view_features};

/// Discretised views per viewpoint (12 headings x 3 elevations).
pub const NUM_VIEWS: usize = 36;
/// ViT-B/16 feature width.
pub const FEAT_DIM: usize = 768;
/// ImageNet logits stored after the features in 1768-wide files.
pub const LOGIT_DIM: usize = 1000;
/// DUET keeps at most this many objects per viewpoint.
pub const MAX_OBJECTS: usize = 20;

/// The dataset name of a viewpoint in every feature file.
pub fn feature_key(scan: &str, vp: &str) -> String {
    format!("{scan}_{vp}")
}

/// Splits a row-major (rows, cols) table whose cols are FEAT_DIM or
/// FEAT_DIM + LOGIT_DIM into features and optional logits.
fn split_logits(values: &[f32], rows: usize, cols: usize) -> (Vec<f32>, Option<Vec<f32>>) {
    if cols == FEAT_DIM {
        return (values.to_vec(), None);
    }
    let mut feats = Vec::with_capacity(rows * FEAT_DIM);
    let mut logits = Vec::with_capacity(rows * LOGIT_DIM);
    for row in values.chunks_exact(cols) {
        feats.extend_from_slice(&row[..FEAT_DIM]);
        logits.extend_from_slice(&row[FEAT_DIM..]);
    }
    (feats, Some(logits))
}

fn width_ok(cols: usize) -> bool {
    cols == FEAT_DIM || cols == FEAT_DIM + LOGIT_DIM
}
