//! The one conversion of Rust errors into Python exceptions.
//!
//! `vln::Error::Io` becomes the builtin that matches its kind
//! (FileNotFoundError, PermissionError, else OSError); a file that is
//! well formed but wrong (`Invalid`, `Json`, a config key) becomes
//! `cosmo.DataError`, a ValueError carrying `.path` and `.key`; a failed
//! lookup (`NotFound`) becomes `cosmo.NotFoundError`, a LookupError.
//! MatterSim's own errors keep upstream's builtin types and texts and do
//! not pass through here (see `mattersim.rs`).

use pyo3::exceptions::{
    PyFileNotFoundError, PyLookupError, PyOSError, PyPermissionError, PyValueError,
};
use pyo3::prelude::*;

pyo3::create_exception!(
    cosmo,
    DataError,
    PyValueError,
    "A file is readable but its content is wrong; `.path` names the file and `.key` the item."
);
pyo3::create_exception!(
    cosmo,
    NotFoundError,
    PyLookupError,
    "A scan, viewpoint or id that the data does not hold."
);

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("DataError", py.get_type::<DataError>())?;
    m.add("NotFoundError", py.get_type::<NotFoundError>())?;
    Ok(())
}

/// A `DataError` with its `path` and `key` attributes set.
pub fn data_error(path: &str, key: &str, msg: String) -> PyErr {
    Python::attach(|py| {
        let err = DataError::new_err(msg);
        let value = err.value(py);
        // Setting attributes on a fresh exception instance cannot fail.
        let _ = value.setattr("path", path);
        let _ = value.setattr("key", key);
        err
    })
}

/// Wraps a Rust error so `?` turns it into the right Python exception.
pub struct Error(PyErr);

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        e.0
    }
}

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Self {
        Error(e)
    }
}

impl From<vln::Error> for Error {
    fn from(e: vln::Error) -> Self {
        let msg = e.to_string();
        Error(match &e {
            vln::Error::Io { path, source } => {
                // (errno, strerror, filename): Python prints "[Errno 2] ...: 'path'".
                let path = path.display().to_string();
                let detail = source.to_string();
                match source.kind() {
                    std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err((2, detail, path)),
                    std::io::ErrorKind::PermissionDenied => {
                        PyPermissionError::new_err((13, detail, path))
                    }
                    _ => PyOSError::new_err(msg),
                }
            }
            vln::Error::Json { path, key, .. } | vln::Error::Invalid { path, key, .. } => {
                data_error(&path.display().to_string(), key, msg)
            }
            vln::Error::NotFound { .. } => NotFoundError::new_err(msg),
        })
    }
}

impl From<cosmo::error::CosmoError> for Error {
    fn from(e: cosmo::error::CosmoError) -> Self {
        use cosmo::error::CosmoError;
        let msg = e.to_string();
        Error(match &e {
            CosmoError::Load { file, .. } => data_error(file, "", msg),
            CosmoError::Config { file, key, .. } => data_error(file, key, msg),
            CosmoError::Input { field, .. } => data_error("", field, msg),
            // The package computes on the CPU; a device error is not about data.
            CosmoError::Device { .. } => PyOSError::new_err(msg),
        })
    }
}

pub type Result<T> = std::result::Result<T, Error>;
