//! Errors of table configuration and plan loading; each names the field or segment
//! and the limit involved.

/// A rejected table or plan.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TableError {
    /// A configuration field is missing, malformed or out of range.
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    /// A plan segment (numbered from 1) violates a limit or is malformed.
    #[error("plan segment {index} ({kind}): {message}")]
    Segment {
        index: usize,
        kind: &'static str,
        message: String,
    },
    /// The plan as a whole is invalid.
    #[error("plan: {0}")]
    Plan(String),
    /// The TOML text does not parse.
    #[error("{0}")]
    Parse(String),
}

impl TableError {
    pub(crate) fn field(field: impl Into<String>, message: impl Into<String>) -> Self {
        TableError::Field {
            field: field.into(),
            message: message.into(),
        }
    }
}
