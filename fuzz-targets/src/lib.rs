//! The fuzz targets (docs/fuzzing.md) as plain functions of the bytes libFuzzer hands
//! them. `fuzz/` wraps each in a libFuzzer binary; the tests below replay every input
//! kept in `fuzz/corpus/<target>` and `fuzz/seeds/<target>` through the same function in
//! the ordinary test run, so a change that breaks a target's invariant on any input
//! the fuzzers have kept fails `cargo test`, without the instrumented build.
//!
//! A target's check panics on a broken invariant (an `assert!`), as under libFuzzer.

pub mod control;
pub mod cores;
pub mod pipeline;
pub mod scenario;
pub mod wire_batch;
pub mod wire_messages;
pub mod wire_plan;

/// A target's check: one input, as libFuzzer hands it over.
pub type Check = fn(&[u8]);

/// Every target, by the name of its fuzz binary and its corpus folder.
pub const TARGETS: [(&str, Check); 7] = [
    ("control", control::check),
    ("cores", cores::check),
    ("pipeline", pipeline::check),
    ("scenario", scenario::check),
    ("wire_batch", wire_batch::check),
    ("wire_messages", wire_messages::check),
    ("wire_plan", wire_plan::check),
];

#[cfg(test)]
mod tests {
    use super::TARGETS;
    use std::path::{Path, PathBuf};

    /// The kept inputs of `target`: its merged corpus and its seeds (regression inputs
    /// of fixed findings among them), sorted by path.
    fn kept_inputs(target: &str) -> Vec<PathBuf> {
        let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
        let mut files = Vec::new();
        for dir in [
            fuzz.join("corpus").join(target),
            fuzz.join("seeds").join(target),
        ] {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            files.extend(entries.map(|e| e.unwrap().path()).filter(|p| p.is_file()));
        }
        files.sort();
        files
    }

    #[test]
    fn every_kept_corpus_input_passes_its_target() {
        // Every target has kept inputs: a target whose corpus went missing would pass
        // here by running nothing.
        let mut failures = Vec::new();
        for (target, check) in TARGETS {
            let inputs = kept_inputs(target);
            assert!(
                inputs.len() >= 100,
                "{target}: only {} kept inputs (fuzz/corpus/{target} missing?)",
                inputs.len()
            );
            for path in inputs {
                let bytes = std::fs::read(&path).unwrap();
                if std::panic::catch_unwind(|| check(&bytes)).is_err() {
                    failures.push(path.display().to_string());
                }
            }
        }
        assert!(
            failures.is_empty(),
            "inputs that fail their target: {failures:#?}"
        );
    }
}
