//! `[run]` section of a scenario: how the services run the loop together.

use serde::Deserialize;

/// Pacing of a run.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Pacing {
    /// As fast as the slowest subscriber allows: reliable delivery, blocking congestion
    /// control, and the table waits for its subscribers before it starts.
    #[default]
    Fast,
    /// Wall-clock paced, as a bench runs.
    Realtime,
}

/// Who drives the table.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Control {
    /// The table runs the scenario's plan as soon as its peers are up.
    #[default]
    Plan,
    /// The table waits for commands on the control key (`RunControl` queries): `start`
    /// appends the scenario's plan, `run_segment`/`run_segment_toml` append one segment,
    /// `stop` ends the run after the queued segments.
    Command,
}

/// `[run]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    pub pacing: Pacing,
    /// Plan mode (default) or command mode.
    pub control: Control,
    /// Rate of the table's truth stream (Hz).
    pub truth_rate_hz: f64,
    /// IMU samples per batch.
    pub batch_samples: u32,
    /// Seconds the IMU keeps sampling the rest pose after the plan.
    pub tail_s: f64,
    /// Realtime: wall-clock lead between the plan announcement and plan time 0 (s), and
    /// in command mode the least lead between a command and its segment's start.
    pub start_delay_s: f64,
    /// How long a process waits for its peers before it gives up (s).
    pub ready_timeout_s: f64,
    /// The navigation client declares the IMU silent after this long without a batch
    /// (s, wall clock).
    pub silence_timeout_s: f64,
    /// Decimation of the CSV time series (s of plan time; 0 = every sample).
    pub series_every_s: f64,
    /// The processes (liveliness names, `alive/{name}`) the table waits for before it
    /// starts; the table and the IMU wait, at the end, until those other than
    /// themselves are gone (so that a consumer's report is never cut short). Default
    /// `["imu-emu", "nav-client"]`; a run scored by the evaluator lists `nav-eval` and
    /// the foreign navigators, e.g. `["imu-emu", "nav-eval", "my-filter"]`.
    pub wait_for: Vec<String>,
    /// How long a consumer waits for a vanished imu-emu or table-sim to come back (s,
    /// wall clock) before it counts the stream as lost. 0 (the default): a vanished
    /// publisher ends the run at once. A restarted publisher resumes exactly where the
    /// consumers stand (`ack/{process}`, docs/protocol.md "Restarts").
    pub resume_window_s: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            pacing: Pacing::Fast,
            control: Control::Plan,
            truth_rate_hz: 100.0,
            batch_samples: 100,
            tail_s: 0.0,
            start_delay_s: 0.5,
            ready_timeout_s: 30.0,
            silence_timeout_s: 3.0,
            series_every_s: 0.01,
            wait_for: vec![
                sinsbench_proto::keys::IMU.into(),
                sinsbench_proto::keys::NAV.into(),
            ],
            resume_window_s: 0.0,
        }
    }
}

/// A rejected `[run]` section.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RunConfigError {
    #[error("run.{field}: {message}")]
    Field {
        field: &'static str,
        message: String,
    },
    #[error("{0}")]
    Parse(String),
}

impl RunConfig {
    pub fn from_toml(text: &str) -> Result<Self, RunConfigError> {
        let c: RunConfig =
            toml::from_str(text).map_err(|e| RunConfigError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every value against its limit.
    pub fn validate(&self) -> Result<(), RunConfigError> {
        let check = |field: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(RunConfigError::Field {
                    field,
                    message: format!("must be in [{lo}, {hi}], got {v}"),
                })
            }
        };
        check("truth_rate_hz", self.truth_rate_hz, 0.1, 10_000.0)?;
        check(
            "batch_samples",
            f64::from(self.batch_samples),
            1.0,
            100_000.0,
        )?;
        check(
            "tail_s",
            self.tail_s,
            0.0,
            sinsbench_nav::config::MAX_TAIL_S,
        )?;
        check("start_delay_s", self.start_delay_s, 0.0, 60.0)?;
        check("ready_timeout_s", self.ready_timeout_s, 0.1, 3600.0)?;
        check("resume_window_s", self.resume_window_s, 0.0, 3600.0)?;
        check("silence_timeout_s", self.silence_timeout_s, 0.05, 3600.0)?;
        check("series_every_s", self.series_every_s, 0.0, 3600.0)?;
        for (i, name) in self.wait_for.iter().enumerate() {
            sinsbench_proto::keys::Keys::new("p", name).map_err(|e| RunConfigError::Field {
                field: "wait_for",
                message: format!("entry {}: {e}", i + 1),
            })?;
        }
        if self
            .wait_for
            .iter()
            .any(|n| n == sinsbench_proto::keys::TABLE)
        {
            return Err(RunConfigError::Field {
                field: "wait_for",
                message: "the table cannot wait for itself (table-sim)".into(),
            });
        }
        Ok(())
    }

    /// The processes that consume the streams (`wait_for` less imu-emu): the table and
    /// the IMU stay up until these are gone.
    pub fn consumers(&self) -> impl Iterator<Item = &str> {
        self.wait_for
            .iter()
            .map(String::as_str)
            .filter(|n| *n != sinsbench_proto::keys::IMU && *n != sinsbench_proto::keys::TABLE)
    }
}
