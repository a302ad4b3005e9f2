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
//! | `{p}/{r}/nav/{algorithm}/eor` | `EndOfRun` | a navigation client, after its last solution |
//! | `{p}/{r}/nav/{algorithm}/report` | `ErrorReport` | nav-client (its own), nav-eval (each algorithm it scores) |
//! | `{p}/{r}/nav/{algorithm}/errors` | `ErrorSample` | nav-client, as its error series is produced (not lossless) |
//! | `{p}/{r}/ack/{process}` | queryable: `StreamPosition` out | nav-client, nav-eval (where the streams stand, for a restarted publisher) |
//! | `{p}/{r}/flow/{process}` | `StreamPosition` (no plan) | nav-client: where its streams stand, for the publishers' windows |
//! | `{p}/{r}/status/{process}` | `RunStatus` | table-sim, nav-client |
//! | `{p}/{r}/eor/{process}` | `EndOfRun` | table-sim, imu-emu, nav-client |
//! | `{p}/{r}/alive/{process}` | liveliness token | every other process while it runs |
//! | `{p}/{r}/alive/{process}/{zid}` | liveliness token | table-sim, imu-emu (stream publishers) while they run |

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
pub const EVAL: &str = "nav-eval";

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
    /// The end-of-run of an algorithm's solution stream.
    pub fn nav_end_of_run(&self, algorithm: &str) -> String {
        self.key(format_args!("nav/{algorithm}/eor"))
    }
    /// Every algorithm's solution key.
    pub fn nav_solution_all(&self) -> String {
        self.key(format_args!("nav/*/solution"))
    }
    /// Every algorithm's end-of-run key.
    pub fn nav_end_of_run_all(&self) -> String {
        self.key(format_args!("nav/*/eor"))
    }
    /// The `{algorithm}` of a key under `nav/` of this run, if it is one.
    pub fn algorithm_of<'a>(&self, key: &'a str) -> Option<&'a str> {
        let rest = key
            .strip_prefix(self.prefix.as_str())?
            .strip_prefix('/')?
            .strip_prefix(self.run_id.as_str())?
            .strip_prefix("/nav/")?;
        let (alg, _) = rest.split_once('/')?;
        (!alg.is_empty()).then_some(alg)
    }
    /// Checks an algorithm name for use in keys.
    pub fn check_algorithm(name: &str) -> Result<(), KeyError> {
        check_chunk("algorithm", name)
    }
    pub fn nav_report(&self, algorithm: &str) -> String {
        self.key(format_args!("nav/{algorithm}/report"))
    }
    /// An algorithm's running error series (a display stream).
    pub fn nav_errors(&self, algorithm: &str) -> String {
        self.key(format_args!("nav/{algorithm}/errors"))
    }
    /// Every algorithm's error series.
    pub fn nav_errors_all(&self) -> String {
        self.key(format_args!("nav/*/errors"))
    }
    /// Every algorithm's report.
    pub fn nav_report_all(&self) -> String {
        self.key(format_args!("nav/*/report"))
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
    /// The liveliness token of a process that publishes no stream of the run.
    pub fn alive(&self, process: &str) -> String {
        self.key(format_args!("alive/{process}"))
    }
    /// The liveliness token of a stream publisher (table-sim, imu-emu): it names the
    /// publishing session's Zenoh id, which every message of its streams carries as
    /// its attachment, so that a consumer can tell the announced publisher from any
    /// other session publishing on the same keys.
    pub fn alive_source(&self, process: &str, zid: &str) -> String {
        self.key(format_args!("alive/{process}/{zid}"))
    }
    /// Either form of a process's liveliness token (`alive/{process}` and
    /// `alive/{process}/{zid}`).
    pub fn alive_any(&self, process: &str) -> String {
        self.key(format_args!("alive/{process}/**"))
    }
    /// The process and, for a stream publisher, the session id a liveliness token of
    /// the run names.
    pub fn alive_of<'a>(&self, key: &'a str) -> Option<(&'a str, Option<&'a str>)> {
        let rest = self.relative(key)?.strip_prefix("alive/")?;
        match rest.split_once('/') {
            Some((p, z)) if !p.is_empty() && !z.is_empty() && !z.contains('/') => {
                Some((p, Some(z)))
            }
            Some(_) => None,
            None => (!rest.is_empty()).then_some((rest, None)),
        }
    }
    /// The queryable where consumer `process` says where the streams stand for it
    /// (`StreamPosition`): what a restarted publisher resumes from.
    pub fn ack(&self, process: &str) -> String {
        self.key(format_args!("ack/{process}"))
    }
    /// Every consumer's position queryable.
    pub fn ack_all(&self) -> String {
        self.key(format_args!("ack/*"))
    }
    /// Where consumer `process` reports how far it has taken the streams (the
    /// publishers' windows).
    pub fn flow(&self, process: &str) -> String {
        self.key(format_args!("flow/{process}"))
    }
    /// Every consumer's flow reports.
    pub fn flow_all(&self) -> String {
        self.key(format_args!("flow/*"))
    }
    /// Every key of the run.
    pub fn all(&self) -> String {
        self.key(format_args!("**"))
    }
    /// `key` relative to the run (`imu/batch`), if it is one of the run's keys.
    pub fn relative<'a>(&self, key: &'a str) -> Option<&'a str> {
        key.strip_prefix(self.prefix.as_str())?
            .strip_prefix('/')?
            .strip_prefix(self.run_id.as_str())?
            .strip_prefix('/')
    }
    /// The run's key for a relative `topic` (the inverse of [`Keys::relative`]).
    pub fn absolute(&self, topic: &str) -> String {
        self.key(format_args!("{topic}"))
    }
    /// All liveliness tokens of the run.
    pub fn alive_all(&self) -> String {
        self.key(format_args!("alive/**"))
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
        assert_eq!(k.algorithm_of(&k.nav_solution("py-sins")), Some("py-sins"));
        assert_eq!(k.algorithm_of(&k.nav_end_of_run("x")), Some("x"));
        assert_eq!(k.algorithm_of(&k.imu_batch()), None);
        assert_eq!(
            Keys::new("lab/bench1", "run-8")
                .unwrap()
                .algorithm_of(&k.nav_solution("x")),
            None
        );
        assert_eq!(
            k.alive_of(&k.alive_source("imu-emu", "ab12")),
            Some(("imu-emu", Some("ab12")))
        );
        assert_eq!(
            k.alive_of(&k.alive("nav-client")),
            Some(("nav-client", None))
        );
        assert_eq!(k.alive_of("lab/bench1/run-7/alive/a/b/c"), None);
        assert_eq!(k.alive_of(&k.imu_batch()), None);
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
