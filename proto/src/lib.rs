//! Wire schema of the SINS delay test bench: protobuf package `sinsbench.v1`, generated
//! by prost at build time from the `.proto` files under `proto/`, which are the single
//! source of truth (foreign clients generate their bindings from the same files).
//!
//! Units and frames are in every field's name and comment; see `common.proto`.

/// Generated types of package `sinsbench.v1`.
#[allow(clippy::all, missing_docs)]
pub mod v1 {
    include!(concat!(env!("OUT_DIR"), "/sinsbench.v1.rs"));
}

pub mod keys;
pub mod ros2;
pub mod wire;

pub use keys::Keys;

/// The encoded `FileDescriptorSet` of the schema (for MCAP schemas and dynamic decoding).
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/sinsbench_v1_descriptor.bin"));

#[cfg(test)]
mod tests {
    use super::v1;
    use prost::Message;

    #[test]
    fn imu_batch_round_trips() {
        let b = v1::ImuBatch {
            seq: 7,
            first_index: 700,
            count: 1,
            sample_rate_hz: 1000,
            t_first_ns: 700_000_000,
            form: v1::ImuForm::Increments as i32,
            accel_delay_ns: vec![1_000_000, 0, -5],
            gyro_delay_ns: vec![0, 0, 0],
            dtheta_body_rad: vec![1e-6, 2e-6, 3e-6],
            dv_body_mps: vec![0.0, 0.0, 9.8e-3],
            ..Default::default()
        };
        let bytes = b.encode_to_vec();
        assert_eq!(v1::ImuBatch::decode(bytes.as_slice()).unwrap(), b);
    }

    #[test]
    fn descriptor_set_names_the_versioned_package() {
        let fds = prost_types_free_decode(super::FILE_DESCRIPTOR_SET);
        assert!(
            fds.contains("sinsbench.v1"),
            "descriptor lacks package name"
        );
    }

    /// The descriptor set is a protobuf message; its package names appear as plain
    /// UTF-8 strings in the encoding, which is all this test needs.
    fn prost_types_free_decode(bytes: &[u8]) -> String {
        String::from_utf8_lossy(bytes).into_owned()
    }
}
