//! IMU generation throughput: increments, all six channels delayed differently, every
//! instrument error on (target and figures: docs/benchmarks.md#imu-generation).
//! (The workloads: `sinsbench_benches::workloads`, which `perf-report` times too.)
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use sinsbench_benches::workloads::ImuWork;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("imu_generation");
    common::bench_each(&mut group, ImuWork::all());
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
