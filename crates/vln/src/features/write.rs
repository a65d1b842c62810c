//! Writers for the two feature layouts, read by `ViewFeatureStore` /
//! `ObjectFeatureStore` and by h5py (DUET's Python code).
//!
//! Datasets are float32, chunked one viewpoint per chunk, shuffle + gzip
//! level 4 + fletcher32 checksums (so a damaged chunk is an error on read,
//! not silent garbage). The whole file is built in memory, written to a
//! temporary sibling and renamed into place, so a reader never sees half a
//! file.

use std::path::Path;

use hdf5_pure::{AttrValue, FileBuilder};

use super::{width_ok, ObjectFeatures, FEAT_DIM, LOGIT_DIM, NUM_VIEWS};
use crate::atomic::write_atomic;
use crate::error::{Error, Result};

fn filtered(b: &mut hdf5_pure::DatasetBuilder, chunk: &[u64]) {
    b.with_chunks(chunk)
        .with_shuffle()
        .with_deflate(4)
        .with_fletcher32();
}

fn finish(path: &Path, builder: FileBuilder) -> Result<()> {
    let bytes = builder
        .finish()
        .map_err(|e| Error::invalid(path, "/", format!("building HDF5 file failed: {e}")))?;
    write_atomic(path, &bytes)
}

/// Writes a view-feature file: one dataset per `(key, rows)` item, where
/// `key` is `"<scan>_<vp>"` (see `feature_key`) and `rows` holds 36 x
/// `ncols` row-major f32 values (views in index order). `ncols` is 768
/// (features) or 1768 (features then 1000 logits). Returns the number of
/// datasets written. Keys must be unique.
///
/// ```no_run
/// # use vln::features::{write_view_features, feature_key, ViewFeatureStore};
/// let rows = vec![0.5f32; 36 * 768];
/// write_view_features("views.hdf5".as_ref(), 768, [(feature_key("scan", "vp"), &rows[..])])?;
/// let store = ViewFeatureStore::open("views.hdf5")?;
/// assert_eq!(store.get("scan", "vp")?.view(3)[0], 0.5);
/// # Ok::<(), vln::Error>(())
/// ```
pub fn write_view_features<K, R>(
    path: &Path,
    ncols: usize,
    items: impl IntoIterator<Item = (K, R)>,
) -> Result<usize>
where
    K: AsRef<str>,
    R: AsRef<[f32]>,
{
    if !width_ok(ncols) {
        return Err(Error::invalid(
            path,
            "ncols",
            format!("{ncols}: expected {FEAT_DIM} or {}", FEAT_DIM + LOGIT_DIM),
        ));
    }
    let mut builder = FileBuilder::new();
    let mut seen = std::collections::HashSet::new();
    for (key, rows) in items {
        let (key, rows) = (key.as_ref(), rows.as_ref());
        if rows.len() != NUM_VIEWS * ncols {
            return Err(Error::invalid(
                path,
                key,
                format!(
                    "{} values, expected {NUM_VIEWS} x {ncols} = {}",
                    rows.len(),
                    NUM_VIEWS * ncols
                ),
            ));
        }
        if !seen.insert(key.to_string()) {
            return Err(Error::invalid(path, key, "duplicate key"));
        }
        let b = builder.create_dataset(key);
        b.with_f32_data(rows)
            .with_shape(&[NUM_VIEWS as u64, ncols as u64]);
        filtered(b, &[NUM_VIEWS as u64, ncols as u64]);
    }
    finish(path, builder)?;
    Ok(seen.len())
}

/// Writes an object-feature file: one dataset per item with at least one
/// object, shape (n, 768) or (n, 1768) when `logits` is present, and
/// attributes `directions`, `sizes`, `bboxes` (if non-empty) and `obj_ids`
/// (int64 when every id is an integer, as in REVERIE; strings otherwise).
/// Items with no objects are skipped: a missing dataset means "no objects".
///
/// `hdf5-pure` writes attributes one-dimensional, so `directions` arrives in
/// h5py as a flat (2n,) array (`.reshape(-1, 2)` restores DUET's (n, 2));
/// `ObjectFeatureStore` reads either form.
pub fn write_object_features<'a, K>(
    path: &Path,
    items: impl IntoIterator<Item = (K, &'a ObjectFeatures)>,
) -> Result<usize>
where
    K: AsRef<str>,
{
    let mut builder = FileBuilder::new();
    let mut seen = std::collections::HashSet::new();
    for (key, obj) in items {
        let key = key.as_ref();
        obj.check_lengths()
            .map_err(|m| Error::invalid(path, key, m))?;
        if !seen.insert(key.to_string()) {
            return Err(Error::invalid(path, key, "duplicate key"));
        }
        let n = obj.len();
        if n == 0 {
            continue;
        }
        let cols = if obj.logits.is_some() {
            FEAT_DIM + LOGIT_DIM
        } else {
            FEAT_DIM
        };
        let rows: Vec<f32> = match &obj.logits {
            None => obj.feats.clone(),
            Some(l) => obj
                .feats
                .chunks_exact(FEAT_DIM)
                .zip(l.chunks_exact(LOGIT_DIM))
                .flat_map(|(f, l)| f.iter().chain(l).copied())
                .collect(),
        };
        let b = builder.create_dataset(key);
        b.with_f32_data(&rows).with_shape(&[n as u64, cols as u64]);
        filtered(b, &[n as u64, cols as u64]);
        let flat = |v: &[[f32; 2]]| v.iter().flatten().copied().collect::<Vec<f32>>();
        b.set_attr("directions", AttrValue::F32Array(flat(&obj.directions)));
        b.set_attr("sizes", AttrValue::F32Array(flat(&obj.sizes)));
        if !obj.bboxes.is_empty() {
            b.set_attr(
                "bboxes",
                AttrValue::F32Array(obj.bboxes.iter().flatten().copied().collect()),
            );
        }
        let ints: Option<Vec<i64>> = obj.obj_ids.iter().map(|s| s.parse().ok()).collect();
        b.set_attr(
            "obj_ids",
            match ints {
                Some(v) => AttrValue::I64Array(v),
                None => AttrValue::VarLenStringArray(obj.obj_ids.clone()),
            },
        );
    }
    finish(path, builder)?;
    Ok(seen.len())
}
