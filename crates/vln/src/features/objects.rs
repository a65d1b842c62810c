//! REVERIE object features: (n, 768[+1000]) rows per viewpoint plus the
//! attributes DUET reads (`directions`, `sizes`, `bboxes`, `obj_ids`).

use std::path::Path;
use std::sync::Arc;

use super::h5::{attr_f32, attr_ids, H5File};
use super::lru::SharedCache;
use super::{feature_key, split_logits, width_ok, FEAT_DIM, LOGIT_DIM, MAX_OBJECTS};
use crate::error::{Error, Result};

/// The objects seen from one viewpoint (row i of every field is object i).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObjectFeatures {
    /// n x FEAT_DIM values.
    pub feats: Vec<f32>,
    /// n x LOGIT_DIM logits, when the file has them.
    pub logits: Option<Vec<f32>>,
    /// (heading, elevation) of each object's centre, radians.
    pub directions: Vec<[f32; 2]>,
    /// (width, height) of each object's box, pixels.
    pub sizes: Vec<[f32; 2]>,
    /// Boxes as stored (REVERIE: x, y, w, h); empty when the file has none.
    pub bboxes: Vec<[f32; 4]>,
    /// REVERIE object ids (`objId`), as strings.
    pub obj_ids: Vec<String>,
}

impl ObjectFeatures {
    pub fn len(&self) -> usize {
        self.obj_ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.obj_ids.is_empty()
    }

    pub fn object(&self, i: usize) -> &[f32] {
        &self.feats[i * FEAT_DIM..(i + 1) * FEAT_DIM]
    }

    /// Checks that every field has one row per object.
    pub(crate) fn check_lengths(&self) -> std::result::Result<(), String> {
        let n = self.obj_ids.len();
        let bad = |what: &str, got: usize, want: usize| {
            Err(format!(
                "{what} has {got} values, expected {want} for {n} objects"
            ))
        };
        if self.feats.len() != n * FEAT_DIM {
            return bad("feats", self.feats.len(), n * FEAT_DIM);
        }
        if let Some(l) = &self.logits {
            if l.len() != n * LOGIT_DIM {
                return bad("logits", l.len(), n * LOGIT_DIM);
            }
        }
        if self.directions.len() != n {
            return bad("directions", self.directions.len(), n);
        }
        if self.sizes.len() != n {
            return bad("sizes", self.sizes.len(), n);
        }
        if !self.bboxes.is_empty() && self.bboxes.len() != n {
            return bad("bboxes", self.bboxes.len(), n);
        }
        Ok(())
    }
}

/// Most object rows one viewpoint's dataset may hold (REVERIE has at most a
/// few hundred; DUET keeps [`MAX_OBJECTS`]): a larger stored shape is a
/// damaged header, refused before the reader allocates the table.
const MAX_STORED_OBJECTS: usize = 10_000;

/// An object-feature file opened lazily, with a bounded thread-safe cache.
pub struct ObjectFeatureStore {
    h5: H5File,
    max_objects: usize,
    cache: SharedCache<ObjectFeatures>,
}

fn pairs<const K: usize>(flat: &[f32]) -> Vec<[f32; K]> {
    flat.chunks_exact(K)
        .map(|c| c.try_into().expect("chunk of K"))
        .collect()
}

impl ObjectFeatureStore {
    pub const DEFAULT_CACHE: usize = 2048;

    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, MAX_OBJECTS, Self::DEFAULT_CACHE)
    }

    /// Keeps the first `max_objects` objects of each viewpoint (DUET: 20).
    pub fn open_with(path: impl AsRef<Path>, max_objects: usize, capacity: usize) -> Result<Self> {
        let h5 = H5File::open(path.as_ref())?;
        Ok(ObjectFeatureStore {
            h5,
            max_objects,
            cache: SharedCache::new(capacity),
        })
    }

    pub fn path(&self) -> &Path {
        &self.h5.path
    }

    /// Viewpoints with a dataset (viewpoints without one have no objects).
    pub fn len(&self) -> usize {
        self.h5.len()
    }

    pub fn is_empty(&self) -> bool {
        self.h5.len() == 0
    }

    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.h5.keys()
    }

    pub fn contains(&self, scan: &str, vp: &str) -> bool {
        self.h5.contains(&feature_key(scan, vp))
    }

    /// The objects at (scan, vp): empty when the file has no dataset for it.
    pub fn get(&self, scan: &str, vp: &str) -> Result<Arc<ObjectFeatures>> {
        self.get_key(&feature_key(scan, vp))
    }

    pub fn get_key(&self, key: &str) -> Result<Arc<ObjectFeatures>> {
        self.cache.get_or_load(key, || {
            if self.h5.contains(key) {
                self.read(key)
            } else {
                Ok(ObjectFeatures::default())
            }
        })
    }

    fn read(&self, key: &str) -> Result<ObjectFeatures> {
        let path = &self.h5.path;
        let (values, rows, cols) = self.h5.read_rows(key, |rows, cols| {
            if !width_ok(cols) {
                Err(format!(
                    "expected (n, {FEAT_DIM}) or (n, {})",
                    FEAT_DIM + LOGIT_DIM
                ))
            } else if rows > MAX_STORED_OBJECTS {
                Err(format!(
                    "expected at most {MAX_STORED_OBJECTS} objects per viewpoint (corrupted file?)"
                ))
            } else {
                Ok(())
            }
        })?;
        let attrs = self.h5.attrs(key)?;
        let floats = |name: &str, per_row: usize, required: bool| -> Result<Vec<f32>> {
            let Some(v) = attrs.get(name) else {
                if required {
                    return Err(Error::invalid(
                        path,
                        format!("{key}/@{name}"),
                        "missing attribute",
                    ));
                }
                return Ok(Vec::new());
            };
            let flat = attr_f32(v).ok_or_else(|| {
                Error::invalid(
                    path,
                    format!("{key}/@{name}"),
                    "expected a numeric attribute",
                )
            })?;
            if flat.len() != rows * per_row {
                return Err(Error::invalid(
                    path,
                    format!("{key}/@{name}"),
                    format!(
                        "{} values, expected ({rows}, {per_row}) for {rows} objects",
                        flat.len()
                    ),
                ));
            }
            Ok(flat)
        };
        let directions = floats("directions", 2, true)?;
        let sizes = floats("sizes", 2, true)?;
        let bboxes = floats("bboxes", 4, false)?;
        let ids = attrs
            .get("obj_ids")
            .ok_or_else(|| Error::invalid(path, format!("{key}/@obj_ids"), "missing attribute"))?;
        let obj_ids = attr_ids(ids).ok_or_else(|| {
            Error::invalid(
                path,
                format!("{key}/@obj_ids"),
                "expected integer or string ids",
            )
        })?;
        if obj_ids.len() != rows {
            return Err(Error::invalid(
                path,
                format!("{key}/@obj_ids"),
                format!("{} ids for {rows} objects", obj_ids.len()),
            ));
        }
        let n = rows.min(self.max_objects);
        let (feats, logits) = split_logits(&values[..n * cols], n, cols);
        Ok(ObjectFeatures {
            feats,
            logits,
            directions: pairs::<2>(&directions[..n * 2]),
            sizes: pairs::<2>(&sizes[..n * 2]),
            bboxes: if bboxes.is_empty() {
                Vec::new()
            } else {
                pairs::<4>(&bboxes[..n * 4])
            },
            obj_ids: obj_ids[..n].to_vec(),
        })
    }
}
