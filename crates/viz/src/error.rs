//! The viz crate's one error type: every variant names the file or the item
//! (instr_id, viewpoint) that was wrong and what was expected.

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
    /// An error from the navigation core (graph, annotations, predictions).
    #[error(transparent)]
    Vln(#[from] vln::Error),
    /// Input that cannot be drawn: `key` locates it, `msg` says what was expected.
    #[error("{what}: {key}: {msg}")]
    Invalid {
        what: String,
        key: String,
        msg: String,
    },
    /// The SVG rasteriser refused our own output: a bug here, not in the input.
    #[error("rendering {what}: {msg}")]
    Render { what: String, msg: String },
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub fn invalid(
        what: impl Into<String>,
        key: impl Into<String>,
        msg: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            what: what.into(),
            key: key.into(),
            msg: msg.into(),
        }
    }
}
