//! One strapdown step from increments with coning and sculling on (target and
//! figures: docs/benchmarks.md#strapdown-step).
//! (The workload: `sinsbench_benches::workloads`, which `perf-report` times too.)
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sinsbench_benches::workloads::{StrapdownWork, Work};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("nav_step");
    let mut w = StrapdownWork::new();
    group.throughput(Throughput::Elements(w.items()));
    let name = w.name().to_string();
    group.bench_function(name, |b| {
        b.iter_custom(|iters| (0..iters).map(|_| w.run_timed()).sum())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
