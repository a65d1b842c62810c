//! The crate's one error type. Every variant names the file (or source) and,
//! where there is one, the key or field that was wrong and what was expected.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: invalid JSON: {source}", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// Well-formed file, wrong content: `key` locates the offending item
    /// (a viewpoint, an instr_id, a dataset name) and `msg` says what was expected.
    #[error("{}: {key}: {msg}", path.display())]
    Invalid {
        path: PathBuf,
        key: String,
        msg: String,
    },
    /// A lookup that failed outside any one file (unknown scan, viewpoint, id).
    #[error("{what} not found: {key}")]
    NotFound { what: &'static str, key: String },
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub fn json(path: impl Into<PathBuf>, source: serde_json::Error) -> Self {
        Error::Json {
            path: path.into(),
            source,
        }
    }
    pub fn invalid(
        path: impl Into<PathBuf>,
        key: impl Into<String>,
        msg: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            path: path.into(),
            key: key.into(),
            msg: msg.into(),
        }
    }
    pub fn not_found(what: &'static str, key: impl Into<String>) -> Self {
        Error::NotFound {
            what,
            key: key.into(),
        }
    }
}
