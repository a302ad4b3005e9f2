//! The run report: a public contract (README.md "The report"). Field names are stable;
//! new fields may be added. One model, produced whole by the scorer
//! ([`crate::session::Scorer::report`]), concluded with the stream counts and the
//! verdict ([`Report::conclude`]), written as `report.json` and read back typed
//! ([`Report::read`]) by the launcher and the experiments.

use crate::errors::NavErrors;
use serde::{Deserialize, Serialize};

/// Schema tag written into every report.
pub const REPORT_SCHEMA: &str = "sinsbench.report.v1";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// True when the run completed with every IMU sample received in order.
    pub ok: bool,
    /// Why not, or "ok".
    pub reason: String,
}

/// What the verdict of a run is made of: the counts of its streams and how it ended.
#[derive(Clone, Debug)]
pub struct RunCounts<'a> {
    pub imu: &'a ImuStats,
    pub stream: &'a StreamStats,
    /// The IMU's end-of-run gave a reason other than a complete plan.
    pub imu_cut_short: Option<&'a str>,
    /// A signal ended the run.
    pub interrupted: bool,
    /// The silence timeout in force (s), named when the IMU fell silent.
    pub silence_timeout_s: f64,
    /// Every number of the results is finite.
    pub finite: bool,
    /// What is wrong with a foreign algorithm's solution stream (the evaluator's).
    pub solution_problem: Option<String>,
    /// What is wrong with the model fit the run asked for: it failed, or it does not
    /// describe its record (`ModelFit::consistent`).
    pub model_fit_problem: Option<String>,
}

/// The verdict of a run: "ok" only for complete, in-order streams (IMU and truth) whose
/// results are finite; otherwise the first problem found, in the order below (the
/// cause before its consequences: a vanished IMU before the samples it did not send).
/// " on the stream of session X": where a stream's fault was seen (whoever sent it).
fn on(session: &Option<String>) -> String {
    session
        .as_deref()
        .map_or(String::new(), |z| format!(" on the stream of session {z}"))
}

pub fn verdict(c: &RunCounts) -> Status {
    let s = c.stream;
    let reason = if s.imu_gone && !s.imu_end_of_run {
        format!(
            "imu-emu disappeared before the end of the run (stream lost){}",
            if c.interrupted {
                "; then interrupted by a signal"
            } else {
                ""
            }
        )
    } else if let Some(why) = c.imu_cut_short {
        format!(
            "imu-emu's end-of-run came before the plan's end ({why}): {} IMU samples lost",
            c.imu.lost
        )
    } else if c.interrupted {
        "interrupted by a signal".to_string()
    } else if s.imu_silent {
        let behind = s.silent_behind.as_ref().map_or(String::new(), |b| {
            let session = &b.session;
            match b.next_index {
                Some(n) => format!(
                    "; the required consumer {} (session {session}) had taken it only to \
                     sample {n} of {} (the IMU keeps at most a window ahead of its slowest \
                     required consumer)",
                    b.process, b.our_next_index
                ),
                None => format!(
                    "; the required consumer {} (session {session}) sent no flow report \
                     (the IMU's puts then wait for it)",
                    b.process
                ),
            }
        });
        format!(
            "the IMU stream fell silent for more than {} s{behind}",
            c.silence_timeout_s
        )
    } else if c.imu.lost > 0 {
        format!("{} IMU samples lost{}", c.imu.lost, on(&s.imu_session))
    } else if s.lost_batches > 0 {
        format!("{} IMU batches lost{}", s.lost_batches, on(&s.imu_session))
    } else if c.imu.out_of_order > 0 || s.out_of_order_batches > 0 {
        format!("IMU batches out of order{}", on(&s.imu_session))
    } else if s.held_batches > 0 {
        format!(
            "{} IMU batches measured a plan revision that never arrived",
            s.held_batches
        )
    } else if s.table_gone && !s.table_end_of_run {
        format!(
            "table-sim disappeared before the end of the run: {} truth messages lost",
            s.truth_lost
        )
    } else if s.truth_dropped > 0 {
        format!(
            "{} truth messages dropped: the consumer fell behind the table",
            s.truth_dropped
        )
    } else if s.truth_lost > 0 {
        format!(
            "{} truth messages lost{}{}",
            s.truth_lost,
            if s.table_end_of_run {
                ""
            } else {
                " (no end-of-run from table-sim)"
            },
            s.truth_received_span
                .as_ref()
                .map_or(String::new(), |d| format!(": {d}"))
        )
    } else if s.truth_mismatches > 0 {
        format!(
            "{} truth messages disagree with the announced plan (max angle deviation {:.3e} rad)",
            s.truth_mismatches, s.truth_max_angle_dev_rad
        )
    } else if let Some(p) = &c.solution_problem {
        p.clone()
    } else if !c.finite {
        "the results are not finite (NaN or infinite errors)".to_string()
    } else if c.imu.samples == 0 {
        "no IMU sample was navigated".to_string()
    } else if let Some(p) = &c.model_fit_problem {
        p.clone()
    } else {
        "ok".to_string()
    };
    // What the consumer saw of its own clock comes first: a stream that broke while
    // the consumer itself was not running is not the publishers' doing.
    let reason = match &s.own_stall {
        Some(stall) if reason != "ok" => format!("{stall}; then {reason}"),
        _ => reason,
    };
    Status {
        ok: reason == "ok",
        reason,
    }
}

/// A required consumer that stood behind when the stream fell silent.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConsumerBehind {
    /// Its process name (one of `[run] wait_for`).
    pub process: String,
    /// Its session id, from its token (quoted when it is not a plain id).
    pub session: String,
    /// The next sample index its last flow report gave; absent: it never sent one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub next_index: Option<u64>,
    /// The next sample index this consumer expected when the stream fell silent.
    pub our_next_index: u64,
}

/// A session heard on a role's keys (the plan, the truth, the batches, the end-of-run),
/// as the consumer saw it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SessionSeen {
    /// Its id as it came (with a run key, the id and what was wrong with its tag);
    /// empty: no id at all.
    pub session: String,
    /// The role whose keys it sent on (`table-sim`, `imu-emu`).
    pub role: String,
    /// It was the role's announced session (its messages were judged as the role's;
    /// the others were foreign).
    pub announced: bool,
    /// Its messages heard.
    pub messages: u64,
    /// Of those, the ones not taken: foreign (every message of a session not
    /// announced), malformed, refused by a rule, or out of order.
    #[serde(default)]
    pub refused: u64,
}

/// Transport-level counts of the run (nav-client's view).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StreamStats {
    /// The hash of the plan taken (its setup and segments, the latest revision's):
    /// the same for every process of the run (`sinsbench_stream::plan_hash`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_hash: Option<String>,
    /// The longest time the consumer itself did not run while its streams were open
    /// (a gap of its own monotonic clock between two of its steps, past
    /// `sinsbench_stream::OWN_STALL`: a stopped process, swap, an overloaded machine),
    /// said in words; first in the verdict of a run that is not ok.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub own_stall: Option<String>,
    /// The sessions announced as the IMU and the table (the latest, after a
    /// restart): every stream message accepted came from them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_session: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_session: Option<String>,
    /// Every session heard on the table's and the IMU's keys (at most 64, the rest
    /// together): who sent what, whether it was the role's announced session.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sessions: Vec<SessionSeen>,
    pub batches: u64,
    pub lost_batches: u64,
    pub out_of_order_batches: u64,
    /// Messages on our keys that could not be decoded.
    pub malformed_messages: u64,
    /// Messages that decoded but did not fit the run (a batch that does not follow the
    /// last one or reaches past the plan, a changed IMU header, a revision of a closed
    /// plan, a second session announcing a role), refused without changing it.
    #[serde(default)]
    pub refused_messages: u64,
    /// Why the first malformed or refused message was dropped.
    #[serde(default)]
    pub first_refusal: Option<String>,
    /// Stream messages (plan, truth, batches, end-of-run) from a session other than
    /// the one announced for the role: ignored.
    #[serde(default)]
    pub foreign_messages: u64,
    /// Where the first foreign message came from.
    #[serde(default)]
    pub first_foreign: Option<String>,
    /// Messages the transport dropped because they were larger than our sessions
    /// accept (64 MiB): none of ours is, so they came from another peer, on a key that
    /// cannot be known (Zenoh drops them before reading it). The stream is judged by
    /// what arrived.
    #[serde(default)]
    pub dropped_for_size: u64,
    /// When the IMU stream fell silent here: a required consumer (`[run] wait_for`)
    /// up at that moment that had not taken the stream as far as this consumer had,
    /// by its own flow reports, or that never reported one (docs/protocol.md#flow). The
    /// IMU keeps no more than a window ahead of its slowest required consumer, so that
    /// consumer holds the stream; named in the verdict.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub silent_behind: Option<ConsumerBehind>,
    pub truth_messages: u64,
    /// Truth messages the table sent (per its announced `truth_rate_hz`) that never
    /// arrived.
    pub truth_lost: u64,
    /// Truth messages dropped here because the inbox was full (the consumer fell
    /// behind); they count in `truth_lost` too.
    #[serde(default)]
    pub truth_dropped: u64,
    /// Where the truth received lies in the run, when some was lost (start, inside or
    /// end of the run): absent on a complete stream.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth_received_span: Option<String>,
    /// Truth messages whose gimbal angles or attitude differ from the truth evaluated
    /// here from the announced plan by more than their time-stamp rounding allows.
    pub truth_mismatches: u64,
    /// Largest angle difference seen in that cross-check (rad).
    pub truth_max_angle_dev_rad: f64,
    /// IMU batches still waiting, at the end, for a plan revision that never came.
    pub held_batches: u64,
    /// The IMU's end-of-run arrived.
    pub imu_end_of_run: bool,
    /// The table's end-of-run arrived (awaited, bounded, before `truth_lost` is
    /// counted).
    pub table_end_of_run: bool,
    /// The IMU's liveliness token disappeared before its end of run.
    pub imu_gone: bool,
    /// The table's liveliness token disappeared before its end of run.
    #[serde(default)]
    pub table_gone: bool,
    /// Times a vanished imu-emu came back (a new session announced the role) and the
    /// stream went on from the next sample this consumer expected.
    #[serde(default)]
    pub imu_restarts: u64,
    /// Times a vanished table-sim came back.
    #[serde(default)]
    pub table_restarts: u64,
    /// What interrupted the streams and how they went on, in order.
    #[serde(default)]
    pub interruptions: Vec<String>,
    /// No IMU batch for longer than the silence timeout.
    pub imu_silent: bool,
    /// Samples per second of wall-clock time: least-squares slope of the samples
    /// received against the batches' arrival times.
    pub received_rate_hz: Option<f64>,
    /// Realtime pacing only: each sample's latency from its wall-clock instant (the
    /// plan's start plus its nominal time) to its arrival in the navigator.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency: Option<crate::latency::LatencyStats>,
    /// Realtime pacing only: the same from each sample's instant to the moment the
    /// transport handed its batch to the navigator's process (its subscription's
    /// callback), before the process's own queue: `latency` less this is the time a
    /// batch waited inside the navigator's process.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_at_receipt: Option<crate::latency::LatencyStats>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmentOut {
    pub index: usize,
    pub kind: String,
    pub label: String,
    pub start_s: f64,
    pub end_s: f64,
    pub dv_enu_mps: [f64; 3],
    /// The step bridged between line fits over the holds around the segment.
    pub bridged_dv_enu_mps: Option<[f64; 3]>,
    /// The step less the drift the errors carried into the segment cause during it.
    pub drift_corrected_dv_enu_mps: [f64; 3],
    /// Slope of the heading error over the segment's steady part (its ramps excluded).
    pub heading_drift_deg_h: Option<f64>,
    /// Precession segments: slopes of the attitude error's ENU components over the
    /// steady part, the measured counterpart of `-mean_gyro_forcing_enu_deg_h`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude_drift_enu_deg_h: Option<[f64; 3]>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearSegment {
    pub index: usize,
    pub dv_enu_mps: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearModel {
    #[serde(rename = "final")]
    pub final_errors: Option<FinalErrors>,
    pub heading_drift_deg_h: Option<f64>,
    pub segments: Vec<LinearSegment>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClosedFormSegment {
    pub index: usize,
    pub kind: String,
    /// Rotation segments: docs/physics.md#roll-step roll law (general axis, unequal delays).
    pub dv_enu_mps: Option<[f64; 3]>,
    /// Rocking: exact J1 law and small-amplitude form.
    pub heading_drift_deg_h: Option<f64>,
    pub heading_drift_small_amplitude_deg_h: Option<f64>,
    /// Precession: time average of the gyro-delay forcing over the cruise.
    pub mean_gyro_forcing_enu_deg_h: Option<[f64; 3]>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClosedForm {
    pub segments: Vec<ClosedFormSegment>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatedDelays {
    pub method: String,
    /// Accelerometer delay minus the gyro delay of the roll axis, per instrument axis.
    pub accel_minus_gyro_delay_ns: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Predicted {
    pub closed_form: ClosedForm,
    pub linear_model: Option<LinearModel>,
    pub estimated_delays: Option<EstimatedDelays>,
    /// The model-based fit of the delays and instrument errors (docs/physics.md#model-fit),
    /// when `[nav.estimate]` asks for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_fit: Option<ModelFit>,
}

/// The model-based fit (docs/physics.md#model-fit): every parameter asked for, with
/// its 1σ from the IMU's noise model, and what the plan cannot observe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelFit {
    pub method: String,
    /// Why there is no fit (too short, too long a record...); the rest is empty then.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub epoch_s: f64,
    pub epochs: usize,
    pub iterations: u32,
    /// The iteration stopped on its criterion (the step below 1e-3 of every 1σ): not
    /// by itself a sign the fit is right; `consistent` is.
    pub converged: bool,
    /// Weighted residual sum of squares per degree of freedom (about 1 when the noise
    /// model describes the IMU, over the degrees of freedom the noise weighs; at most 1
    /// without noise, where the floors weigh and the 1σ are floors).
    pub chi2_per_dof: f64,
    /// The fit describes its record (docs/physics.md#model-fit): converged, `chi2_per_dof`
    /// within `chi2_band`, and with noise its residuals white (`lag1_correlation`
    /// within its bound). A run whose fit is not consistent is not ok.
    #[serde(default)]
    pub consistent: bool,
    /// The gate's figures, or why it failed.
    #[serde(default)]
    pub consistency: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chi2_band: Option<[f64; 2]>,
    /// The lag-1 correlation of the normalised residuals and its bound (with noise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag1_correlation: Option<[f64; 2]>,
    /// Rank of the information matrix among `parameters.len()`, and its condition
    /// number over the observed directions (each parameter normalised by the larger of
    /// its information and its prior's: docs/physics.md#model-fit).
    pub rank: usize,
    pub condition_number: Option<f64>,
    pub parameters: Vec<FittedParameter>,
    /// Differences of two delays of the same triad, with their 1σ (the correlation
    /// included): observed even where neither delay is alone (rocking about one axis).
    pub delay_differences: Vec<FittedDifference>,
    /// A basis of the combinations the plan does not observe (coefficients in SI units:
    /// s, rad/s, m/s², 1), e.g. `1 tau_g1 + 1 tau_g2`.
    pub unobservable: Vec<String>,
    /// The covariance of the parameters in their report units (`parameters` order,
    /// row by row; null where either parameter is not observable).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub covariance: Vec<Vec<Option<f64>>>,
}

/// One fitted parameter, in its report unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FittedParameter {
    pub name: String,
    pub unit: String,
    pub observable: bool,
    pub value: Option<f64>,
    pub sigma: Option<f64>,
}

/// A fitted delay difference (ns).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FittedDifference {
    pub name: String,
    pub value_ns: f64,
    pub sigma_ns: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub schema: String,
    pub scenario: String,
    pub run_id: String,
    pub algorithm: String,
    pub status: Status,
    pub imu: ImuStats,
    pub vertical_channel: String,
    pub delays_compensated: bool,
    #[serde(rename = "final")]
    pub final_errors: FinalErrors,
    pub heading_drift_deg_h: Option<f64>,
    pub segments: Vec<SegmentOut>,
    pub predicted: Predicted,
    pub stream: StreamStats,
    /// The solution stream of an algorithm scored by the evaluator (`nav-eval`);
    /// absent from nav-client's own report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solution: Option<SolutionStats>,
    /// The truth of a bench log rebuilt from the table's encoders (`nav-log run`);
    /// absent when the truth is the plan as commanded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_truth: Option<crate::bench_log::EncoderTruth>,
}

/// How an algorithm's solution stream arrived at the evaluator. Solutions are
/// expected for every IMU sample 1 ..= the IMU's last sample, in order; a missing one
/// is skipped (never interpolated over), a bad one is counted and not scored.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SolutionStats {
    /// Solutions received (all, good or bad).
    pub received: u64,
    /// Solutions scored.
    pub scored: u64,
    /// IMU samples in 1 ..= `expected_last_index` without a scored solution.
    pub skipped: u64,
    /// The last sample index a solution was expected for (the IMU's last sample).
    pub expected_last_index: u64,
    pub first_index: Option<u64>,
    pub last_index: Option<u64>,
    /// Solutions for a sample at or before one already scored.
    pub out_of_order: u64,
    /// Solutions refused for their values (non-finite, not a unit quaternion, latitude
    /// out of range, time stamp not the sample's, wrong algorithm name, past the IMU's
    /// last sample).
    pub bad_values: u64,
    /// The first refusal, with the field and the limit.
    pub first_bad: Option<String>,
    /// Lag in IMU samples: the newest IMU sample the evaluator had seen when the
    /// solution arrived, less the solution's sample (largest, and mean).
    pub lag_samples_max: u64,
    pub lag_samples_mean: f64,
    /// Realtime pacing: wall-clock time from the sample's nominal time to the
    /// solution's arrival (s; largest, and mean).
    pub lag_wall_s_max: Option<f64>,
    pub lag_wall_s_mean: Option<f64>,
    /// Solutions that arrived later than the evaluator's `--max-lag-s` (realtime).
    pub late: u64,
    /// The algorithm's end-of-run (`nav/{algorithm}/eor`) arrived.
    pub end_of_run: bool,
    /// The algorithm's liveliness token went away before its stream was complete.
    pub gone: bool,
}

/// Who made a report, on what.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Identity {
    /// The scenario file, as given.
    pub scenario: String,
    pub run_id: String,
    pub algorithm: String,
}

/// How a run ended, besides its stream counts (see [`RunCounts`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Ending {
    pub imu_cut_short: Option<String>,
    pub interrupted: bool,
    pub silence_timeout_s: f64,
    pub solution_problem: Option<String>,
}

/// The IMU stream as received.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuStats {
    pub rate_hz: u32,
    /// `"increments"` or `"rates"`.
    pub form: String,
    pub samples: u64,
    pub lost: u64,
    pub out_of_order: u64,
}

/// Errors at the end of the run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinalErrors {
    pub t_s: f64,
    pub vel_err_enu_mps: [f64; 3],
    pub pos_err_enu_m: [f64; 3],
    pub att_err_enu_rad: [f64; 3],
    pub heading_err_rad: f64,
}

impl From<&NavErrors> for FinalErrors {
    fn from(e: &NavErrors) -> Self {
        Self {
            t_s: e.t_s,
            vel_err_enu_mps: e.vel_err_enu_mps.into(),
            pos_err_enu_m: e.pos_err_enu_m.into(),
            att_err_enu_rad: e.att_err_enu_rad.into(),
            heading_err_rad: e.heading_err_rad,
        }
    }
}

impl FinalErrors {
    fn is_finite(&self) -> bool {
        self.vel_err_enu_mps
            .iter()
            .chain(&self.pos_err_enu_m)
            .chain(&self.att_err_enu_rad)
            .chain([&self.heading_err_rad, &self.t_s])
            .all(|x| x.is_finite())
    }
}

/// One point of the error time series (`series.csv`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeriesPoint {
    pub t_s: f64,
    pub axis_angle_rad: [f64; 3],
    pub vel_err_enu_mps: [f64; 3],
    pub att_err_enu_rad: [f64; 3],
    pub linear_vel_err_enu_mps: Option<[f64; 3]>,
}

impl Report {
    /// Sets the stream counts and the verdict of the run ([`verdict`]).
    pub fn conclude(&mut self, stream: StreamStats, ending: &Ending) {
        self.stream = stream;
        self.status = verdict(&RunCounts {
            imu: &self.imu,
            stream: &self.stream,
            imu_cut_short: ending.imu_cut_short.as_deref(),
            interrupted: ending.interrupted,
            silence_timeout_s: ending.silence_timeout_s,
            finite: self.is_finite(),
            solution_problem: ending.solution_problem.clone(),
            model_fit_problem: self.model_fit_problem(),
        });
    }

    /// What is wrong with the model fit the run asked for, if anything: "ok" is said
    /// only of a fit that describes its record.
    pub fn model_fit_problem(&self) -> Option<String> {
        let fit = self.predicted.model_fit.as_ref()?;
        match &fit.error {
            Some(e) => Some(format!("the model fit failed: {e}")),
            None if !fit.consistent => Some(format!(
                "the model fit is not consistent: {}",
                fit.consistency
            )),
            None => None,
        }
    }

    /// Whether every number of the results is finite, measured and predicted (a run
    /// that integrated a NaN or an overflow is never "ok").
    pub fn is_finite(&self) -> bool {
        fn all<'a>(xs: impl IntoIterator<Item = &'a f64>) -> bool {
            xs.into_iter().all(|x| x.is_finite())
        }
        let p = &self.predicted;
        self.final_errors.is_finite()
            && all(&self.heading_drift_deg_h)
            && self.segments.iter().all(|s| {
                all(s
                    .dv_enu_mps
                    .iter()
                    .chain(&s.drift_corrected_dv_enu_mps)
                    .chain(s.bridged_dv_enu_mps.iter().flatten())
                    .chain(&s.heading_drift_deg_h)
                    .chain([&s.start_s, &s.end_s]))
            })
            && p.closed_form.segments.iter().all(|c| {
                all(c
                    .dv_enu_mps
                    .iter()
                    .flatten()
                    .chain(&c.heading_drift_deg_h)
                    .chain(&c.heading_drift_small_amplitude_deg_h)
                    .chain(c.mean_gyro_forcing_enu_deg_h.iter().flatten()))
            })
            && p.linear_model.as_ref().is_none_or(|l| {
                l.final_errors.as_ref().is_none_or(FinalErrors::is_finite)
                    && all(&l.heading_drift_deg_h)
                    && l.segments.iter().all(|s| all(&s.dv_enu_mps))
            })
            && p.estimated_delays
                .as_ref()
                .is_none_or(|e| all(&e.accel_minus_gyro_delay_ns))
            && all(self
                .stream
                .received_rate_hz
                .iter()
                .chain([&self.stream.truth_max_angle_dev_rad]))
            && self.solution.as_ref().is_none_or(|s| {
                all([&s.lag_samples_mean]
                    .into_iter()
                    .chain(&s.lag_wall_s_max)
                    .chain(&s.lag_wall_s_mean))
            })
    }

    /// Segment `index` (1-based, as in the report).
    pub fn segment(&self, index: usize) -> Option<&SegmentOut> {
        self.segments.iter().find(|s| s.index == index)
    }

    /// The closed-form prediction for segment `index` (1-based).
    pub fn closed_form(&self, index: usize) -> Option<&ClosedFormSegment> {
        self.predicted
            .closed_form
            .segments
            .iter()
            .find(|s| s.index == index)
    }

    /// The linear model's velocity change over segment `index` (1-based).
    pub fn linear_dv(&self, index: usize) -> Option<[f64; 3]> {
        self.predicted
            .linear_model
            .as_ref()?
            .segments
            .iter()
            .find(|s| s.index == index)
            .map(|s| s.dv_enu_mps)
    }

    /// The 1-based indices of the segments of `kind`.
    pub fn indices_of(&self, kind: &str) -> Vec<usize> {
        self.segments
            .iter()
            .filter(|s| s.kind == kind)
            .map(|s| s.index)
            .collect()
    }

    /// Reads a `report.json`.
    pub fn read(path: &std::path::Path) -> std::io::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        serde_json::from_str(&text).map_err(|e| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: not a {REPORT_SCHEMA} report: {e}", path.display()),
            )
        })
    }

    /// The wire summary of the report (`ErrorReport`, on `nav/{algorithm}/report`).
    pub fn to_wire(&self) -> sinsbench_proto::v1::ErrorReport {
        use sinsbench_proto::v1;
        let v = |a: [f64; 3]| v1::Vec3 {
            x: a[0],
            y: a[1],
            z: a[2],
        };
        let f = &self.final_errors;
        v1::ErrorReport {
            algorithm: self.algorithm.clone(),
            t_ns: sins_core::units::s_to_ns(f.t_s),
            vel_err_enu_mps: Some(v(f.vel_err_enu_mps)),
            pos_err_enu_m: Some(v(f.pos_err_enu_m)),
            att_err_enu_rad: Some(v(f.att_err_enu_rad)),
            heading_err_rad: f.heading_err_rad,
            heading_drift_deg_h: self.heading_drift_deg_h.unwrap_or(f64::NAN),
            samples: self.imu.samples,
            lost: self.imu.lost,
            out_of_order: self.imu.out_of_order,
            segments: self
                .segments
                .iter()
                .map(|s| v1::SegmentError {
                    index: s.index as u32,
                    kind: s.kind.clone(),
                    start_s: s.start_s,
                    end_s: s.end_s,
                    dv_enu_mps: Some(v(s.dv_enu_mps)),
                })
                .collect(),
        }
    }
}

/// Writes `report.json` and `series.csv` into `dir` (created); returns their paths.
pub fn write_report_files(
    dir: &std::path::Path,
    report: &Report,
    series: &[SeriesPoint],
) -> std::io::Result<(std::path::PathBuf, std::path::PathBuf)> {
    let json = write_report_json(dir, report)?;
    let csv = dir.join("series.csv");
    std::fs::write(&csv, series_csv(series)).map_err(|e| with_path(&csv, e))?;
    Ok((json, csv))
}

fn with_path(p: &std::path::Path, e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("{}: {e}", p.display()))
}

/// Writes `report.json` into `dir` (created if needed); returns its path.
pub fn write_report_json(
    dir: &std::path::Path,
    report: &Report,
) -> std::io::Result<std::path::PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| with_path(dir, e))?;
    let json = dir.join("report.json");
    let text = serde_json::to_string_pretty(report).map_err(std::io::Error::other)?;
    std::fs::write(&json, text).map_err(|e| with_path(&json, e))?;
    Ok(json)
}

/// The first line of the series CSV.
pub const SERIES_CSV_HEADER: &str = "t_s,angle1_rad,angle2_rad,angle3_rad,vel_err_e_mps,vel_err_n_mps,vel_err_u_mps,\
     att_err_e_rad,att_err_n_rad,att_err_u_rad,lin_vel_err_e_mps,lin_vel_err_n_mps\n";

/// One line of the series CSV.
pub fn series_csv_row(p: &SeriesPoint) -> String {
    let lin = p
        .linear_vel_err_enu_mps
        .map_or(",".to_string(), |v| format!("{:e},{:e}", v[0], v[1]));
    format!(
        "{},{},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{}\n",
        p.t_s,
        p.axis_angle_rad[0],
        p.axis_angle_rad[1],
        p.axis_angle_rad[2],
        p.vel_err_enu_mps[0],
        p.vel_err_enu_mps[1],
        p.vel_err_enu_mps[2],
        p.att_err_enu_rad[0],
        p.att_err_enu_rad[1],
        p.att_err_enu_rad[2],
        lin
    )
}

/// The time series as CSV: plan time, table angles, errors (and the linear model's).
pub fn series_csv(series: &[SeriesPoint]) -> String {
    let mut out = String::from(SERIES_CSV_HEADER);
    for p in series {
        out.push_str(&series_csv_row(p));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imu(samples: u64, lost: u64, out_of_order: u64) -> ImuStats {
        ImuStats {
            rate_hz: 1000,
            form: "increments".into(),
            samples,
            lost,
            out_of_order,
        }
    }

    fn counts<'a>(imu: &'a ImuStats, stream: &'a StreamStats) -> RunCounts<'a> {
        RunCounts {
            imu,
            stream,
            imu_cut_short: None,
            interrupted: false,
            silence_timeout_s: 2.0,
            finite: true,
            solution_problem: None,
            model_fit_problem: None,
        }
    }

    /// The reason for one case; "ok" must come with `ok: true` and only then.
    fn reason(c: &RunCounts) -> String {
        let s = verdict(c);
        assert_eq!(s.ok, s.reason == "ok", "{s:?}");
        s.reason
    }

    #[test]
    fn a_complete_finite_stream_is_ok() {
        let (i, s) = (imu(1000, 0, 0), StreamStats::default());
        assert_eq!(reason(&counts(&i, &s)), "ok");
    }

    #[test]
    fn each_problem_is_named() {
        let ok = imu(1000, 0, 0);
        let s0 = StreamStats::default();
        let with = |f: fn(&mut StreamStats)| {
            let mut s = StreamStats::default();
            f(&mut s);
            s
        };
        let gone = with(|s| s.imu_gone = true);
        assert!(reason(&counts(&ok, &gone)).starts_with("imu-emu disappeared"));
        let silent = with(|s| s.imu_silent = true);
        assert!(reason(&counts(&ok, &silent)).contains("fell silent for more than 2 s"));
        let lost = imu(990, 10, 0);
        assert_eq!(reason(&counts(&lost, &s0)), "10 IMU samples lost");
        let lost_batches = with(|s| s.lost_batches = 1);
        assert_eq!(reason(&counts(&ok, &lost_batches)), "1 IMU batches lost");
        let ooo = imu(1000, 0, 3);
        assert_eq!(reason(&counts(&ooo, &s0)), "IMU batches out of order");
        let held = with(|s| s.held_batches = 2);
        assert!(reason(&counts(&ok, &held)).contains("2 IMU batches measured a plan revision"));
        let truth_lost = with(|s| s.truth_lost = 4);
        assert_eq!(
            reason(&counts(&ok, &truth_lost)),
            "4 truth messages lost (no end-of-run from table-sim)"
        );
        let mismatch = with(|s| {
            s.truth_mismatches = 1;
            s.truth_max_angle_dev_rad = 1e-3;
        });
        assert!(reason(&counts(&ok, &mismatch)).contains("disagree with the announced plan"));
        let none = imu(0, 0, 0);
        assert_eq!(reason(&counts(&none, &s0)), "no IMU sample was navigated");
        let mut c = counts(&ok, &s0);
        c.finite = false;
        assert!(reason(&c).contains("not finite"));
        let mut c = counts(&ok, &s0);
        c.interrupted = true;
        assert_eq!(reason(&c), "interrupted by a signal");
        let mut c = counts(&ok, &s0);
        c.imu_cut_short = Some("stopped");
        assert!(
            reason(&c).starts_with("imu-emu's end-of-run came before the plan's end (stopped)")
        );
        let mut c = counts(&ok, &s0);
        c.solution_problem = Some("a skipped 3 of 1000 samples".into());
        assert_eq!(reason(&c), "a skipped 3 of 1000 samples");
    }

    #[test]
    fn the_cause_comes_before_its_consequences() {
        // A vanished IMU leaves samples lost and truth missing: the report names the IMU.
        let lost = imu(500, 500, 0);
        let mut s = StreamStats {
            imu_gone: true,
            truth_lost: 10,
            ..Default::default()
        };
        assert!(reason(&counts(&lost, &s)).starts_with("imu-emu disappeared"));
        // Its end-of-run came after all: the loss itself is named.
        s.imu_end_of_run = true;
        assert_eq!(reason(&counts(&lost, &s)), "500 IMU samples lost");
        // A non-finite result of a lossy stream: the loss first.
        let clean = StreamStats::default();
        let mut c = counts(&lost, &clean);
        c.finite = false;
        assert_eq!(reason(&c), "500 IMU samples lost");
    }

    #[test]
    fn a_report_round_trips_through_json() {
        let r = Report {
            schema: REPORT_SCHEMA.into(),
            scenario: "s.toml".into(),
            run_id: "r".into(),
            algorithm: "a".into(),
            status: Status {
                ok: true,
                reason: "ok".into(),
            },
            imu: imu(10, 0, 0),
            vertical_channel: "held".into(),
            delays_compensated: false,
            final_errors: FinalErrors {
                t_s: 0.01,
                vel_err_enu_mps: [0.1, -1e-300, 3.0e-17],
                pos_err_enu_m: [0.0; 3],
                att_err_enu_rad: [1e-9, 2e-9, 0.1 + 0.2],
                heading_err_rad: 0.1 + 0.2,
            },
            heading_drift_deg_h: None,
            segments: vec![],
            predicted: Predicted {
                closed_form: ClosedForm { segments: vec![] },
                linear_model: None,
                estimated_delays: None,
                model_fit: None,
            },
            stream: StreamStats::default(),
            solution: None,
            encoder_truth: None,
        };
        let text = serde_json::to_string_pretty(&r).unwrap();
        let back: Report = serde_json::from_str(&text).unwrap();
        // Bit for bit (float_roundtrip), not approximately.
        assert_eq!(back, r);
        assert!(!text.contains("\"solution\""));
    }
}
