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

/// How many times top-level field `field` occurs in the protobuf message `bytes`, read
/// from the wire format without decoding anything (a repeated field's length is known
/// before its elements are built): `None` when the bytes are not a well-formed
/// sequence of fields.
pub fn count_field(bytes: &[u8], field: u32) -> Option<usize> {
    fn varint(b: &[u8], at: &mut usize) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *b.get(*at)?;
            *at += 1;
            v |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Some(v);
            }
        }
        None
    }
    let (mut at, mut n) = (0usize, 0usize);
    while at < bytes.len() {
        let key = varint(bytes, &mut at)?;
        let skip = match key & 7 {
            0 => {
                varint(bytes, &mut at)?;
                0
            }
            1 => 8,
            2 => usize::try_from(varint(bytes, &mut at)?).ok()?,
            5 => 4,
            _ => return None,
        };
        at = at.checked_add(skip).filter(|&e| e <= bytes.len())?;
        if key >> 3 == u64::from(field) {
            n += 1;
        }
    }
    Some(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::v1;
    use prost::Message;

    #[test]
    fn a_repeated_field_is_counted_without_decoding_and_bad_bytes_are_none() {
        for n in [0usize, 1, 7, 300] {
            let m = v1::TablePlan {
                setup: Some(v1::TableSetup::default()),
                segments: vec![v1::MotionSegment::default(); n],
                tail_s: 1.5,
                revision: 3,
                start_unix_ns: -5,
                ..Default::default()
            };
            let bytes = m.encode_to_vec();
            assert_eq!(count_field(&bytes, 2), Some(n));
            assert_eq!(count_field(&bytes, 1), Some(1));
            if n > 0 {
                // Cut inside the last segment's length prefix or body.
                assert_eq!(count_field(&bytes[..bytes.len() - 12], 2), None);
            }
        }
        assert_eq!(count_field(&[0xff; 11], 2), None, "an endless varint");
        assert_eq!(count_field(&[0x13], 2), None, "a group start");
    }
}
