//! Model-based estimation of the sensor delays and instrument errors, with their
//! covariance and the observability of the plan (docs/physics.md#model-fit).
//!
//! The record is the measured error state (position, velocity, attitude against the
//! truth) at epochs every `epoch_s`. Over each epoch the linear error model
//! (docs/physics.md#linear-model), started from the measured state, predicts the next
//! one from the sensor errors that the parameters cause; the parameters are fitted to
//! the one-epoch residuals by Gauss–Newton, weighted by the covariance of the state
//! the IMU's white noise builds over an epoch. The residuals of successive epochs are
//! independent (the noise increments are), so the inverse of the information matrix
//! is the estimate's covariance. Delays enter the sensor errors nonlinearly,
//! `s(t - tau) - s(t)`, evaluated exactly from the truth at the current estimate: the
//! fit converges to the delays themselves, not to a linearisation.

use crate::linear_model::{Forcing, LinearErrorModel};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SMatrix, SVector, Vector3};
use sins_core::clock::SampleClock;
use sins_core::rotation::rotation_vector;
use sins_core::units::rad_s_to_deg_h;
use sinsbench_imu::ImuParams;
use sinsbench_motion::Plan;
use sinsbench_motion::truth::{Kinematics, Sensed};

/// States of the linear model `[dr_E, dr_N, dv_E, dv_N, psi_E, psi_N, psi_U]`.
pub const N_STATE: usize = 7;
/// Inputs of the linear model: `df_E, df_N, nu_E, nu_N, nu_U`.
const N_INPUT: usize = 5;
type Mat7 = SMatrix<f64, N_STATE, N_STATE>;
type Mat75 = SMatrix<f64, N_STATE, N_INPUT>;
/// One error state.
pub type ErrorState = SVector<f64, N_STATE>;

/// The most epochs a record keeps (64 MiB); a longer run needs a longer epoch.
pub const MAX_EPOCHS: usize = 1_000_000;
/// Epoch lengths accepted (s).
pub const EPOCH_RANGE_S: (f64, f64) = (1e-3, 60.0);
/// The most Gauss–Newton iterations accepted.
pub const MAX_ITERATIONS: u32 = 50;

/// Step of the numerical time derivative of the sensed values in the Jacobian (s).
/// Only the Jacobian uses it: the fitted point is where the exact residual is
/// orthogonal to it, so it sets the convergence rate, not the result.
const DERIVATIVE_STEP_S: f64 = 1e-6;

/// Standard deviations added to the noise covariance of an epoch: what the linear
/// model leaves out (second-order terms, the strapdown's own floor, rounding). They
/// only weigh the components in a run without noise.
const FLOOR_SIGMA: [f64; N_STATE] = [1e-8, 1e-8, 1e-9, 1e-9, 1e-10, 1e-10, 1e-10];

/// 1σ of the zero-mean prior on every delay (s). It keeps a delay the record barely
/// sees (a vertical gyro under rocking about a horizontal axis) from wandering; a delay
/// the record sees to 2 µs moves by `tau (2 µs / 10 ms)^2`, below 1e-4 ns.
pub const DELAY_PRIOR_S: f64 = 0.01;

/// 1σ of the broad prior each other kind of parameter is judged against (SI): a
/// parameter or combination is observed where the record, not this prior, sets it
/// (docs/physics.md#model-fit). Far beyond any instrument of the field: 1 m/s² (0.1 g)
/// of accelerometer bias, 0.01 rad/s (2 000 deg/h) of gyro bias, 10 % of scale factor,
/// 0.1 rad of misalignment, mount or axis zero.
pub const ACCEL_BIAS_PRIOR_MPS2: f64 = 1.0;
pub const GYRO_BIAS_PRIOR_RAD_S: f64 = 0.01;
pub const SCALE_FACTOR_PRIOR: f64 = 0.1;
pub const ANGLE_PRIOR_RAD: f64 = 0.1;

/// A parameter or combination is reported (observable) when the record's information
/// on it is at least this many times its prior's: its variance at most a quarter of its
/// prior variance (its 1σ halved by the record).
pub const OBSERVED_GAIN: f64 = 3.0;

/// Relative eigenvalue (of the normalised information matrix) below which a
/// direction of the parameters counts as unobservable. A true null direction comes out
/// at rounding, ~1e-16 of the largest; the weakest real one met (a cross-roll gyro's
/// delay seen through the Earth rate) near 1e-8.
const RANK_THRESHOLD: f64 = 1e-10;

/// What the fit estimates, and how.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorOptions {
    /// The six delays (gyro and accelerometer, per axis).
    pub delays: bool,
    /// The six constant biases.
    pub biases: bool,
    /// The six scale factors.
    pub scale_factors: bool,
    /// The instruments' misalignments: the off-diagonal terms of each triad's sensor
    /// matrix, `m_ij` (row `i` the measuring axis, column `j` the sensed body axis, as
    /// the `[imu]` section gives them). Twelve when the mount is known; with the
    /// alignment fitted the accelerometers define the body axes (axis 1 along
    /// accelerometer 1, axis 2 in the plane of accelerometers 1 and 2), so the
    /// accelerometers keep only `m_a21, m_a31, m_a32` and the gyros all six
    /// (docs/physics.md#misalignment).
    pub misalignments: bool,
    /// The IMU's alignment against the truth: its mount on the inner gimbal (three
    /// small rotations about the instrument axes) and the zero of every gimbal axis but
    /// the innermost (whose zero is a mount rotation). A real bench knows neither
    /// exactly, and each shows in the record like a delay (docs/physics.md#alignment).
    pub alignment: bool,
    /// Length of an epoch (s).
    pub epoch_s: f64,
    /// At most this many Gauss–Newton iterations.
    pub max_iterations: u32,
    /// The IMU's white-noise densities for the weights and the covariance; `None`:
    /// those of the IMU parameters the fit is given (none over the wire: the scenario
    /// fills them in from its `[imu]` section).
    pub noise: Option<WhiteNoise>,
}

/// White-noise densities per instrument axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WhiteNoise {
    /// Angle random walk (rad/√s).
    pub gyro_rad_sqrt_s: Vector3<f64>,
    /// Velocity random walk (m/s/√s).
    pub accel_mps_sqrt_s: Vector3<f64>,
}

impl WhiteNoise {
    /// The white-noise densities of an IMU's error model.
    pub fn of(errors: &sinsbench_imu::errors::ErrorModel) -> Self {
        Self {
            gyro_rad_sqrt_s: errors.gyro.white_density,
            accel_mps_sqrt_s: errors.accel.white_density,
        }
    }
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        Self {
            delays: true,
            biases: true,
            scale_factors: false,
            misalignments: false,
            alignment: false,
            epoch_s: 0.1,
            max_iterations: 8,
            noise: None,
        }
    }
}

/// The instrument triad of a parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Triad {
    Gyro,
    Accel,
}

/// What a parameter is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    Delay,
    Bias,
    ScaleFactor,
    /// The misalignment `m_ij` of measuring axis `axis` (`i`) towards the sensed body
    /// axis held here (`j != i`), dimensionless (rad).
    Misalignment(usize),
    /// A small rotation of the IMU's mount about instrument axis `axis` (rad): the
    /// truth's attitude turned by it about the body axis.
    Mount,
    /// An error in the zero of gimbal axis `axis`, outer first (rad): the truth's
    /// attitude turned by it about that axis.
    AxisZero,
}

/// One estimated parameter: a delay, bias or scale factor of one instrument axis, or
/// an alignment angle (whose `triad` means nothing: always `Gyro`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Param {
    pub kind: ParamKind,
    pub triad: Triad,
    /// Instrument axis, 0-based.
    pub axis: usize,
}

impl Param {
    /// The 1σ of the prior it is judged against (SI; a delay's also enters the fit).
    pub fn prior_sigma(&self) -> f64 {
        match (self.kind, self.triad) {
            (ParamKind::Delay, _) => DELAY_PRIOR_S,
            (ParamKind::Bias, Triad::Accel) => ACCEL_BIAS_PRIOR_MPS2,
            (ParamKind::Bias, Triad::Gyro) => GYRO_BIAS_PRIOR_RAD_S,
            (ParamKind::ScaleFactor, _) => SCALE_FACTOR_PRIOR,
            (ParamKind::Misalignment(_) | ParamKind::Mount | ParamKind::AxisZero, _) => {
                ANGLE_PRIOR_RAD
            }
        }
    }

    /// The name in reports: `tau_a1`, `b_g2`, `k_a3`...
    pub fn name(&self) -> String {
        let k = match self.kind {
            ParamKind::Delay => "tau",
            ParamKind::Bias => "b",
            ParamKind::ScaleFactor => "k",
            ParamKind::Misalignment(j) => {
                let t = match self.triad {
                    Triad::Gyro => "g",
                    Triad::Accel => "a",
                };
                return format!("m_{t}{}{}", self.axis + 1, j + 1);
            }
            ParamKind::Mount => return format!("mount_{}", self.axis + 1),
            ParamKind::AxisZero => return format!("zero_axis{}", self.axis + 1),
        };
        let t = match self.triad {
            Triad::Gyro => "g",
            Triad::Accel => "a",
        };
        format!("{k}_{t}{}", self.axis + 1)
    }

    /// The unit of [`Param::in_unit`].
    pub fn unit(&self) -> &'static str {
        match (self.kind, self.triad) {
            (ParamKind::Delay, _) => "ns",
            (ParamKind::Bias, Triad::Gyro) => "deg/h",
            (ParamKind::Bias, Triad::Accel) => "m/s2",
            (ParamKind::ScaleFactor, _) => "ppm",
            (ParamKind::Misalignment(_) | ParamKind::Mount | ParamKind::AxisZero, _) => "urad",
        }
    }

    /// A value of this parameter (SI: s, rad/s, m/s², 1) in its report unit.
    pub fn in_unit(&self, si: f64) -> f64 {
        match (self.kind, self.triad) {
            (ParamKind::Delay, _) => si * 1e9,
            (ParamKind::Bias, Triad::Gyro) => rad_s_to_deg_h(si),
            (ParamKind::Bias, Triad::Accel) => si,
            (ParamKind::ScaleFactor, _) => si * 1e6,
            (ParamKind::Misalignment(_) | ParamKind::Mount | ParamKind::AxisZero, _) => si * 1e6,
        }
    }

    /// The channel: gyro axes 0..3, accelerometer axes 3..6.
    fn channel(&self) -> usize {
        match self.triad {
            Triad::Gyro => self.axis,
            Triad::Accel => 3 + self.axis,
        }
    }

    /// The parameters `opts` asks for, in report order, on a table of `table_axes`
    /// gimbal axes.
    pub fn list(opts: &EstimatorOptions, table_axes: usize) -> Vec<Param> {
        let mut out = Vec::new();
        for (on, kind) in [
            (opts.delays, ParamKind::Delay),
            (opts.biases, ParamKind::Bias),
            (opts.scale_factors, ParamKind::ScaleFactor),
        ] {
            if on {
                for triad in [Triad::Accel, Triad::Gyro] {
                    for axis in 0..3 {
                        out.push(Param { kind, triad, axis });
                    }
                }
            }
        }
        if opts.misalignments {
            for triad in [Triad::Accel, Triad::Gyro] {
                for axis in 0..3 {
                    for sensed in 0..3 {
                        // With the alignment fitted, the accelerometers define the
                        // body axes: their upper terms are the mount's.
                        let reference = opts.alignment && triad == Triad::Accel && sensed > axis;
                        if sensed != axis && !reference {
                            out.push(Param {
                                kind: ParamKind::Misalignment(sensed),
                                triad,
                                axis,
                            });
                        }
                    }
                }
            }
        }
        if opts.alignment {
            let triad = Triad::Gyro;
            for axis in 0..3 {
                out.push(Param {
                    kind: ParamKind::Mount,
                    triad,
                    axis,
                });
            }
            for axis in 0..table_axes.saturating_sub(1).min(MAX_ZEROS) {
                out.push(Param {
                    kind: ParamKind::AxisZero,
                    triad,
                    axis,
                });
            }
        }
        out
    }
}

/// Gimbal zeros fitted at most (a 3-axis table's outer and middle axes).
const MAX_ZEROS: usize = 2;

/// The measured error states at the epochs, kept while the run goes on.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorRecord {
    every: u64,
    next: u64,
    points: Vec<(u64, ErrorState)>,
    overflow: bool,
}

impl ErrorRecord {
    /// A record of the state every `every` samples from sample `start_index` (the
    /// start state, whose errors are zero).
    pub fn new(start_index: u64, every: u64) -> Self {
        Self {
            every: every.max(1),
            next: start_index.saturating_add(every.max(1)),
            points: vec![(start_index, ErrorState::zeros())],
            overflow: false,
        }
    }

    /// Offers the errors of sample `index` (indices increase): kept when an epoch is
    /// due. A missing sample moves the epoch to the next one scored.
    pub fn offer(&mut self, index: u64, state: impl FnOnce() -> [f64; N_STATE]) {
        if index < self.next || self.overflow {
            return;
        }
        if self.points.len() >= MAX_EPOCHS {
            self.overflow = true;
            return;
        }
        self.points.push((index, ErrorState::from(state())));
        self.next = index.saturating_add(self.every);
    }

    /// The epochs kept: sample index and error state.
    pub fn points(&self) -> &[(u64, ErrorState)] {
        &self.points
    }

    /// Whether the run was longer than [`MAX_EPOCHS`] epochs (the rest was not kept).
    pub fn overflowed(&self) -> bool {
        self.overflow
    }
}

/// Why a fit could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EstimateError {
    #[error("the record has {0} epochs: the fit needs at least 2")]
    TooFewEpochs(usize),
    #[error("the run is longer than {MAX_EPOCHS} epochs: raise [nav.estimate] epoch_s")]
    Overflow,
    #[error("no parameter to estimate")]
    NoParameters,
    #[error("the fit's information matrix is not finite (iteration {0})")]
    NotFinite(u32),
}

/// The estimate of one parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamEstimate {
    pub param: Param,
    /// SI value; `None` when the plan does not observe it.
    pub value: Option<f64>,
    /// 1σ from the noise model (SI).
    pub sigma: Option<f64>,
}

/// A difference of two delays of the same triad, with its 1σ (their correlation
/// included): observed even where neither delay is alone.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayDifference {
    pub first: Param,
    pub second: Param,
    /// `first - second` (s) and its 1σ.
    pub value_s: f64,
    pub sigma_s: f64,
}

/// The result of a fit.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    pub params: Vec<ParamEstimate>,
    pub delay_differences: Vec<DelayDifference>,
    /// Combinations of the parameters (SI coefficients, a basis) the plan does not
    /// observe.
    pub unobservable: Vec<Vec<(Param, f64)>>,
    /// Rank of the information matrix, and its condition number (normalised to unit
    /// diagonal) over the observed directions.
    pub rank: usize,
    pub condition_number: f64,
    pub epochs: usize,
    pub epoch_s: f64,
    pub iterations: u32,
    pub converged: bool,
    /// Weighted residual sum of squares per degree of freedom: about 1 when the noise
    /// model describes the IMU (the degrees of freedom the noise weighs), at most 1
    /// without noise (where the floors weigh).
    pub chi2_per_dof: f64,
    /// The covariance of the observed parameters (SI), `params` order.
    pub covariance: DMatrix<f64>,
    /// Whether the fit describes its record ([`Consistency`]).
    pub consistency: Consistency,
}

/// The consistency gate of a fit (docs/physics.md#model-fit): the iteration stopped
/// on its criterion, the weighted residual lies in the band its degrees of freedom
/// allow, and, with noise, the residuals are white.
#[derive(Clone, Debug, PartialEq)]
pub struct Consistency {
    pub consistent: bool,
    /// Why not, with the figures; or the figures that passed.
    pub reason: String,
    /// The band `chi2_per_dof` had to lie in.
    pub chi2_band: (f64, f64),
    /// With noise: the lag-1 correlation of the normalised residuals between
    /// consecutive epochs, and the bound it had to stay within.
    pub lag1_correlation: Option<(f64, f64)>,
}

/// Half-width of the gate's bands in standard deviations of their statistic: with a
/// few thousand epochs, a consistent fit falls outside one in 1.7 million times (a
/// normal tail beyond 5σ, both sides).
pub const GATE_SIGMAS: f64 = 5.0;

/// The weighted noise is "present" when it weighs at least this share of the states
/// per epoch (`sum tr(W P) / epochs`): below it the floors set the weights.
const NOISY_SHARE: f64 = 0.5;

impl Consistency {
    /// The gate over a fit's figures: `chi2` the weighted residual, `chi2_noise` what
    /// the white noise alone gives (`sum tr(W P)`), `states` the residuals in all
    /// (7 a epoch), `rank` the parameters fitted, `lag1` and `zz` the normalised
    /// residuals' lag-1 and zero-lag sums over `pairs` consecutive pairs.
    #[allow(clippy::too_many_arguments)]
    fn judge(
        converged: bool,
        iterations: u32,
        chi2: f64,
        chi2_noise: f64,
        states: usize,
        epochs: usize,
        rank: usize,
        (lag1, zz, pairs): (f64, f64, usize),
    ) -> (f64, Self) {
        let noisy = chi2_noise >= NOISY_SHARE * epochs as f64;
        // The degrees of freedom: with noise those it weighs (a state weighed by its
        // floor alone adds nothing to the expectation), each fitted parameter taking
        // one; without, every state's.
        let dof = if noisy { chi2_noise } else { states as f64 } - rank as f64;
        let dof = dof.max(1.0);
        let chi2_per_dof = chi2 / dof;
        // With noise: chi² of `dof` degrees of freedom has mean `dof` and variance
        // `2 dof`, so per degree of freedom 1 ± sqrt(2 / dof); above it, the states the
        // floors weigh may add up to one each (`states - chi2_noise`: the floors bound
        // what the model leaves out). Without noise that is the whole band: a residual
        // above the floors is a record the model does not describe.
        let chi2_band = if noisy {
            let w = GATE_SIGMAS * (2.0 / dof).sqrt();
            let floors = (states as f64 - chi2_noise).max(0.0) / dof;
            ((1.0 - w).max(0.0), 1.0 + floors + w)
        } else {
            (0.0, 1.0)
        };
        // White residuals: consecutive epochs share no noise (each starts from the
        // measured state), so the lag-1 correlation of the normalised residuals is 0
        // with a standard deviation of at most `1 / sqrt(pairs)` (the seven states of
        // an epoch correlated or not).
        let lag1_correlation = (noisy && pairs > 0 && zz > 0.0).then(|| {
            let bound = GATE_SIGMAS / (pairs as f64).sqrt();
            (lag1 / zz, bound)
        });
        let figures = format!(
            "chi²/dof {chi2_per_dof:.4} over {dof:.0} degrees of freedom (band {:.4}..{:.4}{})",
            chi2_band.0,
            chi2_band.1,
            if noisy {
                ", the noise's"
            } else {
                ", no noise: the floors'"
            }
        );
        let reason = if !chi2_per_dof.is_finite() {
            Some(format!(
                "the weighted residual is not finite ({chi2_per_dof})"
            ))
        } else if !converged {
            Some(format!(
                "the iteration did not converge in {iterations} iterations; {figures}"
            ))
        } else if chi2_per_dof < chi2_band.0 || chi2_per_dof > chi2_band.1 {
            Some(format!(
                "{figures}: the record is not what the model and its noise densities describe"
            ))
        } else if let Some((rho, bound)) = lag1_correlation.filter(|(r, b)| r.abs() > *b) {
            Some(format!(
                "the residuals are not white: lag-1 correlation {rho:.4} beyond ±{bound:.4} ({figures})"
            ))
        } else {
            None
        };
        let consistent = reason.is_none();
        let reason = reason.unwrap_or_else(|| match lag1_correlation {
            Some((rho, bound)) => {
                format!("{figures}; lag-1 correlation {rho:.4} within ±{bound:.4}")
            }
            None => figures,
        });
        (
            chi2_per_dof,
            Self {
                consistent,
                reason,
                chi2_band,
                lag1_correlation,
            },
        )
    }
}

mod model;
use model::{Lti, Model, Theta, pass};

/// What a run of `plan` would tell, before it is run (docs/physics.md#experiment-design):
/// the fit of a record without errors from sample `start_index` through `last_index`.
/// Its residuals are zero, so the estimate stays at zero after one pass, and its
/// covariance is the inverse of the plan's information (with the delays' prior) for an
/// IMU of `imu`'s rate and the noise densities of `opts` (or of `imu`): the predicted
/// 1σ of every parameter, the rank, the condition number and what the plan cannot see.
/// Its [`Consistency`] says nothing (there is no record to be consistent with).
pub fn predict(
    plan: &Plan,
    imu: &ImuParams,
    start_index: u64,
    last_index: u64,
    opts: &EstimatorOptions,
) -> Result<Estimate, EstimateError> {
    predict_at_delays(plan, imu, start_index, last_index, opts, [0.0; 6])
}

/// [`predict`] with the model linearised at the delays `delay_s` (s; gyros 1–3, then
/// accelerometers 1–3) instead of at zero: the covariance of a run whose delays are
/// near these, and the cost of one pass of a fit once its delays are found.
pub fn predict_at_delays(
    plan: &Plan,
    imu: &ImuParams,
    start_index: u64,
    last_index: u64,
    opts: &EstimatorOptions,
    delay_s: [f64; 6],
) -> Result<Estimate, EstimateError> {
    let every = (opts.epoch_s / imu.interval_s()).round().max(1.0) as u64;
    let mut record = ErrorRecord::new(start_index, every);
    let mut k = start_index;
    while k < last_index && !record.overflowed() {
        k = k.saturating_add(every).min(last_index);
        record.offer(k, || [0.0; N_STATE]);
    }
    let once = EstimatorOptions {
        max_iterations: 1,
        ..*opts
    };
    let start = Theta {
        delay_s,
        ..Theta::default()
    };
    fit_from(plan, imu, &record, &once, start)
}

/// Fits the parameters `opts` asks for to `record`, a run of an IMU with `imu`'s rate
/// and noise densities on `plan`.
pub fn fit(
    plan: &Plan,
    imu: &ImuParams,
    record: &ErrorRecord,
    opts: &EstimatorOptions,
) -> Result<Estimate, EstimateError> {
    fit_from(plan, imu, record, opts, Theta::default())
}

/// [`fit`] from the parameters `start` instead of zero.
fn fit_from(
    plan: &Plan,
    imu: &ImuParams,
    record: &ErrorRecord,
    opts: &EstimatorOptions,
    start: Theta,
) -> Result<Estimate, EstimateError> {
    if record.overflowed() {
        return Err(EstimateError::Overflow);
    }
    let points = record.points();
    if points.len() < 2 {
        return Err(EstimateError::TooFewEpochs(points.len()));
    }
    let params = Param::list(opts, plan.table.axes.len());
    let np = params.len();
    if np == 0 {
        return Err(EstimateError::NoParameters);
    }
    let h = imu.interval_s();
    let lti = Lti::new(&LinearErrorModel::new(plan), h);
    let noise = opts.noise.unwrap_or_else(|| WhiteNoise::of(&imu.errors));
    let mut model = Model {
        plan,
        imu: None,
        params: &params,
        delays: opts.delays,
        aligned: params.iter().any(Param::is_alignment),
        misaligned: params
            .iter()
            .any(|p| matches!(p.kind, ParamKind::Misalignment(_))),
    };
    let prior_var = DVector::from_fn(np, |i, _| params[i].prior_sigma().powi(2));
    let mut theta = start;
    let mut iterations = 0;
    let mut converged = false;
    let (mut cov, mut null, mut scale, mut rank, mut cond, mut chi2) = (
        DMatrix::zeros(np, np),
        Vec::new(),
        DVector::zeros(np),
        0,
        f64::INFINITY,
        0.0,
    );
    let mut residuals = (0.0, (0.0, 0.0, 0));
    while iterations < opts.max_iterations.max(1) {
        if model.aligned {
            model.imu = Some(theta.imu_plan(plan));
        }
        let normal = pass(&model, &lti, imu.clock(), &noise, points, &theta);
        iterations += 1;
        if !(normal.n.iter().all(|v| v.is_finite()) && normal.y.iter().all(|v| v.is_finite())) {
            return Err(EstimateError::NotFinite(iterations));
        }
        // What the record observes: rank, conditioning, the unobserved directions.
        let solved = solve(&normal.n, &prior_var);
        null = solved.null;
        scale = solved.scale;
        rank = solved.rank;
        cond = solved.condition;
        chi2 = normal.chi2;
        residuals = (normal.chi2_noise, (normal.lag1, normal.zz, normal.pairs));
        // The step and the covariance with the delays' prior (zero mean, 1σ
        // `DELAY_PRIOR_S`): a delay the record barely sees stays near it instead of
        // wandering where the model's nonlinearity stalls the iteration.
        let (mut n, mut y) = (normal.n.clone(), normal.y.clone());
        for (i, p) in params.iter().enumerate() {
            if p.kind == ParamKind::Delay {
                n[(i, i)] += 1.0 / (DELAY_PRIOR_S * DELAY_PRIOR_S);
                y[i] -= theta.get(p) / (DELAY_PRIOR_S * DELAY_PRIOR_S);
            }
        }
        cov = solve(&n, &prior_var).cov;
        let dx = &cov * &y;
        theta.add(&params, &dx);
        converged = params.iter().enumerate().all(|(i, p)| {
            let tol: f64 = match p.kind {
                ParamKind::Delay => 1e-12,
                ParamKind::Bias => 1e-14,
                ParamKind::ScaleFactor
                | ParamKind::Misalignment(_)
                | ParamKind::Mount
                | ParamKind::AxisZero => 1e-12,
            };
            dx[i].abs() <= tol.max(1e-3 * cov[(i, i)].max(0.0).sqrt())
        });
        if converged {
            break;
        }
    }
    // `a . theta` is observed when `a` lies in the range of the information matrix:
    // in the normalised coordinates `S a` is orthogonal to every unobserved direction.
    // And only where the record, not the prior, sets it: its 1σ at most half the
    // prior's (docs/physics.md#model-fit).
    let data_bound = |a: &DVector<f64>| -> bool {
        let prior = a
            .iter()
            .zip(prior_var.iter())
            .map(|(c, v)| c * c * v)
            .sum::<f64>();
        (a.transpose() * &cov * a)[(0, 0)].max(0.0) * (1.0 + OBSERVED_GAIN) <= prior
    };
    let estimable = |a: &DVector<f64>| -> bool {
        if !data_bound(a)
            || a.iter()
                .zip(scale.iter())
                .any(|(c, s)| *c != 0.0 && *s == 0.0)
        {
            return false;
        }
        let sa = a.component_mul(&scale);
        let norm = sa.norm();
        norm > 0.0
            && null
                .iter()
                .all(|v: &DVector<f64>| (sa.dot(v) / norm).abs() < 1e-6)
    };
    let unit = |i: usize| DVector::from_fn(np, |k, _| if k == i { 1.0 } else { 0.0 });
    let estimates: Vec<ParamEstimate> = params
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let ok = estimable(&unit(i));
            ParamEstimate {
                param: *p,
                value: ok.then(|| theta.get(p)),
                sigma: ok.then(|| cov[(i, i)].max(0.0).sqrt()),
            }
        })
        .collect();
    let mut delay_differences = Vec::new();
    for i in 0..np {
        for j in i + 1..np {
            let (pi, pj) = (params[i], params[j]);
            if pi.kind != ParamKind::Delay || pj.kind != ParamKind::Delay || pi.triad != pj.triad {
                continue;
            }
            let a = unit(i) - unit(j);
            if estimable(&a) {
                let var = (a.transpose() * &cov * &a)[(0, 0)];
                delay_differences.push(DelayDifference {
                    first: pi,
                    second: pj,
                    value_s: theta.get(&pi) - theta.get(&pj),
                    sigma_s: var.max(0.0).sqrt(),
                });
            }
        }
    }
    let unobservable = null
        .iter()
        .map(|v| {
            // In SI coordinates, theta = S theta_n (a parameter with no information
            // at all is its own direction).
            let v = DVector::from_fn(np, |i, _| {
                if scale[i] > 0.0 {
                    v[i] * scale[i]
                } else {
                    v[i]
                }
            });
            // Its largest component +1 (an eigenvector's sign is arbitrary).
            let m = v
                .iter()
                .copied()
                .fold(0.0_f64, |m, c| if c.abs() > m.abs() { c } else { m });
            params
                .iter()
                .zip(v.iter())
                .filter(|(_, c)| c.abs() > 1e-3 * m.abs())
                .map(|(p, c)| (*p, c / m))
                .collect()
        })
        .collect();
    let epochs = points.len() - 1;
    let (chi2_per_dof, consistency) = Consistency::judge(
        converged,
        iterations,
        chi2,
        residuals.0,
        N_STATE * epochs,
        epochs,
        rank,
        residuals.1,
    );
    Ok(Estimate {
        params: estimates,
        delay_differences,
        unobservable,
        rank,
        condition_number: cond,
        epochs,
        epoch_s: opts.epoch_s,
        iterations,
        converged,
        chi2_per_dof,
        covariance: cov,
        consistency,
    })
}

/// The pseudo-inverse of an information matrix over its observed directions.
struct Solved {
    cov: DMatrix<f64>,
    /// Unobserved directions (unit vectors), in the normalised coordinates
    /// `theta_n = S^-1 theta`.
    null: Vec<DVector<f64>>,
    /// `S`: the inverse square roots of the diagonal the information is normalised
    /// by (0: none).
    scale: DVector<f64>,
    rank: usize,
    condition: f64,
}

/// The pseudo-inverse of the information `n` over the directions it observes, judged
/// against the parameters' prior variances `prior_var` (docs/physics.md#model-fit).
///
/// The parameters' units span many decades, so `n` is normalised first, each
/// parameter by the larger of its information and its prior's (`1 / prior_var`): a
/// parameter the record sees normalises to unit diagonal, and one it sees only at
/// rounding stays at rounding, instead of being scaled up to look observed. A
/// direction (an eigenvector) is unobserved when its eigenvalue is below
/// [`RANK_THRESHOLD`] of the largest: the record's information on it is at rounding,
/// or below that fraction of its prior's.
fn solve(n: &DMatrix<f64>, prior_var: &DVector<f64>) -> Solved {
    let np = n.nrows();
    let scale = DVector::from_fn(np, |i, _| {
        let prior_info = if prior_var[i] > 0.0 {
            1.0 / prior_var[i]
        } else {
            0.0
        };
        let d = n[(i, i)].max(prior_info);
        if d > 0.0 { 1.0 / d.sqrt() } else { 0.0 }
    });
    let nn = DMatrix::from_fn(np, np, |i, j| scale[i] * n[(i, j)] * scale[j]);
    let eig = nalgebra::SymmetricEigen::new(nn);
    let max = eig.eigenvalues.iter().copied().fold(0.0_f64, f64::max);
    let mut inv = DMatrix::zeros(np, np);
    let mut null = Vec::new();
    let (mut rank, mut min) = (0, f64::INFINITY);
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        let v = eig.eigenvectors.column(k).into_owned();
        if max > 0.0 && l > RANK_THRESHOLD * max {
            inv += &v * v.transpose() / l;
            rank += 1;
            min = min.min(l);
        } else {
            null.push(v);
        }
    }
    let cov = DMatrix::from_fn(np, np, |i, j| scale[i] * inv[(i, j)] * scale[j]);
    Solved {
        cov,
        null,
        scale,
        rank,
        condition: if rank > 0 { max / min } else { f64::INFINITY },
    }
}

/// The method named in reports.
pub const METHOD: &str = "Gauss-Newton fit of the linear error model to one-epoch residuals, \
                          weighted by the IMU's white noise (docs/physics.md#model-fit)";

/// The report's section for a fit (or for why there is none).
pub fn model_fit_report(
    fit: &Result<Estimate, EstimateError>,
    opts: &EstimatorOptions,
) -> crate::report::ModelFit {
    use crate::report::{FittedDifference, FittedParameter, ModelFit};
    let e = match fit {
        Ok(e) => e,
        Err(err) => {
            return ModelFit {
                method: METHOD.into(),
                error: Some(err.to_string()),
                epoch_s: opts.epoch_s,
                epochs: 0,
                iterations: 0,
                converged: false,
                chi2_per_dof: 0.0,
                consistent: false,
                consistency: format!("no fit: {err}"),
                chi2_band: None,
                lag1_correlation: None,
                rank: 0,
                condition_number: None,
                parameters: Vec::new(),
                delay_differences: Vec::new(),
                unobservable: Vec::new(),
                covariance: Vec::new(),
            };
        }
    };
    ModelFit {
        method: METHOD.into(),
        error: None,
        epoch_s: e.epoch_s,
        epochs: e.epochs,
        iterations: e.iterations,
        converged: e.converged,
        chi2_per_dof: e.chi2_per_dof,
        consistent: e.consistency.consistent,
        consistency: e.consistency.reason.clone(),
        chi2_band: Some([e.consistency.chi2_band.0, e.consistency.chi2_band.1]),
        lag1_correlation: e.consistency.lag1_correlation.map(|(r, b)| [r, b]),
        rank: e.rank,
        condition_number: e.condition_number.is_finite().then_some(e.condition_number),
        parameters: e
            .params
            .iter()
            .map(|p| FittedParameter {
                name: p.param.name(),
                unit: p.param.unit().into(),
                observable: p.value.is_some(),
                value: p.value.map(|v| p.param.in_unit(v)),
                sigma: p.sigma.map(|v| p.param.in_unit(v)),
            })
            .collect(),
        delay_differences: e
            .delay_differences
            .iter()
            .map(|d| FittedDifference {
                name: format!("{} - {}", d.first.name(), d.second.name()),
                value_ns: d.value_s * 1e9,
                sigma_ns: d.sigma_s * 1e9,
            })
            .collect(),
        unobservable: e
            .unobservable
            .iter()
            .map(|terms| {
                terms
                    .iter()
                    .map(|(p, c)| format!("{c:+.3} {}", p.name()))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect(),
        covariance: e
            .params
            .iter()
            .enumerate()
            .map(|(i, pi)| {
                e.params
                    .iter()
                    .enumerate()
                    .map(|(j, pj)| {
                        (pi.value.is_some() && pj.value.is_some())
                            .then(|| pi.param.in_unit(pj.param.in_unit(e.covariance[(i, j)])))
                    })
                    .collect()
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::Identity;
    use crate::session::{NavOptions, run_in_process};
    use sinsbench_imu::ImuConfig;
    use sinsbench_motion::BenchConfig;
    use std::sync::Arc;

    /// A 2π roll about North (instrument axis 2 along it) between holds, 500 Hz.
    const ROLL: &str = r#"
        [site]
        latitude_deg = 45.0
        longitude_deg = 10.0
        height_m = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        max_rate_deg_s = 60.0
        max_accel_deg_s2 = 60.0
        [[plan.segment]]
        kind = "hold"
        duration_s = 2.0
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 30.0
        accel_deg_s2 = 30.0
        [[plan.segment]]
        kind = "hold"
        duration_s = 2.0
    "#;

    fn fit_roll(imu: &str) -> crate::report::ModelFit {
        run_roll(imu, EstimatorOptions::default())
            .predicted
            .model_fit
            .expect("asked for")
    }

    /// The run of [`ROLL`] with `imu` and the fit `est`, its verdict included.
    fn run_roll(imu: &str, est: EstimatorOptions) -> crate::report::Report {
        let plan = Arc::new(BenchConfig::from_toml(ROLL).unwrap().to_plan().unwrap());
        let imu = ImuConfig::from_toml(imu).unwrap().to_params().unwrap();
        let opts = NavOptions {
            estimate: Some(est),
            ..NavOptions::default()
        };
        run_in_process(plan, imu, opts, 0.0, &Identity::default()).0
    }

    /// docs/physics.md#model-fit: a delayed channel read from its block's interpolant
    /// is the plan's own value and rate at the delayed time within the bound
    /// `sins_core::quadrature::chebyshev` guarantees (1e-13 of the signal's amplitude
    /// on the block) plus the rounding of a 12-term series (1e-14 of it), on a 1:2
    /// precession (three axes moving, the richest content: the scorer's tests' plan)
    /// and on the roll of [`ROLL`], with six different delays, negative ones among them; the attitude at
    /// the current time likewise; and a block is used at most of the times (the bound
    /// is met with few points there).
    #[test]
    fn delayed_channels_from_a_block_are_the_plans_own_within_the_bound() {
        let theta = Theta {
            delay_s: [-120e-6, 340e-6, 55e-6, 730e-6, -260e-6, 1410e-6],
            ..Theta::default()
        };
        let precession = crate::scorer::tests::precession_with_six_delays().0;
        let roll = Arc::new(BenchConfig::from_toml(ROLL).unwrap().to_plan().unwrap());
        for (name, plan, rate_hz) in [("precession", precession, 1000.0), ("roll", roll, 500.0)] {
            let h = 1.0 / rate_hz;
            let mut blocks = model::DelayedBlocks::new(h, &theta);
            let (mut used, mut all) = (0, 0);
            let n = (plan.duration_s() * rate_hz) as usize;
            // A channel's value and rate at `td`, from the plan itself.
            let exact = |td: f64, ch: usize| -> (f64, f64) {
                let kin = plan.kinematics(td);
                let s = plan.sensed_of(&kin, true, true);
                let rate = model::sensed_rate(&plan, &kin, &s, td, true, true);
                (model::six(&s)[ch], rate[ch])
            };
            for j in 1..=2 * n {
                let t = 0.5 * h * j as f64;
                all += 1;
                let Some(block) = blocks.covering(&plan, t, true) else {
                    continue;
                };
                used += 1;
                if j % 7 != 0 {
                    continue;
                }
                // The attitude at `t` itself, from the same series (entries of a
                // rotation: amplitude 1).
                let (_, _, c) = block.now(t);
                let truth = plan.truth(t);
                assert!(
                    (c - truth.kin.nav_from_body).abs().max() <= 1.1e-13,
                    "{name}: nav_from_body at {t}: {c} against {}",
                    truth.kin.nav_from_body
                );
                let (values, rates) = block.delayed(t, &theta.delay_s);
                for ch in 0..6 {
                    let td = t - theta.delay_s[ch];
                    let (value, rate) = exact(td, ch);
                    let (v, r) = (values[ch], rates[ch]);
                    // The amplitudes on the block: the largest magnitudes over 40
                    // intervals either side of `td`, which hold the block's span (32
                    // intervals and the delays' spread of 1.7 ms), of the channel's
                    // triad (the plan turns whole vectors, so each component rounds
                    // at the scale of its triad's vector).
                    let (mut amp_v, mut amp_r) = (0.0_f64, 0.0_f64);
                    let triad = if ch < 3 { 0..3 } else { 3..6 };
                    for i in (-40..=40).step_by(4) {
                        for c in triad.clone() {
                            let (a, b) = exact(td + f64::from(i) * h, c);
                            (amp_v, amp_r) = (amp_v.max(a.abs()), amp_r.max(b.abs()));
                        }
                    }
                    // The bound is relative to the `A` of `|f^(m)| <= A w^m` (w the
                    // piece's content): for a rate, the values' amplitude times w.
                    let amp_r = amp_r.max(amp_v * plan.piece_at(td).content_rad_s);
                    assert!(
                        (v - value).abs() <= 1.1e-13 * amp_v,
                        "{name}: channel {ch} at {td}: {v} against {value} (amplitude {amp_v})"
                    );
                    assert!(
                        (r - rate).abs() <= 1.1e-13 * amp_r,
                        "{name}: channel {ch}'s rate at {td}: {r} against {rate} (amplitude {amp_r})"
                    );
                }
            }
            assert!(
                used as f64 >= 0.9 * all as f64,
                "{name}: a block at {used} of {all} times"
            );
        }
    }

    /// White noise of a navigation-grade IMU on [`ROLL`]'s delays (seeded).
    const NOISY: &str = "rate_hz = 500\naccel_delay_ns = [600000, 0, -200000]\n\
                         gyro_delay_ns = [0, 150000, 0]\n\
                         [accel_errors]\nvrw_mps_sqrt_h = [0.003, 0.003, 0.003]\n\
                         [gyro_errors]\narw_deg_sqrt_h = [0.002, 0.002, 0.002]";

    /// The noise densities of [`NOISY`] times `factor`, as a fit would be told them.
    fn noisy_densities(factor: f64) -> WhiteNoise {
        let arw = 0.002_f64.to_radians() / 60.0; // deg/sqrt(h) -> rad/sqrt(s)
        let vrw = 0.003 / 60.0; // m/s/sqrt(h) -> m/s/sqrt(s)
        WhiteNoise {
            gyro_rad_sqrt_s: Vector3::repeat(arw * factor),
            accel_mps_sqrt_s: Vector3::repeat(vrw * factor),
        }
    }

    /// docs/physics.md#model-fit, the consistency gate: the same noisy record fitted
    /// with the IMU's own noise densities passes (chi²/dof within 1 ± 5 sqrt(2/dof),
    /// the residuals white) and the run is ok; told densities half as large, the
    /// weighted residual is four times its degrees of freedom, far outside the band
    /// (±0.24 at ~900 epochs), and the run's verdict names the fit.
    #[test]
    fn a_fit_told_the_wrong_noise_density_is_not_consistent_and_the_run_not_ok() {
        for seed in [3, 4] {
            let imu = format!("seed = {seed}\n{NOISY}");
            let right = run_roll(&imu, EstimatorOptions::default());
            let f = right.predicted.model_fit.as_ref().unwrap();
            assert!(f.consistent, "seed {seed}: {}", f.consistency);
            assert!(right.status.ok, "{}", right.status.reason);
            let wrong = run_roll(
                &imu,
                EstimatorOptions {
                    noise: Some(noisy_densities(0.5)),
                    ..EstimatorOptions::default()
                },
            );
            let f = wrong.predicted.model_fit.as_ref().unwrap();
            assert!(!f.consistent && f.converged, "seed {seed}: {f:?}");
            // 4 ± 0.24: the residual is the noise's, weighed by a quarter of its variance.
            assert!((f.chi2_per_dof - 4.0).abs() < 0.3, "{}", f.chi2_per_dof);
            assert!(!wrong.status.ok);
            assert!(
                wrong
                    .status
                    .reason
                    .starts_with("the model fit is not consistent: chi²/dof"),
                "{}",
                wrong.status.reason
            );
        }
    }

    /// An error the fit does not model, no noise: accelerometer scale factors of 300
    /// ppm with the scale factors left out. The delays and biases cannot take up
    /// `k f` on a roll (it turns with the body, a delay's error with its rate), so
    /// the residual stays far above the floors that bound what the model leaves out
    /// (chi²/dof <= 1 without noise, docs/physics.md#model-fit), and the run is not ok.
    /// Fitting the scale factors, the same record is consistent again.
    #[test]
    fn an_unmodelled_error_makes_the_fit_inconsistent() {
        let imu = "rate_hz = 500\naccel_delay_ns = [600000, 0, -200000]\n\
                   [accel_errors]\nscale_factor_ppm = [300.0, -200.0, 250.0]";
        let r = run_roll(imu, EstimatorOptions::default());
        let f = r.predicted.model_fit.as_ref().unwrap();
        assert!(!f.consistent && f.chi2_per_dof > 1.0, "{f:?}");
        assert!(
            !r.status.ok && r.status.reason.contains("model fit"),
            "{}",
            r.status.reason
        );
        let r = run_roll(
            imu,
            EstimatorOptions {
                scale_factors: true,
                ..EstimatorOptions::default()
            },
        );
        let f = r.predicted.model_fit.as_ref().unwrap();
        assert!(f.consistent, "{f:?}");
        assert!(r.status.ok, "{}", r.status.reason);
    }

    /// A fit that stops on its iteration limit is not consistent, whatever its
    /// residual: one Gauss–Newton step from zero on delays of hundreds of µs leaves
    /// steps far above 1e-3 of a 1σ.
    #[test]
    fn a_fit_that_did_not_converge_is_not_consistent() {
        let r = run_roll(
            "rate_hz = 500\naccel_delay_ns = [600000, 0, -200000]\ngyro_delay_ns = [0, 150000, 0]",
            EstimatorOptions {
                max_iterations: 1,
                ..EstimatorOptions::default()
            },
        );
        let f = r.predicted.model_fit.as_ref().unwrap();
        assert!(!f.converged && !f.consistent, "{f:?}");
        assert!(
            f.consistency.contains("did not converge in 1 iterations"),
            "{}",
            f.consistency
        );
        assert!(!r.status.ok);
    }

    fn param<'a>(f: &'a crate::report::ModelFit, name: &str) -> &'a crate::report::FittedParameter {
        f.parameters.iter().find(|p| p.name == name).expect(name)
    }

    /// docs/physics.md#model-fit: a roll about instrument axis 2 leaves that axis's
    /// accelerometer at zero specific force, so its delay is the one direction the
    /// record does not see (rank 11 of 12); every other delay comes out exactly.
    #[test]
    fn a_single_roll_observes_all_but_the_roll_axis_accelerometer_delay() {
        let f = fit_roll(
            "rate_hz = 500\naccel_delay_ns = [600000, 0, -200000]\ngyro_delay_ns = [0, 150000, 0]",
        );
        assert!(f.error.is_none() && f.converged, "{f:?}");
        assert_eq!(f.rank, 11, "{f:?}");
        assert_eq!(f.unobservable, vec!["+1.000 tau_a2".to_string()]);
        assert!(!param(&f, "tau_a2").observable);
        // 1 ns: the target of the fit without noise (the linear model with its
        // second-order terms agrees with the full SINS to ~1e-7 relative, 0.1 ns here).
        for (name, truth_ns) in [
            ("tau_a1", 600_000.0),
            ("tau_a3", -200_000.0),
            ("tau_g2", 150_000.0),
        ] {
            let v = param(&f, name).value.unwrap();
            assert!(
                (v - truth_ns).abs() < 1.0,
                "{name}: {v} ns against {truth_ns}"
            );
        }
        // The gyros across the roll axis see only the Earth rate turning in them
        // (7e-5 rad/s): observed, but a thousand times less well than the others.
        let s1 = param(&f, "tau_g1").sigma.unwrap();
        assert!(s1 > 1e3 * param(&f, "tau_g2").sigma.unwrap(), "{s1}");
    }

    /// The single roll about North of [`ROLL`] with the IMU mounted turned 90° about
    /// its axis 1, so that its axis 3 lies along the roll axis: the turn is not exact in
    /// floating point (cos 90° = 6e-17), the rolled axis keeps a component across the
    /// roll at rounding, and its accelerometer's delay gets information at rounding. It
    /// is as unobservable as on an exact axis (docs/physics.md#model-fit: a direction is
    /// observed where the record, not the prior, sets it).
    fn turned_roll() -> String {
        ROLL.replace(
            "[table]\n",
            "[table]\n        [table.mount]\n        euler_zyx_deg = [0.0, 0.0, 90.0]\n",
        )
    }

    #[test]
    fn a_roll_axis_reached_by_a_turn_is_as_unobservable_as_an_exact_one() {
        let plan = Arc::new(
            BenchConfig::from_toml(&turned_roll())
                .unwrap()
                .to_plan()
                .unwrap(),
        );
        let imu = ImuConfig::from_toml(
            "rate_hz = 500\naccel_delay_ns = [600000, -200000, 0]\ngyro_delay_ns = [0, 0, 150000]",
        )
        .unwrap()
        .to_params()
        .unwrap();
        let opts = NavOptions {
            estimate: Some(EstimatorOptions::default()),
            ..NavOptions::default()
        };
        let (report, _) = run_in_process(plan, imu, opts, 0.0, &Identity::default());
        let f = report.predicted.model_fit.expect("asked for");
        assert!(f.error.is_none() && f.converged, "{f:?}");
        assert_eq!(f.rank, 11, "{f:?}");
        assert_eq!(f.unobservable, vec!["+1.000 tau_a3".to_string()], "{f:?}");
        assert!(!param(&f, "tau_a3").observable);
        // 1 ns, as on the exact axis above: the fit's target without noise (the linear
        // model agrees with the full SINS to ~1e-7 relative, 0.1 ns at these delays).
        for (name, truth_ns) in [
            ("tau_a1", 600_000.0),
            ("tau_a2", -200_000.0),
            ("tau_g3", 150_000.0),
        ] {
            let v = param(&f, name).value.unwrap();
            assert!(
                (v - truth_ns).abs() < 1.0,
                "{name}: {v} ns against {truth_ns}"
            );
        }
    }

    /// docs/physics.md#model-fit: with white noise the weights are the noise's, so the
    /// weighted residual per degree of freedom is 1 within its spread (sqrt(2 / dof),
    /// 0.02 for ~900 epochs of 7 states; 0.15 is seven of those) and the truth lies
    /// within a few of the fit's own 1σ.
    #[test]
    fn with_noise_the_residual_matches_the_noise_model() {
        let f = fit_roll(&format!("seed = 3\n{NOISY}"));
        assert!((f.chi2_per_dof - 1.0).abs() < 0.15, "{}", f.chi2_per_dof);
        assert!(f.consistent, "{}", f.consistency);
        for (name, truth_ns) in [
            ("tau_a1", 600_000.0),
            ("tau_a3", -200_000.0),
            ("tau_g2", 150_000.0),
        ] {
            let p = param(&f, name);
            let (v, s) = (p.value.unwrap(), p.sigma.unwrap());
            // 5σ: three parameters, a false alarm below 2e-6.
            assert!(
                (v - truth_ns).abs() < 5.0 * s,
                "{name}: {v} ± {s} ns against {truth_ns}"
            );
        }
    }

    /// The plan of scenarios/model_fit_three_roll.toml: three rolls, each about one
    /// instrument axis, between holds.
    fn three_roll_plan() -> Arc<Plan> {
        let text = include_str!("../../../scenarios/model_fit_three_roll.toml");
        let (bench, _) = text.split_once("\n[imu]\n").unwrap();
        Arc::new(BenchConfig::from_toml(bench).unwrap().to_plan().unwrap())
    }

    fn fit_three_roll(imu: &str, est: EstimatorOptions) -> crate::report::ModelFit {
        let imu = ImuConfig::from_toml(imu).unwrap().to_params().unwrap();
        let opts = NavOptions {
            estimate: Some(est),
            ..NavOptions::default()
        };
        let (report, _) = run_in_process(three_roll_plan(), imu, opts, 0.0, &Identity::default());
        report.predicted.model_fit.expect("asked for")
    }

    /// Scale-factor errors of a few hundred ppm on both triads, no noise, the six
    /// scale factors fitted with the delays and biases: the gyros' scale factors turn
    /// the attitude error by ~2 mrad a turn and the accelerometers' put ~3e-3 m/s² on
    /// gravity, so the second-order terms of docs/physics.md#model-fit carry both. The
    /// record is the full nonlinear SINS; the fit must find every delay to 1 ns (its
    /// no-noise target) and end near its noise-free residual (chi2/dof <= 1: without
    /// noise the weights are the floors of `FLOOR_SIGMA`, which bound what the model
    /// leaves out).
    #[test]
    fn scale_factors_on_both_triads_are_fitted_with_the_delays() {
        let imu = "rate_hz = 1000\naccel_delay_ns = [640000, -180000, 1250000]\n\
                   gyro_delay_ns = [-90000, 270000, 40000]\n\
                   [accel_errors]\nscale_factor_ppm = [300.0, -250.0, 420.0]\n\
                   bias_mps2 = [1e-4, -1e-4, 5e-5]\n\
                   [gyro_errors]\nscale_factor_ppm = [-350.0, 280.0, 310.0]\n\
                   bias_deg_h = [0.01, -0.01, 0.005]";
        let f = fit_three_roll(
            imu,
            EstimatorOptions {
                scale_factors: true,
                max_iterations: 20,
                ..EstimatorOptions::default()
            },
        );
        assert!(f.error.is_none() && f.converged && f.consistent, "{f:?}");
        assert_eq!((f.rank, f.parameters.len()), (18, 18), "{f:?}");
        assert!(f.chi2_per_dof <= 1.0, "chi2/dof {}: {f:?}", f.chi2_per_dof);
        for (name, truth_ns) in [
            ("tau_a1", 640_000.0),
            ("tau_a2", -180_000.0),
            ("tau_a3", 1_250_000.0),
            ("tau_g1", -90_000.0),
            ("tau_g2", 270_000.0),
            ("tau_g3", 40_000.0),
        ] {
            let v = param(&f, name).value.unwrap();
            assert!(
                (v - truth_ns).abs() < 1.0,
                "{name}: {v} ns against {truth_ns}: {f:?}"
            );
        }
        // The scale factors, in ppm: within 3 of their reported 1σ (the floors').
        for (name, truth) in [
            ("k_a1", 300.0),
            ("k_a2", -250.0),
            ("k_a3", 420.0),
            ("k_g1", -350.0),
            ("k_g2", 280.0),
            ("k_g3", 310.0),
        ] {
            let p = param(&f, name);
            let (v, s) = (p.value.unwrap(), p.sigma.unwrap());
            assert!(
                (v - truth).abs() < 3.0 * s,
                "{name}: {v} ± {s} ppm against {truth}"
            );
        }
    }

    /// The two-sided bounds of a chi² of `k` degrees of freedom at standard normal
    /// quantile `z` (Wilson–Hilferty: `chi²/k` is nearly normal in its cube root, to
    /// 1e-3 relative for `k` above 100).
    fn chi2_bounds(k: f64, z: f64) -> (f64, f64) {
        let c = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
        (c(-z), c(z))
    }

    /// Calibration by Monte Carlo (docs/physics.md#model-fit): 40 seeds of white noise
    /// on [`ROLL`] (the delays of [`NOISY`]). For each observed delay the spread of its
    /// error over the seeds is within 30 % of its mean reported 1σ (the sample standard
    /// deviation of 40 draws has a relative standard error of 1/sqrt(78) = 11 %: 30 %
    /// is 2.6 of those), its mean within 3 standard errors of the truth, and the
    /// normalised estimation error squared `e^T P^-1 e` of the observed delays, summed
    /// over the seeds, within the 99.9 % two-sided bounds of its chi² (40 times the
    /// number of observed delays). Every fit is consistent.
    #[test]
    fn the_reported_sigmas_are_the_spread_of_the_delays_over_seeds() {
        const SEEDS: u64 = 40;
        let truth = [
            ("tau_a1", 600_000.0),
            ("tau_a2", 0.0),
            ("tau_a3", -200_000.0),
            ("tau_g1", 0.0),
            ("tau_g2", 150_000.0),
            ("tau_g3", 0.0),
        ];
        let fits: Vec<crate::report::ModelFit> = (1..=SEEDS)
            .map(|seed| fit_roll(&format!("seed = {seed}\n{NOISY}")))
            .collect();
        let index = |f: &crate::report::ModelFit, name: &str| {
            f.parameters.iter().position(|p| p.name == name).unwrap()
        };
        let observed: Vec<(&str, f64)> = truth
            .iter()
            .copied()
            .filter(|(n, _)| param(&fits[0], n).observable)
            .collect();
        // tau_a2 lies along the roll axis (unobservable), and the gyros across it see
        // only the Earth rate turning (docs/physics.md#model-fit): with this noise their
        // 1σ is above half the prior's, so the record does not set them.
        assert_eq!(observed.len(), 3, "{:?}", fits[0].parameters);
        let mut nees = 0.0;
        for f in &fits {
            assert!(f.consistent, "{}", f.consistency);
            let d = observed.len();
            let idx: Vec<usize> = observed.iter().map(|(n, _)| index(f, n)).collect();
            let p = DMatrix::from_fn(d, d, |i, j| f.covariance[idx[i]][idx[j]].unwrap());
            let e = DVector::from_fn(d, |i, _| {
                param(f, observed[i].0).value.unwrap() - observed[i].1
            });
            let inv = p
                .clone()
                .try_inverse()
                .expect("a covariance of observed delays");
            nees += (e.transpose() * inv * &e)[(0, 0)];
        }
        for (name, t) in &observed {
            let errs: Vec<f64> = fits
                .iter()
                .map(|f| param(f, name).value.unwrap() - t)
                .collect();
            let n = errs.len() as f64;
            let mean = errs.iter().sum::<f64>() / n;
            let sd = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let sigma = fits
                .iter()
                .map(|f| param(f, name).sigma.unwrap())
                .sum::<f64>()
                / n;
            println!(
                "{name}: spread/σ {:.3}, mean {:.2} standard errors",
                sd / sigma,
                mean / (sd / n.sqrt())
            );
            assert!(
                (sd / sigma - 1.0).abs() < 0.3,
                "{name}: spread {sd} ns against a reported 1σ of {sigma} ns"
            );
            assert!(
                mean.abs() < 3.0 * sd / n.sqrt(),
                "{name}: mean error {mean} ns, standard error {} ns",
                sd / n.sqrt()
            );
        }
        let k = (SEEDS as usize * observed.len()) as f64;
        let (lo, hi) = chi2_bounds(k, 3.29);
        println!("NEES {nees:.1} over {k} degrees of freedom (bounds {lo:.1}..{hi:.1})");
        assert!(
            (lo..=hi).contains(&nees),
            "NEES {nees} outside {lo}..{hi} ({k} dof)"
        );
    }

    /// The fit over random truths, no noise (docs/physics.md#model-fit): 20 sets of
    /// delays (±1.5 ms), biases, scale factors on both triads (±500 ppm) and
    /// misalignments (±500 µrad) drawn from a fixed seed, on the three-roll plan at 500
    /// Hz, all 30 parameters fitted. The plan observes all of them; every delay comes out
    /// within 1 ns (the no-noise target) and every other parameter within 3 of its
    /// reported 1σ (the floors'), and every fit is consistent.
    #[test]
    fn random_truths_on_the_three_roll_plan_are_recovered() {
        use proptest::strategy::{Just, Strategy, ValueTree};
        use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
        let mut runner = TestRunner::new_with_rng(
            Config::default(),
            TestRng::deterministic_rng(RngAlgorithm::ChaCha),
        );
        let v3 = |r: f64| proptest::array::uniform3(-r..r);
        let m3 = |r: f64| proptest::array::uniform3(proptest::array::uniform3(-r..r));
        let strategy = (
            v3(1.5e6),
            v3(1.5e6),
            v3(2e-4),
            v3(0.05),
            v3(500.0),
            v3(500.0),
        )
            .prop_flat_map(move |t| (Just(t), m3(500.0), m3(500.0)));
        let est = EstimatorOptions {
            scale_factors: true,
            misalignments: true,
            max_iterations: 20,
            ..EstimatorOptions::default()
        };
        // The cases drawn in order from the one seed, then fitted on every core (each fit
        // is independent; a failing case panics its thread with the case named).
        let cases: Vec<_> = (0..20)
            .map(|_| strategy.new_tree(&mut runner).unwrap().current())
            .collect();
        let check = |case: usize| {
            let ((ta, tg, ba, bg, ka, kg), mut ma, mut mg) = cases[case];
            for i in 0..3 {
                ma[i][i] = 0.0;
                mg[i][i] = 0.0;
            }
            let i64s = |v: [f64; 3]| v.map(|x| x.round() as i64);
            let imu = format!(
                "rate_hz = 500\naccel_delay_ns = {:?}\ngyro_delay_ns = {:?}\n\
                 [accel_errors]\nbias_mps2 = {ba:?}\nscale_factor_ppm = {ka:?}\n\
                 misalignment_urad = {ma:?}\n\
                 [gyro_errors]\nbias_deg_h = {bg:?}\nscale_factor_ppm = {kg:?}\n\
                 misalignment_urad = {mg:?}",
                i64s(ta),
                i64s(tg)
            );
            let f = fit_three_roll(&imu, est);
            assert!(f.consistent, "case {case}: {}\n{imu}", f.consistency);
            assert_eq!(
                (f.rank, f.parameters.len()),
                (30, 30),
                "case {case}: {:?}",
                f.unobservable
            );
            let mut truth: Vec<(String, f64)> = Vec::new();
            for i in 0..3 {
                truth.push((format!("tau_a{}", i + 1), i64s(ta)[i] as f64));
                truth.push((format!("tau_g{}", i + 1), i64s(tg)[i] as f64));
                truth.push((format!("b_a{}", i + 1), ba[i]));
                // deg/h: the report's unit of a gyro bias, as the config gives it.
                truth.push((format!("b_g{}", i + 1), bg[i]));
                truth.push((format!("k_a{}", i + 1), ka[i]));
                truth.push((format!("k_g{}", i + 1), kg[i]));
                for j in (0..3).filter(|&j| j != i) {
                    truth.push((format!("m_a{}{}", i + 1, j + 1), ma[i][j]));
                    truth.push((format!("m_g{}{}", i + 1, j + 1), mg[i][j]));
                }
            }
            for (name, t) in &truth {
                let p = param(&f, name);
                let (v, s) = (p.value.unwrap(), p.sigma.unwrap());
                let tol = if name.starts_with("tau") {
                    1.0
                } else {
                    3.0 * s
                };
                assert!(
                    (v - t).abs() <= tol,
                    "case {case}: {name} = {v} ± {s} against {t}\n{imu}"
                );
            }
        };
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::thread::scope(|scope| {
            for first in 0..threads {
                let (check, n) = (&check, cases.len());
                scope.spawn(move || {
                    for case in (first..n).step_by(threads) {
                        check(case);
                    }
                });
            }
        });
    }

    #[test]
    fn a_record_is_bounded_and_skips_missing_samples() {
        let mut r = ErrorRecord::new(0, 10);
        r.offer(5, || [1.0; N_STATE]);
        r.offer(12, || [2.0; N_STATE]);
        r.offer(21, || [3.0; N_STATE]);
        r.offer(22, || [4.0; N_STATE]);
        let idx: Vec<u64> = r.points().iter().map(|p| p.0).collect();
        assert_eq!(idx, vec![0, 12, 22]);
        let plan = BenchConfig::from_toml(ROLL).unwrap().to_plan().unwrap();
        let imu = ImuConfig::from_toml("rate_hz = 500")
            .unwrap()
            .to_params()
            .unwrap();
        let short = ErrorRecord::new(0, 10);
        let e = fit(&plan, &imu, &short, &EstimatorOptions::default()).unwrap_err();
        assert_eq!(e, EstimateError::TooFewEpochs(1));
    }
}
