//! One strapdown step from increments with coning and sculling on (target and
//! figures: docs/benchmarks.md#strapdown-step).
//! (The workload: `sinsbench_benches::workloads`, which `perf-report` times too.)
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use sinsbench_benches::workloads::StrapdownWork;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("nav_step");
    common::bench_each(&mut group, [StrapdownWork::new()]);
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
