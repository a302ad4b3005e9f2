//! Helpers for the conversions between the wire schema (`sinsbench.v1`) and the domain
//! types, which live at each service's boundary (`sinsbench_motion::wire`, `sinsbench_imu::wire`):
//! encoding is infallible, decoding validates every value and rejects a malformed or
//! foreign message with an error naming the message and the field.

use crate::v1;

/// A message that cannot be turned into a domain value.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WireError {
    #[error("cannot decode {message}: {reason}")]
    Decode {
        message: &'static str,
        reason: String,
    },
    #[error("{message}.{field}: {reason}")]
    Field {
        message: &'static str,
        field: String,
        reason: String,
    },
    #[error("TablePlan: {0}")]
    Plan(String),
}

pub fn bad(
    message: &'static str,
    field: impl Into<String>,
    reason: impl Into<String>,
) -> WireError {
    WireError::Field {
        message,
        field: field.into(),
        reason: reason.into(),
    }
}

pub fn finite(message: &'static str, field: &str, v: f64) -> Result<f64, WireError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad(message, field, format!("not finite ({v})")))
    }
}

/// The three components of a required `Vec3` field, each finite.
pub fn vec3(
    message: &'static str,
    field: &str,
    v: Option<&v1::Vec3>,
) -> Result<[f64; 3], WireError> {
    let v = v.ok_or_else(|| bad(message, field, "missing"))?;
    Ok([
        finite(message, field, v.x)?,
        finite(message, field, v.y)?,
        finite(message, field, v.z)?,
    ])
}

/// A `Vec3` from three components.
pub fn to_vec3(v: [f64; 3]) -> v1::Vec3 {
    v1::Vec3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

/// Decodes a protobuf message, naming it in the error.
pub fn decode<M: prost::Message + Default>(
    name: &'static str,
    bytes: &[u8],
) -> Result<M, WireError> {
    M::decode(bytes).map_err(|e| WireError::Decode {
        message: name,
        reason: e.to_string(),
    })
}
