//! The benchmarks' workloads, shared by the criterion benches (`benches/`) and
//! `perf-report`: each prepares its start state once and times only the work of one run
//! ([`Work::run_timed`]), so both report the same thing per item.
use nalgebra::{UnitQuaternion, Vector3};
use sinsbench_imu::generator::Imu;
use sinsbench_imu::{ImuConfig, ImuParams};
use sinsbench_motion::{BenchConfig, Plan};
use sinsbench_nav::errors::{initial_state, true_point};
use sinsbench_nav::estimator::{self, EstimatorOptions, WhiteNoise};
use sinsbench_nav::session::Scorer;
use sinsbench_nav::{NavOptions, NavState, Strapdown, StrapdownOptions, VerticalChannel};
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One benchmark's work: `items()` units (steps, samples, IMU intervals) per run.
pub trait Work {
    /// The workload's name (criterion's function name).
    fn name(&self) -> &str;
    /// The units of work in one run.
    fn items(&self) -> u64;
    /// One run from the prepared start; the time of the work alone.
    fn run_timed(&mut self) -> Duration;
}

const SITE: &str = r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0
"#;

fn plan_of(toml: &str) -> Plan {
    BenchConfig::from_toml(toml)
        .and_then(|c| c.to_plan())
        .unwrap_or_else(|e| panic!("a benchmark's plan: {e}"))
}

fn imu_of(toml: &str) -> ImuParams {
    ImuConfig::from_toml(toml)
        .and_then(|c| c.to_params())
        .unwrap_or_else(|e| panic!("a benchmark's IMU: {e}"))
}

/// One strapdown step from increments with coning and sculling on, 1000 steps a run of a
/// coning-and-sculling input (rates and specific force rotating in the body). Every run
/// starts from the same state: a navigator carried on from run to run drifts (velocity,
/// position) into values whose arithmetic costs more, and the figure with it.
pub struct StrapdownWork {
    start: Strapdown,
    inputs: Vec<(Vector3<f64>, Vector3<f64>)>,
}

/// The step interval of [`StrapdownWork`] (1 kHz).
const STEP_S: f64 = 1e-3;

impl StrapdownWork {
    pub fn new() -> Self {
        let initial = NavState {
            t_s: 0.0,
            latitude_rad: 55.75f64.to_radians(),
            longitude_rad: 37.62f64.to_radians(),
            height_m: 150.0,
            vel_enu_mps: Vector3::zeros(),
            nav_from_body: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        };
        let opts = StrapdownOptions {
            vertical: VerticalChannel::Held,
            reference_height_m: 150.0,
            coning: true,
            sculling: true,
        };
        let inputs = (0..1000)
            .map(|k| {
                // (a phase, not a sample clock)
                let a = f64::from(k) * 0.01;
                (
                    Vector3::new(0.5 * a.cos(), 0.5 * a.sin(), 0.1) * STEP_S,
                    Vector3::new(0.3 * a.sin(), -0.2 * a.cos(), 9.81) * STEP_S,
                )
            })
            .collect();
        Self {
            start: Strapdown::new(initial, opts),
            inputs,
        }
    }
}

impl Default for StrapdownWork {
    fn default() -> Self {
        Self::new()
    }
}

impl Work for StrapdownWork {
    fn name(&self) -> &str {
        "increments_coning_sculling"
    }
    fn items(&self) -> u64 {
        self.inputs.len() as u64
    }
    fn run_timed(&mut self) -> Duration {
        let mut nav = self.start.clone();
        let mut t_s = 0.0;
        let t0 = Instant::now();
        for (dth, dv) in &self.inputs {
            t_s += STEP_S;
            black_box(nav.step_increments(t_s, *dth, *dv, STEP_S));
        }
        t0.elapsed()
    }
}

const SIX_DELAYS_2KHZ: &str = r#"
rate_hz = 2000
form = "increments"
accel_delay_ns = [1000000, 500000, -250000]
gyro_delay_ns = [1000, -2000, 3000]
"#;

const BENCH_IMU_2KHZ: &str = r#"
rate_hz = 2000
form = "increments"
accel_delay_ns = [1000000, 1000000, 1000000]
"#;

/// A roll about a horizontal North axis between two holds (2 s before, `hold_after_s`
/// after), at `rate_deg_s` with an acceleration of as many °/s², the table's limits
/// there too; `extra_table` adds lines to `[table]` (a lever arm).
fn roll_between_holds(rate_deg_s: f64, turns: u32, hold_after_s: f64, extra_table: &str) -> String {
    format!(
        r#"
[table]
{extra_table}
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = {rate_deg_s:?}
max_accel_deg_s2 = {rate_deg_s:?}
[[plan.segment]]
kind = "hold"
duration_s = 2.0
[[plan.segment]]
kind = "roll"
axis = 1
turns = {turns}
rate_deg_s = {rate_deg_s:?}
accel_deg_s2 = {rate_deg_s:?}
[[plan.segment]]
kind = "hold"
duration_s = {hold_after_s:?}
"#
    )
}

/// Rolls about a horizontal North axis at the table's limits (90 °/s, 90 °/s²), the IMU
/// off the axis by a lever arm (body frame, m).
fn lever_roll(turns: u32) -> String {
    format!(
        r#"
[table]
lever_arm_body_m = [0.02, 0.01, -0.03]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 90.0
max_accel_deg_s2 = 90.0
[[plan.segment]]
kind = "roll"
axis = 1
turns = {turns}
"#
    )
}

const PRECESSION: &str = r#"
[table]
[[table.axis]]
direction_enu = [0.0, 0.0, 1.0]
max_accel_deg_s2 = 100.0
[[table.axis]]
direction_enu = [1.0, 0.0, 0.0]
initial_angle_deg = 30.0
[[table.axis]]
direction_enu = [0.0, 0.0, 1.0]
max_accel_deg_s2 = 100.0
[[plan.segment]]
kind = "precession"
outer_rate_deg_s = 60.0
preset = "one_to_two"
cone_angle_deg = 30.0
duration_s = 60.0
"#;

/// Scoring of one solution per IMU sample (its errors against the truth, the linear
/// error model beside it with the delay forcing, the segment and drift bookkeeping),
/// 10 000 samples a run from a scorer started inside the motion.
pub struct ScoringWork {
    name: &'static str,
    start: Scorer,
    first: u64,
    states: Vec<NavState>,
}

impl ScoringWork {
    /// The three workloads: the 1 h bench scenario's roll (one accelerometer delay
    /// group), a 1-axis roll with a lever arm and six different delays, and a 3-axis
    /// 1:2 precession with six different delays, all at 2 kHz.
    pub fn all() -> Vec<Self> {
        [
            (
                "bench_roll_2khz",
                roll_between_holds(30.0, 1, 2.0, ""),
                BENCH_IMU_2KHZ,
                3_000,
            ),
            (
                "roll_lever_six_delays_2khz",
                lever_roll(10),
                SIX_DELAYS_2KHZ,
                5_000,
            ),
            (
                "precession_six_delays_2khz",
                PRECESSION.to_string(),
                SIX_DELAYS_2KHZ,
                5_000,
            ),
        ]
        .into_iter()
        .map(|(name, table, imu, skip)| {
            let plan = Arc::new(plan_of(&format!("{SITE}{table}")));
            let params = imu_of(imu);
            let opts = NavOptions {
                series_every_s: Some(1.0),
                ..NavOptions::default()
            };
            let clock = params.clock();
            // Solutions: the truth itself (the cost of scoring does not depend on the
            // values).
            let solution = |k: u64| initial_state(&true_point(&plan, clock.t_s(k)));
            let mut start = Scorer::new(plan.clone(), params, opts);
            // Start inside the motion (past the ramps).
            for k in 1..=skip {
                start.score(k, &solution(k));
            }
            let states = (skip + 1..=skip + 10_000).map(solution).collect();
            Self {
                name,
                start,
                first: skip + 1,
                states,
            }
        })
        .collect()
    }
}

impl Work for ScoringWork {
    fn name(&self) -> &str {
        self.name
    }
    fn items(&self) -> u64 {
        self.states.len() as u64
    }
    fn run_timed(&mut self) -> Duration {
        let mut scorer = self.start.clone();
        let t0 = Instant::now();
        for (k, s) in (self.first..).zip(&self.states) {
            scorer.score(k, s);
        }
        black_box(scorer.errors().vel_err_enu_mps);
        // (The clone is dropped after this, outside the time.)
        t0.elapsed()
    }
}

const EVERY_ERROR_1KHZ: &str = r#"
rate_hz = 1000
form = "increments"
accel_delay_ns = [1000000, 500000, -250000]
gyro_delay_ns = [1000, -2000, 3000]
seed = 7
[gyro_errors]
bias_deg_h = [0.01, -0.02, 0.005]
scale_factor_ppm = [10.0, -20.0, 5.0]
misalignment_urad = [[0.0, 5.0, -3.0], [2.0, 0.0, 4.0], [-1.0, 6.0, 0.0]]
arw_deg_sqrt_h = [0.002, 0.002, 0.002]
bias_rw_deg_h_sqrt_h = [0.001, 0.001, 0.001]
quantum_rad = [1e-7, 1e-7, 1e-7]
[accel_errors]
bias_mps2 = [1e-3, -1e-3, 5e-4]
scale_factor_ppm = [50.0, 20.0, -30.0]
misalignment_urad = [[0.0, 10.0, 0.0], [0.0, 0.0, -10.0], [10.0, 0.0, 0.0]]
vrw_mps_sqrt_h = [0.01, 0.01, 0.01]
bias_rw_mps2_sqrt_h = [1e-4, 1e-4, 1e-4]
quantum_mps = [1e-5, 1e-5, 1e-5]
"#;

/// IMU generation at 1 kHz with six different delays and every instrument error on,
/// 10 000 samples a run from a generator started inside the motion.
pub struct ImuWork {
    name: &'static str,
    start: Imu,
}

impl ImuWork {
    /// A 1-axis roll with a lever arm, and a 3-axis 1:2 precession (600 s).
    pub fn all() -> Vec<Self> {
        let params = imu_of(EVERY_ERROR_1KHZ);
        let long_precession = PRECESSION.replace("duration_s = 60.0", "duration_s = 600.0");
        [
            ("roll_1axis_1khz", lever_roll(100)),
            ("precession_3axis_1khz", long_precession),
        ]
        .into_iter()
        .map(|(name, table)| {
            let plan = Arc::new(plan_of(&format!("{SITE}{table}")));
            let mut start = Imu::new(plan, params.clone());
            for _ in 0..5_000 {
                start.next_sample();
            }
            Self { name, start }
        })
        .collect()
    }
}

impl Work for ImuWork {
    fn name(&self) -> &str {
        self.name
    }
    fn items(&self) -> u64 {
        10_000
    }
    fn run_timed(&mut self) -> Duration {
        let mut imu = self.start.clone();
        let t0 = Instant::now();
        for _ in 0..self.items() {
            black_box(imu.next_sample());
        }
        t0.elapsed()
    }
}

const FIT_IMU: &str = r#"
rate_hz = 1000
form = "increments"
accel_delay_ns = [640000, -180000, 1250000]
gyro_delay_ns = [-90000, 270000, 40000]
"#;

/// One pass of the model fit (the predicted covariance of a record) over a two-turn
/// roll at 1 kHz with white noise: per IMU interval of the record. Linearised at zero
/// delays (a fit's first pass, a design's prediction) or at the IMU's six delays (every
/// later pass of a fit).
pub struct FitWork {
    name: &'static str,
    plan: Plan,
    params: ImuParams,
    last: u64,
    opts: EstimatorOptions,
    /// Gyros 1–3, then accelerometers 1–3 (s).
    at_delays_s: [f64; 6],
}

impl FitWork {
    /// Without a lever arm (the analytic derivative) and with one (central
    /// differences).
    pub fn all() -> Vec<Self> {
        let params = imu_of(FIT_IMU);
        let opts = EstimatorOptions {
            noise: Some(WhiteNoise {
                gyro_rad_sqrt_s: Vector3::repeat(0.002_f64.to_radians() / 60.0),
                accel_mps_sqrt_s: Vector3::repeat(0.003 / 60.0),
            }),
            ..EstimatorOptions::default()
        };
        let delays_s = {
            let (g, a) = (params.delays.gyro_s(), params.delays.accel_s());
            std::array::from_fn(|k| if k < 3 { g[k] } else { a[k - 3] })
        };
        [
            ("predict_roll_analytic_derivative", "", [0.0; 6]),
            (
                "predict_roll_lever_arm_central_difference",
                "lever_arm_body_m = [0.02, 0.01, -0.03]",
                [0.0; 6],
            ),
            ("pass_roll_at_six_delays", "", delays_s),
        ]
        .into_iter()
        .map(|(name, lever, at_delays_s)| {
            let plan = plan_of(&format!(
                "{SITE}{}",
                roll_between_holds(60.0, 2, 4.0, lever)
            ));
            let last = params.clock().last_index_at(plan.duration_s());
            Self {
                name,
                plan,
                params: params.clone(),
                last,
                opts,
                at_delays_s,
            }
        })
        .collect()
    }
}

impl Work for FitWork {
    fn name(&self) -> &str {
        self.name
    }
    fn items(&self) -> u64 {
        self.last
    }
    fn run_timed(&mut self) -> Duration {
        let t0 = Instant::now();
        let e = estimator::predict_at_delays(
            &self.plan,
            &self.params,
            1,
            self.last,
            &self.opts,
            self.at_delays_s,
        )
        .unwrap_or_else(|e| panic!("{}: {e}", self.name));
        black_box(e.rank);
        t0.elapsed()
    }
}
