//! Any bytes on the IMU batch key: decoding never panics, and a batch that decodes is
//! within every documented bound (docs/protocol.md, "What a consumer accepts").
use prost::Message;
use sinsbench_imu::wire::{ImuBatch, MAX_ABS_RATE_RAD_S, MAX_BATCH_SAMPLES};
use sinsbench_proto::v1;

/// The target: one input as libFuzzer gives it.
pub fn check(data: &[u8]) {
    let Ok(m) = v1::ImuBatch::decode(data) else {
        return;
    };
    let Ok(b) = ImuBatch::try_from(&m) else {
        return;
    };
    let n = b.samples.len();
    assert!(n >= 1 && n <= MAX_BATCH_SAMPLES as usize);
    assert!(b.header.first_index >= 1);
    assert!(b.header.first_index.checked_add(n as u64).is_some());
    for (i, s) in b.samples.iter().enumerate() {
        assert_eq!(s.index, b.header.first_index + i as u64);
        let (g, f) = match (&s.increments, &s.rates) {
            (Some(x), None) => (x.dtheta_body_rad, x.dv_body_mps),
            (None, Some(r)) => (r.omega_body_rad_s, r.f_body_mps2),
            _ => panic!("a sample has exactly one form"),
        };
        assert!(g.iter().chain(f.iter()).all(|x| x.is_finite()));
        assert!(g.iter().all(|x| x.abs() <= MAX_ABS_RATE_RAD_S));
    }
}
