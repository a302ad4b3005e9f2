//! Every Zenoh key of the bench, built in one place.
//!
//! `{prefix}/{run_id}/...` where `prefix` defaults to `sinsbench` and `run_id` to
//! `default`; several runs share one Zenoh network without crosstalk by using distinct
//! run ids (or prefixes).
//!
//! | key | message | publisher |
//! |---|---|---|
//! | `{p}/{r}/table/plan` | `TablePlan` | table-sim, at the start and at each revision |
//! | `{p}/{r}/table/truth` | `TruthState` | table-sim, at `truth_rate_hz` |
//! | `{p}/{r}/table/control` | queryable: `RunControl` in, `ControlReply` out | table-sim in command mode |
//! | `{p}/{r}/imu/batch` | `ImuBatch` | imu-emu |
//! | `{p}/{r}/nav/{algorithm}/solution` | `NavSolution` | a navigation client |
//! | `{p}/{r}/nav/{algorithm}/report` | `ErrorReport` | the evaluator (nav-client) |
//! | `{p}/{r}/status/{process}` | `RunStatus` | every process |
//! | `{p}/{r}/eor/{process}` | `EndOfRun` | table-sim, imu-emu, nav-client |
//! | `{p}/{r}/alive/{process}` | liveliness token | every process while it runs |

use std::fmt;

/// A validated key component (non-empty, no `/`, `*`, `$`, `?`, `#`, whitespace).
fn check_chunk(what: &str, s: &str) -> Result<(), KeyError> {
    let bad = s.is_empty()
        || s.chars()
            .any(|c| matches!(c, '/' | '*' | '$' | '?' | '#') || c.is_whitespace());
    if bad {
        Err(KeyError {
            what: what.to_string(),
            value: s.to_string(),
        })
    } else {
        Ok(())
    }
}

/// A rejected key component.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{what} = {value:?}: must be non-empty without '/', '*', '$', '?', '#' or spaces")]
pub struct KeyError {
    pub what: String,
    pub value: String,
}

/// The key space of one run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
    run_id: String,
}

/// Process names used in keys.
pub const TABLE: &str = "table-sim";
pub const IMU: &str = "imu-emu";
pub const NAV: &str = "nav-client";

impl Keys {
    pub fn new(prefix: &str, run_id: &str) -> Result<Self, KeyError> {
        for part in prefix.split('/') {
            check_chunk("prefix", part)?;
        }
        check_chunk("run id", run_id)?;
        Ok(Self {
            prefix: prefix.to_string(),
            run_id: run_id.to_string(),
        })
    }

    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn key(&self, rest: fmt::Arguments) -> String {
        format!("{}/{}/{}", self.prefix, self.run_id, rest)
    }

    pub fn plan(&self) -> String {
        self.key(format_args!("table/plan"))
    }
    pub fn truth(&self) -> String {
        self.key(format_args!("table/truth"))
    }
    pub fn control(&self) -> String {
        self.key(format_args!("table/control"))
    }
    pub fn imu_batch(&self) -> String {
        self.key(format_args!("imu/batch"))
    }
    pub fn nav_solution(&self, algorithm: &str) -> String {
        self.key(format_args!("nav/{algorithm}/solution"))
    }
    pub fn nav_report(&self, algorithm: &str) -> String {
        self.key(format_args!("nav/{algorithm}/report"))
    }
    pub fn status(&self, process: &str) -> String {
        self.key(format_args!("status/{process}"))
    }
    /// All status keys of the run.
    pub fn status_all(&self) -> String {
        self.key(format_args!("status/*"))
    }
    pub fn end_of_run(&self, process: &str) -> String {
        self.key(format_args!("eor/{process}"))
    }
    pub fn alive(&self, process: &str) -> String {
        self.key(format_args!("alive/{process}"))
    }
    /// All liveliness tokens of the run.
    pub fn alive_all(&self) -> String {
        self.key(format_args!("alive/*"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_scoped_by_prefix_and_run() {
        let k = Keys::new("lab/bench1", "run-7").unwrap();
        assert_eq!(k.imu_batch(), "lab/bench1/run-7/imu/batch");
        assert_eq!(k.nav_report("ours"), "lab/bench1/run-7/nav/ours/report");
        assert_ne!(
            Keys::new("lab", "a").unwrap().plan(),
            Keys::new("lab", "b").unwrap().plan()
        );
    }

    #[test]
    fn bad_components_are_rejected() {
        assert!(Keys::new("sinsbench", "a/b").is_err());
        assert!(Keys::new("sins*bench", "a").is_err());
        assert!(Keys::new("", "a").is_err());
        assert!(Keys::new("x", "has space").is_err());
    }
}
