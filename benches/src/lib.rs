//! The workspace's benchmarks: the workloads ([`workloads`]) that the criterion benches
//! in `benches/` and the `perf-report` binary both time, and `perf-report`'s timing
//! ([`timing`]). docs/benchmarks.md gives each one's command and figures.
pub mod timing;
pub mod workloads;
