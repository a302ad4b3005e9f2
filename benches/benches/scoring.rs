//! Scoring of one solution per IMU sample: its errors against the truth, the linear
//! error model stepped beside it with the delay forcing, the segment and drift
//! bookkeeping (target and figures: docs/benchmarks.md#scoring).
//!
//! Three workloads: the 1 h bench scenario's roll (one accelerometer delay group, the
//! end-to-end benchmark's load), a 1-axis roll with a lever arm and six different
//! delays, and a 3-axis 1:2 precession with six different delays.
//! (The workloads: `sinsbench_benches::workloads`, which `perf-report` times too.)
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use sinsbench_benches::workloads::ScoringWork;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("scoring");
    common::bench_each(&mut group, ScoringWork::all());
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
