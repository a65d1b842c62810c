//! The crate's error type: every variant names the file and what was expected.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum CosmoError {
    #[error("{file}: {detail}")]
    Load { file: String, detail: String },
    #[error("{file}: key `{key}`: {detail}")]
    Config {
        file: String,
        key: String,
        detail: String,
    },
    #[error("model input `{field}`: {detail}")]
    Input { field: &'static str, detail: String },
}
