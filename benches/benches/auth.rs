//! The cost of a run key (docs/protocol.md, "Run keys"): signing and checking one IMU
//! batch's attachment, for a batch of 1 and of 100 samples (increments), beside the
//! encoding of the same batch (what every batch costs anyway).

use criterion::{Criterion, criterion_group, criterion_main};
use prost::Message;
use sinsbench_bus::auth::RunKey;
use sinsbench_proto::v1;
use std::hint::black_box;

fn batch(samples: usize) -> v1::ImuBatch {
    v1::ImuBatch {
        seq: 12,
        first_index: 1201,
        count: samples as u32,
        sample_rate_hz: 2000,
        form: v1::ImuForm::Increments as i32,
        accel_delay_ns: vec![1_000_000, 0, 0],
        gyro_delay_ns: vec![0, 0, 0],
        dtheta_body_rad: (0..3 * samples).map(|i| 1e-6 * i as f64).collect(),
        dv_body_mps: (0..3 * samples).map(|i| 4.9e-3 + 1e-9 * i as f64).collect(),
        ..Default::default()
    }
}

fn bench(c: &mut Criterion) {
    let key = RunKey::new(b"a run key of thirty-two bytes!!!".to_vec()).unwrap();
    let zid = b"e8b6ca31bd63d41c9bb7ae47f3b68211";
    let topic = "sinsbench/default/imu/batch";
    for n in [1usize, 100] {
        let m = batch(n);
        let payload = m.encode_to_vec();
        let attachment = key.sign(topic, zid, &payload);
        c.bench_function(&format!("encode a batch of {n}"), |b| {
            b.iter(|| black_box(&m).encode_to_vec())
        });
        c.bench_function(&format!("sign a batch of {n}"), |b| {
            b.iter(|| key.sign(topic, zid, black_box(&payload)))
        });
        c.bench_function(&format!("verify a batch of {n}"), |b| {
            b.iter(|| key.verify(topic, black_box(&attachment), black_box(&payload)))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
