//! How every criterion bench times a workload: each run from the workload's prepared
//! start, only the work timed ([`Work::run_timed`]), throughput in its items.
use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Throughput};
use sinsbench_benches::workloads::Work;

/// One criterion function per workload, named after it.
pub fn bench_each<W: Work>(
    group: &mut BenchmarkGroup<'_, WallTime>,
    works: impl IntoIterator<Item = W>,
) {
    for mut w in works {
        group.throughput(Throughput::Elements(w.items()));
        let name = w.name().to_string();
        group.bench_function(name, |b| {
            b.iter_custom(|iters| (0..iters).map(|_| w.run_timed()).sum())
        });
    }
}
