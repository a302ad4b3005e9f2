//! A navigation run: IMU samples in, the nonlinear solution, its errors against the
//! truth, the linear model beside it, and the report out. Streaming (one sample at a
//! time, as the service receives them) or in-process from the IMU emulator.

use crate::compensation::TriadCompensator;
use crate::errors::NavErrors;
use crate::estimator::EstimatorOptions;
use crate::report::{Identity, ImuStats, Report, SeriesPoint, StreamStats};
use crate::strapdown::{NavState, Strapdown, StrapdownOptions, VerticalChannel};
use nalgebra::Vector3;
use sinsbench_imu::generator::{Imu, PlanUpdateError};
use sinsbench_imu::{ImuParams, ImuSample, OutputForm};
use sinsbench_motion::Plan;
use std::sync::Arc;

/// Known delays to compensate (ns, per instrument axis).
pub type KnownDelays = sins_core::delays::TriadDelays;

/// Options of a navigation run.
#[derive(Clone, Debug, PartialEq)]
pub struct NavOptions {
    pub vertical: VerticalChannel,
    pub coning: bool,
    pub sculling: bool,
    /// Compensate these delays (docs/physics.md#compensation).
    pub compensate: Option<KnownDelays>,
    /// Integrate the linear error model alongside.
    pub linear_model: bool,
    /// Window `[t0, t1]` (s) of the heading-drift fit; the whole run by default.
    pub drift_window_s: Option<(f64, f64)>,
    /// Keep a time series of the errors every this many seconds (for plots).
    pub series_every_s: Option<f64>,
    /// Fit the delays and instrument errors to the record of the errors at the end
    /// (docs/physics.md#model-fit).
    pub estimate: Option<EstimatorOptions>,
}

impl Default for NavOptions {
    fn default() -> Self {
        Self {
            vertical: VerticalChannel::Held,
            coning: true,
            sculling: true,
            compensate: None,
            linear_model: true,
            drift_window_s: None,
            series_every_s: None,
            estimate: None,
        }
    }
}

pub use crate::scorer::Scorer;

/// A navigation run fed one IMU sample at a time: our strapdown navigator, scored by
/// a [`Scorer`].
pub struct NavSession {
    imu: ImuParams,
    nav: Strapdown,
    comp: Option<(TriadCompensator, TriadCompensator)>,
    scorer: Scorer,
    expected_index: u64,
    stats: ImuStats,
}

impl NavSession {
    /// A run on `plan` for an IMU with `imu` parameters; the navigator starts from the
    /// truth at the start of the first sample's interval (increments) or at the first
    /// sample (rates).
    pub fn new(plan: Arc<Plan>, imu: ImuParams, opts: NavOptions) -> Self {
        let h = imu.interval_s();
        let comp = opts.compensate.map(|k| {
            (
                TriadCompensator::new(Vector3::from(k.gyro_s()), h),
                TriadCompensator::new(Vector3::from(k.accel_s()), h),
            )
        });
        let scorer = Scorer::new(plan, imu.clone(), opts.clone());
        let start = scorer.start_state();
        let nav = Strapdown::new(
            start,
            StrapdownOptions {
                vertical: opts.vertical,
                reference_height_m: start.height_m,
                coning: opts.coning,
                sculling: opts.sculling,
            },
        );
        let stats = ImuStats {
            rate_hz: imu.rate_hz,
            form: match imu.form {
                OutputForm::Rates => "rates",
                OutputForm::Increments | OutputForm::Both => "increments",
            }
            .to_string(),
            samples: 0,
            lost: 0,
            out_of_order: 0,
        };
        Self {
            imu,
            nav,
            comp,
            scorer,
            expected_index: 1,
            stats,
        }
    }

    /// The current navigation solution.
    pub fn state(&self) -> &NavState {
        self.nav.state()
    }

    /// The latest errors against the truth.
    pub fn errors(&self) -> &NavErrors {
        self.scorer.errors()
    }

    /// Feeds one sample; returns the index of the sample the navigator's solution now
    /// stands at when the sample moved it (or, for the first rate sample, set its start
    /// state), `None` when the sample was dropped. A sample older than the next
    /// expected one is counted as out of order and dropped; a gap is counted as lost
    /// samples (the navigator then goes on, and the missing increments show in its
    /// errors).
    pub fn push(&mut self, s: &ImuSample) -> Option<u64> {
        if s.index < self.expected_index {
            self.stats.out_of_order += 1;
            return None;
        }
        self.stats.lost += s.index - self.expected_index;
        self.expected_index = s.index + 1;
        self.stats.samples += 1;
        let h = self.imu.interval_s();
        let t = self.imu.clock().t_s(s.index);
        let stepped = match (self.imu.form, s.increments, s.rates) {
            (OutputForm::Increments | OutputForm::Both, Some(x), _) => {
                let (mut dth, mut dv) = (x.dtheta_body_rad, x.dv_body_mps);
                if let Some((cg, ca)) = &mut self.comp {
                    dth = cg.increment(dth);
                    dv = ca.increment(dv);
                }
                self.nav.step_increments(t, dth, dv, h);
                true
            }
            (OutputForm::Rates, _, Some(r)) => {
                let (mut w, mut f) = (r.omega_body_rad_s, r.f_body_mps2);
                if let Some((cg, ca)) = &mut self.comp {
                    w = cg.rate(w);
                    f = ca.rate(f);
                }
                // The first rate sample only primes the integrator: the solution
                // stays the start state, which stands at this sample (and is scored
                // there, as the evaluator scores a foreign solution for it).
                let moved = self.nav.step_rates(t, w, f, h).is_some();
                moved || s.index == self.scorer.start_index()
            }
            _ => {
                // A sample without the configured form: count it as lost.
                self.stats.lost += 1;
                false
            }
        };
        if !stepped {
            return None;
        }
        self.scorer.score(s.index, self.nav.state());
        Some(s.index)
    }

    /// Counts samples up to index `last` that never arrived (a stream that ended early)
    /// as lost.
    pub fn count_missing_through(&mut self, last: u64) {
        if last >= self.expected_index {
            self.stats.lost += last + 1 - self.expected_index;
            self.expected_index = last + 1;
        }
    }

    /// Index of the last sample received.
    pub fn last_index(&self) -> u64 {
        self.expected_index - 1
    }

    /// The plan.
    pub fn plan(&self) -> &Arc<Plan> {
        self.scorer.plan()
    }

    /// Goes on with `plan`, a later revision of the current one (see
    /// [`Scorer::extend_plan`]).
    pub fn extend_plan(&mut self, plan: Arc<Plan>) -> Result<(), PlanUpdateError> {
        self.scorer.extend_plan(plan)
    }

    /// The report so far (normally called once the stream has ended; see
    /// [`Scorer::report`]).
    pub fn report(&self, id: &Identity) -> Report {
        self.scorer.report(self.stats.clone(), id)
    }

    /// The error time series so far.
    pub fn series(&self) -> &[SeriesPoint] {
        self.scorer.series()
    }

    /// Takes the series points produced since the last call ([`Scorer::take_series`]).
    pub fn take_series(&mut self) -> Vec<SeriesPoint> {
        self.scorer.take_series()
    }
}

/// Runs `plan` through the IMU emulator and the navigator in-process, until `tail_s`
/// seconds after the plan's end, and concludes the report: a complete stream (every
/// sample, in order) whose results are finite is "ok". Returns the report and the
/// error time series. The IMU runs on a thread of its own, a few chunks of samples
/// ahead of the navigator (two cores: the slower of the two sets the pace); the
/// samples and the results are those of one thread doing both.
pub fn run_in_process(
    plan: Arc<Plan>,
    imu: ImuParams,
    opts: NavOptions,
    tail_s: f64,
    id: &Identity,
) -> (Report, Vec<SeriesPoint>) {
    const CHUNK: u64 = 4096;
    let mut imu_gen = Imu::new(plan.clone(), imu.clone());
    let mut session = NavSession::new(plan.clone(), imu, opts);
    let last = imu_gen.last_index_at(plan.duration_s() + tail_s);
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<ImuSample>>(4);
    std::thread::scope(|scope| {
        scope.spawn(move || {
            let mut left = last;
            while left > 0 {
                let n = left.min(CHUNK);
                let chunk: Vec<ImuSample> = (0..n).map(|_| imu_gen.next_sample()).collect();
                left -= n;
                if tx.send(chunk).is_err() {
                    return;
                }
            }
        });
        for chunk in rx {
            for s in &chunk {
                session.push(s);
            }
        }
    });
    let mut report = session.report(id);
    report.conclude(StreamStats::default(), &Default::default());
    (report, session.scorer.series)
}
