//! One pass of the model fit over a record (docs/physics.md#model-fit): the prediction
//! of the covariance a plan will give (`estimator::predict`, one Gauss–Newton pass),
//! per IMU interval of the record (figures: docs/benchmarks.md#model-fit).
//!
//! Two workloads of 20 s at 1000 Hz, six different delays, delays and biases fitted:
//! a roll about a horizontal axis with the accelerometers at the axes' intersection
//! (the sensed values' time derivative analytic), and the same with a lever arm (the
//! derivative by central differences, two plan evaluations more per delay).
//! (The workloads: `sinsbench_benches::workloads`, which `perf-report` times too.)
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use sinsbench_benches::workloads::FitWork;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("model_fit");
    group.sample_size(10);
    common::bench_each(&mut group, FitWork::all());
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
