//! The thin layer over `hdf5-pure` that both feature stores share: opening a
//! file lazily, listing its root datasets, and reading one 2-D float dataset
//! as f32 rows, with every failure turned into a `vln::Error` naming the file
//! and the dataset key.

use std::collections::{HashMap, HashSet};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use hdf5_pure::{AttrValue, DType};

use crate::error::{Error, Result};

/// An HDF5 file opened for on-demand reads (metadata and chunks are fetched
/// when a dataset is read, so a multi-gigabyte feature file costs no memory
/// up front).
pub(crate) struct H5File {
    pub path: PathBuf,
    file: hdf5_pure::File,
    keys: HashSet<String>,
}

/// Runs a reader call, turning both its errors and any panic inside the
/// reader (a malformed file reaching an unchecked path) into an `Invalid`
/// error: a corrupted file must never take the process down.
fn guarded<T>(
    path: &Path,
    key: &str,
    f: impl FnOnce() -> std::result::Result<T, hdf5_pure::Error>,
) -> Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Error::invalid(
            path,
            key,
            format!("HDF5 read failed (corrupted or truncated file?): {e}"),
        )),
        Err(_) => Err(Error::invalid(
            path,
            key,
            "HDF5 reader failed on malformed data (corrupted or truncated file)",
        )),
    }
}

impl H5File {
    pub fn open(path: &Path) -> Result<Self> {
        let mut head = [0u8; 8];
        {
            use std::io::Read;
            let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
            let n = f.read(&mut head).map_err(|e| Error::io(path, e))?;
            // h5py writes the signature at offset 0 (no user block).
            if n < 8 || &head != b"\x89HDF\r\n\x1a\n" {
                return Err(Error::invalid(
                    path,
                    "superblock",
                    "not an HDF5 file (no HDF5 signature at offset 0)",
                ));
            }
        }
        let file = guarded(path, "superblock", || hdf5_pure::File::open_streaming(path))?;
        let names = guarded(path, "/", || file.root().datasets())?;
        let keys: HashSet<String> = names
            .into_iter()
            .map(|k| k.trim_start_matches('/').to_string())
            .collect();
        // HDF5 names are never empty; an empty one is a damaged link, and an
        // error about it could name no key.
        if keys.contains("") {
            return Err(Error::invalid(
                path,
                "/",
                "a root dataset has an empty name: corrupted file",
            ));
        }
        Ok(H5File {
            path: path.to_path_buf(),
            file,
            keys,
        })
    }

    pub fn contains(&self, key: &str) -> bool {
        self.keys.contains(key)
    }

    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.keys.iter().map(String::as_str)
    }

    pub fn len(&self) -> usize {
        self.keys.len()
    }

    fn dataset(&self, key: &str) -> Result<hdf5_pure::Dataset> {
        if !self.contains(key) {
            return Err(Error::invalid(
                &self.path,
                key,
                "missing: no dataset with this key",
            ));
        }
        guarded(&self.path, key, || self.file.dataset(key))
    }

    /// Reads dataset `key` as row-major f32 values, returning (values, rows,
    /// cols). `check_shape(rows, cols)` vets the stored shape before any
    /// data is read (Err: what was expected): a damaged shape can claim
    /// exabytes, and the reader allocates the whole table up front.
    /// float64 is narrowed to float32 (exact for values that are
    /// float32-representable, as features written from float32 tensors are).
    /// Non-finite values are rejected: no real feature holds them, so they
    /// mean a damaged file.
    pub fn read_rows(
        &self,
        key: &str,
        check_shape: impl FnOnce(usize, usize) -> std::result::Result<(), String>,
    ) -> Result<(Vec<f32>, usize, usize)> {
        let ds = self.dataset(key)?;
        let shape = guarded(&self.path, key, || ds.shape())?;
        let [rows, cols] = shape[..] else {
            return Err(Error::invalid(
                &self.path,
                key,
                format!("shape {shape:?}: expected a 2-D (rows, cols) dataset"),
            ));
        };
        let (rows, cols) = (rows as usize, cols as usize);
        check_shape(rows, cols).map_err(|msg| {
            Error::invalid(&self.path, key, format!("shape ({rows}, {cols}): {msg}"))
        })?;
        let dtype = guarded(&self.path, key, || ds.dtype())?;
        let values = match dtype {
            DType::F32 => guarded(&self.path, key, || ds.read_f32())?,
            DType::F64 => guarded(&self.path, key, || ds.read_f64())?
                .into_iter()
                .map(|v| v as f32)
                .collect(),
            other => {
                return Err(Error::invalid(
                    &self.path,
                    key,
                    format!("dtype {other}: expected float32 or float64"),
                ));
            }
        };
        if values.len() != rows * cols {
            return Err(Error::invalid(
                &self.path,
                key,
                format!(
                    "read {} values for shape ({rows}, {cols}): truncated or corrupted data",
                    values.len()
                ),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                &self.path,
                key,
                format!(
                    "non-finite value at row {}, column {}: corrupted data",
                    i / cols.max(1),
                    i % cols.max(1)
                ),
            ));
        }
        Ok((values, rows, cols))
    }

    pub fn attrs(&self, key: &str) -> Result<HashMap<String, AttrValue>> {
        let ds = self.dataset(key)?;
        guarded(&self.path, key, || ds.attrs())
    }
}

/// Numeric attribute values as f32, whatever their stored width. Multi-
/// dimensional attributes (h5py's (n, 2) `directions`) arrive flattened in
/// row-major order.
pub(crate) fn attr_f32(v: &AttrValue) -> Option<Vec<f32>> {
    Some(match v {
        AttrValue::F32(x) => vec![*x],
        AttrValue::F32Array(x) => x.clone(),
        AttrValue::F64(x) => vec![*x as f32],
        AttrValue::F64Array(x) => x.iter().map(|v| *v as f32).collect(),
        AttrValue::I32Array(x) => x.iter().map(|v| *v as f32).collect(),
        AttrValue::I64Array(x) => x.iter().map(|v| *v as f32).collect(),
        AttrValue::U32Array(x) => x.iter().map(|v| *v as f32).collect(),
        AttrValue::U64Array(x) => x.iter().map(|v| *v as f32).collect(),
        AttrValue::I16Array(x) => x.iter().map(|v| *v as f32).collect(),
        AttrValue::U16Array(x) => x.iter().map(|v| *v as f32).collect(),
        _ => return None,
    })
}

/// Object ids as strings: REVERIE's `objId`s are integers, but some feature
/// extractors store them as strings.
pub(crate) fn attr_ids(v: &AttrValue) -> Option<Vec<String>> {
    Some(match v {
        AttrValue::I64(x) => vec![x.to_string()],
        AttrValue::I32(x) => vec![x.to_string()],
        AttrValue::I64Array(x) => x.iter().map(i64::to_string).collect(),
        AttrValue::I32Array(x) => x.iter().map(i32::to_string).collect(),
        AttrValue::U64Array(x) => x.iter().map(u64::to_string).collect(),
        AttrValue::U32Array(x) => x.iter().map(u32::to_string).collect(),
        AttrValue::I16Array(x) => x.iter().map(i16::to_string).collect(),
        AttrValue::U16Array(x) => x.iter().map(u16::to_string).collect(),
        AttrValue::String(s) | AttrValue::AsciiString(s) => vec![s.clone()],
        AttrValue::StringArray(x) | AttrValue::AsciiStringArray(x) => x.clone(),
        AttrValue::VarLenStringArray(x) | AttrValue::VarLenAsciiStringArray(x) => x.clone(),
        _ => return None,
    })
}
