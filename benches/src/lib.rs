//! The workspace's criterion benchmarks, in `benches/` (docs/benchmarks.md gives each
//! one's command and figures). This library is empty.
