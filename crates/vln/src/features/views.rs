//! Panorama (view) features: one (36, 768[+1000]) table per viewpoint.

use std::path::Path;
use std::sync::Arc;

use super::h5::H5File;
use super::lru::SharedCache;
use super::{feature_key, split_logits, width_ok, FEAT_DIM, LOGIT_DIM, NUM_VIEWS};
use crate::error::Result;

/// The 36 view features of one viewpoint, row-major in view-index order.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewFeatures {
    /// NUM_VIEWS x FEAT_DIM values.
    pub feats: Vec<f32>,
    /// NUM_VIEWS x LOGIT_DIM ImageNet logits, when the file has them.
    pub logits: Option<Vec<f32>>,
}

impl ViewFeatures {
    /// The FEAT_DIM features of view `ix` (0..36).
    pub fn view(&self, ix: usize) -> &[f32] {
        &self.feats[ix * FEAT_DIM..(ix + 1) * FEAT_DIM]
    }

    /// The LOGIT_DIM logits of view `ix`, when present.
    pub fn view_logits(&self, ix: usize) -> Option<&[f32]> {
        self.logits
            .as_ref()
            .map(|l| &l[ix * LOGIT_DIM..(ix + 1) * LOGIT_DIM])
    }
}

/// A view-feature file opened lazily: a viewpoint's table is read (and
/// decompressed) on first `get`, then kept in a bounded LRU cache. Safe to
/// share between threads (`Arc<ViewFeatureStore>`).
pub struct ViewFeatureStore {
    h5: H5File,
    cache: SharedCache<ViewFeatures>,
}

impl ViewFeatureStore {
    /// Cached viewpoints by default: 1024 x 36 x 1768 f32 is ~260 MB at most.
    pub const DEFAULT_CACHE: usize = 1024;

    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with_cache(path, Self::DEFAULT_CACHE)
    }

    /// `capacity` = how many viewpoints to keep decoded (0 = no cache).
    pub fn open_with_cache(path: impl AsRef<Path>, capacity: usize) -> Result<Self> {
        let h5 = H5File::open(path.as_ref())?;
        Ok(ViewFeatureStore {
            h5,
            cache: SharedCache::new(capacity),
        })
    }

    pub fn path(&self) -> &Path {
        &self.h5.path
    }

    /// Number of viewpoints (datasets) in the file.
    pub fn len(&self) -> usize {
        self.h5.len()
    }

    pub fn is_empty(&self) -> bool {
        self.h5.len() == 0
    }

    /// All dataset keys (`"<scan>_<vp>"`), in no particular order.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.h5.keys()
    }

    pub fn contains(&self, scan: &str, vp: &str) -> bool {
        self.h5.contains(&feature_key(scan, vp))
    }

    pub fn get(&self, scan: &str, vp: &str) -> Result<Arc<ViewFeatures>> {
        self.get_key(&feature_key(scan, vp))
    }

    /// Reads by dataset key. Errors name the file and the key: missing key,
    /// shape other than (36, 768) / (36, 1768), non-float dtype, or data the
    /// reader cannot decode (corrupted or truncated file).
    pub fn get_key(&self, key: &str) -> Result<Arc<ViewFeatures>> {
        self.cache.get_or_load(key, || self.read(key))
    }

    fn read(&self, key: &str) -> Result<ViewFeatures> {
        let (values, rows, cols) = self.h5.read_rows(key, |rows, cols| {
            if rows == NUM_VIEWS && width_ok(cols) {
                Ok(())
            } else {
                Err(format!(
                    "expected ({NUM_VIEWS}, {FEAT_DIM}) or ({NUM_VIEWS}, {})",
                    FEAT_DIM + LOGIT_DIM
                ))
            }
        })?;
        let (feats, logits) = split_logits(&values, rows, cols);
        Ok(ViewFeatures { feats, logits })
    }

    /// Decoded viewpoints currently cached.
    pub fn cached(&self) -> usize {
        self.cache.len()
    }
}
