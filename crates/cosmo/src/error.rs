//! The crate's error type: every variant names the file and what was expected.

use thiserror::Error;

/// The file a run-config error names when the config came from memory; the
/// command line puts the preset's path in its place ([`CosmoError::in_file`]).
pub const RUN_CONFIG: &str = "<run config>";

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
    #[error("device `{spec}`: {detail}")]
    Device { spec: String, detail: String },
    #[error("model input `{field}`: {detail}")]
    Input { field: &'static str, detail: String },
}

impl From<vln::batch::InputError> for CosmoError {
    fn from(e: vln::batch::InputError) -> Self {
        CosmoError::Input {
            field: e.field,
            detail: e.detail,
        }
    }
}

impl CosmoError {
    /// Names `path` in a run-config error raised without the file at hand.
    pub fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            CosmoError::Config { file, key, detail } if file == RUN_CONFIG => CosmoError::Config {
                file: path.display().to_string(),
                key,
                detail,
            },
            e => e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_file_names_the_preset_only_where_the_file_was_unknown() {
        let cfg = |file: &str| CosmoError::Config {
            file: file.into(),
            key: "pretrain.steps".into(),
            detail: "expected at least 1".into(),
        };
        let p = std::path::Path::new("configs/x.toml");
        assert_eq!(
            cfg(RUN_CONFIG).in_file(p).to_string(),
            "configs/x.toml: key `pretrain.steps`: expected at least 1"
        );
        let other = cfg("data/y.json").in_file(p).to_string();
        assert!(other.starts_with("data/y.json:"), "{other}");
    }
}
