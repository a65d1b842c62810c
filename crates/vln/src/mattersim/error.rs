//! Upstream's exception classes and texts. The C++ simulator throws
//! `std::invalid_argument` / `std::domain_error` (Python ValueError),
//! `std::out_of_range` (IndexError) and `std::runtime_error`
//! (RuntimeError); code written against it catches those, so the kind is
//! part of the contract, and the text is upstream's where it has one.

/// Which builtin Python exception an error maps to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimErrorKind {
    Value,
    Index,
    Runtime,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{msg}")]
pub struct SimError {
    pub kind: SimErrorKind,
    pub msg: String,
}

impl SimError {
    pub fn value(msg: impl Into<String>) -> Self {
        SimError {
            kind: SimErrorKind::Value,
            msg: msg.into(),
        }
    }
    pub fn index(msg: impl Into<String>) -> Self {
        SimError {
            kind: SimErrorKind::Index,
            msg: msg.into(),
        }
    }
    pub fn runtime(msg: impl Into<String>) -> Self {
        SimError {
            kind: SimErrorKind::Runtime,
            msg: msg.into(),
        }
    }
}

pub type SimResult<T> = std::result::Result<T, SimError>;
