//! libFuzzer on the `wire_batch` target (sinsbench-fuzz-targets, docs/fuzzing.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| sinsbench_fuzz_targets::wire_batch::check(data));
