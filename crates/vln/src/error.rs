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
    /// Malformed JSON, or JSON of the wrong shape: `key` is the path to
    /// where reading stopped (`[3].path[1]`; empty at the top level).
    #[error("{}: invalid JSON{}: {source}", path.display(), at(key))]
    Json {
        path: PathBuf,
        key: String,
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

fn at(key: &str) -> String {
    if key.is_empty() || key == "." {
        String::new()
    } else {
        format!(" at `{key}`")
    }
}

/// Reads `text` (the contents of `path`) as a `T`; an error names the key
/// path where reading stopped (a wrong type, a missing field, a cut-off file).
pub fn parse_json<T: serde::de::DeserializeOwned>(path: &std::path::Path, text: &str) -> Result<T> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        // A map key not read yet (the text ends inside an object) shows as `?`.
        let key = e.path().to_string();
        Error::Json {
            path: path.to_path_buf(),
            key: key.trim_end_matches(".?").trim_end_matches('?').to_string(),
            source: e.into_inner(),
        }
    })?;
    de.end().map_err(|e| Error::json(path, e))?;
    Ok(value)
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
            key: String::new(),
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

#[cfg(test)]
mod json_tests {
    use super::*;

    #[derive(serde::Deserialize, Debug)]
    #[allow(dead_code)]
    struct Item {
        a: u32,
        path: Vec<String>,
    }

    fn err(text: &str) -> Error {
        parse_json::<Vec<Item>>(std::path::Path::new("x.json"), text).unwrap_err()
    }

    #[test]
    fn json_errors_name_the_key_where_reading_stopped() {
        let e = err(r#"[{"a": 1, "path": []}, {"a": 1, "path": ["v", 3]}]"#);
        assert!(
            matches!(&e, Error::Json { key, .. } if key == "[1].path[1]"),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .starts_with("x.json: invalid JSON at `[1].path[1]`: invalid type: integer `3`"),
            "{e}"
        );
        let e = err(r#"[{"a": 1}]"#);
        assert!(e.to_string().contains("missing field `path`"), "{e}");
        assert!(
            matches!(&e, Error::Json { key, .. } if key == "[0]"),
            "{e:?}"
        );
        let e = err(r#"[{"a": -1, "path": []}]"#);
        assert!(
            matches!(&e, Error::Json { key, .. } if key == "[0].a"),
            "{e:?}"
        );
        // Cut off inside the second item's object: the item is named.
        let e = err(r#"[{"a": 1, "path": []}, {"#);
        assert!(
            matches!(&e, Error::Json { key, .. } if key == "[1]"),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .starts_with("x.json: invalid JSON at `[1]`: EOF"),
            "{e}"
        );
        // Top-level problems carry no key.
        for text in ["", "{}", "[] x"] {
            let e = err(text);
            assert!(
                e.to_string().starts_with("x.json: invalid JSON: "),
                "{text:?}: {e}"
            );
        }
        assert_eq!(
            parse_json::<Vec<Item>>(std::path::Path::new("x.json"), "[]")
                .unwrap()
                .len(),
            0
        );
    }
}
