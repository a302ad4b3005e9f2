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
    /// model describes the IMU.
    pub chi2_per_dof: f64,
    /// The covariance of the observed parameters (SI), `params` order.
    pub covariance: DMatrix<f64>,
}

/// The linear model's Runge–Kutta step as matrices:
/// `x1 = A x + B0 u0 + Bm um + B1 u1` (the model is time-invariant).
struct Lti {
    a: Mat7,
    b0: Mat75,
    bm: Mat75,
    b1: Mat75,
}

fn forcing_of(u: &SVector<f64, N_INPUT>) -> Forcing {
    (
        Vector3::new(u[0], u[1], 0.0),
        Vector3::new(u[2], u[3], u[4]),
    )
}

impl Lti {
    fn new(model: &LinearErrorModel, h: f64) -> Self {
        let zero: Forcing = (Vector3::zeros(), Vector3::zeros());
        let run = |x: [f64; N_STATE], f: [Forcing; 3]| {
            let mut m = model.with_state(x);
            m.step(h, &f[0], &f[1], &f[2]);
            ErrorState::from(m.state())
        };
        let a = Mat7::from_fn(|r, c| {
            let mut x = [0.0; N_STATE];
            x[c] = 1.0;
            run(x, [zero; 3])[r]
        });
        let b = |which: usize| {
            Mat75::from_fn(|r, c| {
                let mut u = SVector::<f64, N_INPUT>::zeros();
                u[c] = 1.0;
                let mut f = [zero; 3];
                f[which] = forcing_of(&u);
                run([0.0; N_STATE], f)[r]
            })
        };
        Self {
            a,
            b0: b(0),
            bm: b(1),
            b1: b(2),
        }
    }
}

/// The sensor-error inputs at one time: column 0 the errors at the current
/// parameters, then their derivative with respect to each parameter.
struct Inputs {
    u: DMatrix<f64>,
    /// `nav_from_body` at that time (for the noise).
    c: Matrix3<f64>,
    /// The Up component of column 0's `df` (the model has no vertical channel, the
    /// second-order terms need it).
    df_up: f64,
    /// The alignment parameters' turn axes at that time (`Model::turns_into`).
    turns: Vec<Vector3<f64>>,
    /// Per parameter, the derivative of the IMU's own sensed values along its
    /// alignment angle (`Model::sensed_turn_into`; zero for the others): at that time,
    /// at each channel's delayed time, and a buffer.
    sens_now: Vec<[f64; 6]>,
    sens_delayed: Vec<[f64; 6]>,
    sens_tmp: Vec<[f64; 6]>,
}

impl Inputs {
    fn new(params: usize) -> Self {
        Self {
            u: DMatrix::zeros(N_INPUT, 1 + params),
            c: Matrix3::identity(),
            df_up: 0.0,
            turns: Vec::with_capacity(params),
            sens_now: Vec::with_capacity(params),
            sens_delayed: vec![[0.0; 6]; params],
            sens_tmp: Vec::with_capacity(params),
        }
    }
}

struct Model<'a> {
    plan: &'a Plan,
    /// With the alignment fitted, the plan as the IMU runs it at the current angles
    /// (`Plan::aligned`): the sensed values, and the IMU's attitude, are its own.
    imu: Option<Plan>,
    params: &'a [Param],
    delays: bool,
    /// Whether any parameter is an alignment angle.
    aligned: bool,
    /// Whether any parameter is a misalignment.
    misaligned: bool,
}

impl Model<'_> {
    /// Sensor errors and their sensitivities at `t` for parameters `theta` (SI), into
    /// `out` (the buffers are reused: this runs three times per IMU interval).
    fn inputs_into(&self, t: f64, theta: &Theta, out: &mut Inputs) {
        // docs/physics.md#alignment: the sensor errors are the IMU's own, from its own
        // motion, and reach ENU through its own attitude.
        let plan = self.imu.as_ref().unwrap_or(self.plan);
        let truth = plan.truth(t);
        let c = truth.kin.nav_from_body;
        let now = six(&Sensed {
            omega_ib_body_rad_s: truth.omega_ib_body_rad_s,
            f_axis_mps2: truth.f_axis_mps2,
        });
        // Delayed values and their time derivatives, one evaluation per distinct delay.
        let mut delayed = [0.0; 6];
        let mut rate = [0.0; 6];
        let mut done = [false; 6];
        for ch in 0..6 {
            if done[ch] {
                continue;
            }
            let tau = theta.delay_s[ch];
            let same: [bool; 6] = std::array::from_fn(|k| !done[k] && theta.delay_s[k] == tau);
            let gyro = same[..3].contains(&true);
            let accel = same[3..].contains(&true);
            let (kin, sensed) = if tau == 0.0 {
                (
                    truth.kin,
                    Sensed {
                        omega_ib_body_rad_s: truth.omega_ib_body_rad_s,
                        f_axis_mps2: truth.f_axis_mps2,
                    },
                )
            } else {
                let kin = plan.kinematics(t - tau);
                (kin, plan.sensed_of(&kin, gyro, accel))
            };
            let d = six(&sensed);
            if self.aligned {
                self.sensed_turn_into(plan, &kin, &d, &mut out.sens_tmp);
                for (dst, src) in out.sens_delayed.iter_mut().zip(&out.sens_tmp) {
                    for k in (0..6).filter(|&k| same[k]) {
                        dst[k] = src[k];
                    }
                }
            }
            // The time derivative, analytically where the plan has it, else a central
            // difference over `DERIVATIVE_STEP_S`.
            let r = if !self.delays {
                [0.0; 6]
            } else if let Some(r) = plan.sensed_rate_of(&kin, &sensed, gyro, accel) {
                six(&r)
            } else {
                let hi = six(&plan.sensed(t - tau + 0.5 * DERIVATIVE_STEP_S, gyro, accel));
                let lo = six(&plan.sensed(t - tau - 0.5 * DERIVATIVE_STEP_S, gyro, accel));
                std::array::from_fn(|k| (hi[k] - lo[k]) / DERIVATIVE_STEP_S)
            };
            for k in (0..6).filter(|&k| same[k]) {
                delayed[k] = d[k];
                rate[k] = r[k];
                done[k] = true;
            }
        }
        let u = &mut out.u;
        // The errors in body axes: gyro 0..3, accelerometer 3..6; the sensor matrix
        // `M = I + diag(scale) + m` acts on the delayed values (docs/physics.md#misalignment).
        let err: [f64; 6] = std::array::from_fn(|k| {
            (delayed[k] - now[k])
                + theta.scale[k] * delayed[k]
                + theta.cross_of(k, &delayed)
                + theta.bias_si[k]
        });
        let nu_b = Vector3::new(err[0], err[1], err[2]);
        let df_b = Vector3::new(err[3], err[4], err[5]);
        if self.aligned {
            self.turns_into(&truth.kin, &mut out.turns);
            self.sensed_turn_into(plan, &truth.kin, &now, &mut out.sens_now);
        }
        let df = c * df_b;
        let nu = c * nu_b;
        put(u, 0, &df, &nu);
        for (j, p) in self.params.iter().enumerate() {
            let ch = p.channel();
            let d = match p.kind {
                ParamKind::Delay if self.misaligned => {
                    // A delayed channel reaches every axis of its triad through `M`'s
                    // column: `d err_i / d tau_j = -M_ij rate_j`.
                    let base = if p.triad == Triad::Gyro { 0 } else { 3 };
                    let col = (0..3).fold(Vector3::zeros(), |acc, i| {
                        let m = if i == p.axis {
                            1.0 + theta.scale[ch]
                        } else {
                            theta.mis[base + i][p.axis]
                        };
                        acc + c.column(i) * (-m * rate[ch])
                    });
                    let zero = Vector3::zeros();
                    match p.triad {
                        Triad::Gyro => put(u, 1 + j, &zero, &col),
                        Triad::Accel => put(u, 1 + j, &col, &zero),
                    }
                    continue;
                }
                ParamKind::Delay => -(1.0 + theta.scale[ch]) * rate[ch],
                ParamKind::Bias => 1.0,
                ParamKind::ScaleFactor => delayed[ch],
                ParamKind::Misalignment(sensed) => {
                    let base = if p.triad == Triad::Gyro { 0 } else { 3 };
                    delayed[base + sensed]
                }
                ParamKind::Mount | ParamKind::AxisZero => {
                    // The derivative of the IMU's own errors in ENU: turned with the
                    // IMU, and changed with its sensed values (`M` on the delayed
                    // ones, less the current ones). The turn of the truth itself is
                    // applied at the epochs' ends (`turn`).
                    let (g_d, g_n) = (&out.sens_delayed[j], &out.sens_now[j]);
                    let de: [f64; 6] = std::array::from_fn(|k| {
                        let base = if k < 3 { 0 } else { 3 };
                        let m_g: f64 = (0..3)
                            .map(|n| {
                                let m = if base + n == k {
                                    1.0 + theta.scale[k]
                                } else {
                                    theta.mis[k][n]
                                };
                                m * g_d[base + n]
                            })
                            .sum();
                        m_g - g_n[k]
                    });
                    let a = out.turns[j];
                    let dnu = a.cross(&nu) + c * Vector3::new(de[0], de[1], de[2]);
                    let ddf = a.cross(&df) + c * Vector3::new(de[3], de[4], de[5]);
                    put(u, 1 + j, &ddf, &dnu);
                    continue;
                }
            };
            let col = c.column(p.axis) * d;
            let zero = Vector3::zeros();
            match p.triad {
                Triad::Gyro => put(u, 1 + j, &zero, &col),
                Triad::Accel => put(u, 1 + j, &col, &zero),
            }
        }
        out.c = c;
        out.df_up = df.z;
    }
}

impl Model<'_> {
    /// Turns the attitude error in `x` between the truth's and the IMU's own at `t`
    /// (docs/physics.md#alignment): `sign > 0` from the measured error to the IMU's,
    /// else back. Column 0 exactly: `exp([psi x]) = E exp([phi x])`, `E` the IMU's
    /// attitude times the truth's transposed. The derivative columns follow the same
    /// map to first order in the errors (`J` the left Jacobian of the rotations,
    /// `J(v) = I + [v x] / 2`), and an alignment angle that turns the IMU about `a`
    /// adds `J^-1(psi) a` at the start and `-J^-1(phi) E^T a` at the end.
    fn turn(&self, t: f64, x: &mut DMatrix<f64>, sign: f64, turns: &mut Vec<Vector3<f64>>) {
        let Some(imu) = &self.imu else { return };
        let own = imu.kinematics(t);
        let e = own.nav_from_body * self.plan.kinematics(t).nav_from_body.transpose();
        let e = if sign > 0.0 { e } else { e.transpose() };
        let before = Vector3::new(x[(4, 0)], x[(5, 0)], x[(6, 0)]);
        // The log from the skew part with atan2: exact to rounding at the 1e-10 rad the
        // record resolves (an acos of the trace is not).
        let after = rotation_vector(&(e * Rotation3::new(before).matrix()));
        let j_inv_after = Matrix3::identity() - 0.5 * after.cross_matrix();
        let map = j_inv_after * e * (Matrix3::identity() + 0.5 * before.cross_matrix());
        for r in 0..3 {
            x[(4 + r, 0)] = after[r];
        }
        for col in 1..x.ncols() {
            let d = map * Vector3::new(x[(4, col)], x[(5, col)], x[(6, col)]);
            for r in 0..3 {
                x[(4 + r, col)] = d[r];
            }
        }
        self.turns_into(&own, turns);
        for (j, (p, a)) in self.params.iter().zip(turns.iter()).enumerate() {
            if p.is_alignment() {
                let d = if sign > 0.0 {
                    j_inv_after * a
                } else {
                    -(j_inv_after * e * a)
                };
                for r in 0..3 {
                    x[(4 + r, 1 + j)] += d[r];
                }
            }
        }
    }

    /// Per parameter, into `out`, the derivative of the IMU's own sensed values (body
    /// axes: gyro 0..3, accelerometer 3..6) along its alignment angle, at the state
    /// `kin` of `plan` (the IMU's own) where it senses `s` (zero for the other
    /// parameters). Turning the IMU by `theta` about an ENU axis `a(t)` gives it the
    /// rate `omega + theta da/dt` against the Earth and turns every vector by
    /// `-theta a x` in its axes: `d omega_ib = -b x u_body + w x b` and `d f = -b x f`,
    /// with `b = C^T a` and `w` the rate (body axes) of the frame that carries `a`: the
    /// body's own for a mount angle, the parent gimbals' for a zero. (Only the Jacobian
    /// uses it; a lever arm's share is left out.)
    fn sensed_turn_into(
        &self,
        plan: &Plan,
        kin: &Kinematics,
        s: &[f64; 6],
        out: &mut Vec<[f64; 6]>,
    ) {
        let body_from_nav = kin.nav_from_body.transpose();
        let dirs = plan.axis_directions_enu(kin);
        let earth_body = body_from_nav * plan.table.earth_rate_enu_rad_s;
        let f = Vector3::new(s[3], s[4], s[5]);
        out.clear();
        out.extend(self.params.iter().map(|p| {
            let (b, w) = match p.kind {
                ParamKind::Mount => (
                    Vector3::ith(p.axis, 1.0),
                    body_from_nav * kin.omega_eb_enu_rad_s,
                ),
                ParamKind::AxisZero => {
                    let parents = (0..p.axis).fold(Vector3::zeros(), |acc, k| {
                        acc + dirs[k] * kin.axis[k].rate_rad_s
                    });
                    (body_from_nav * dirs[p.axis], body_from_nav * parents)
                }
                _ => return [0.0; 6],
            };
            let dw = -b.cross(&earth_body) + w.cross(&b);
            let df = -b.cross(&f);
            [dw.x, dw.y, dw.z, df.x, df.y, df.z]
        }));
    }

    /// Per parameter, into `out`, the ENU axis about which a unit alignment angle turns
    /// the IMU in the truth's state `kin` (the body axis for a mount angle, the gimbal
    /// axis for a zero; zero for the other parameters). `out` is reused: this runs
    /// three times per IMU interval.
    fn turns_into(&self, kin: &Kinematics, out: &mut Vec<Vector3<f64>>) {
        let zeros = self.plan.axis_directions_enu(kin);
        out.clear();
        out.extend(self.params.iter().map(|p| match p.kind {
            ParamKind::Mount => kin.nav_from_body.column(p.axis).into_owned(),
            ParamKind::AxisZero => zeros[p.axis],
            _ => Vector3::zeros(),
        }));
    }
}

impl Param {
    /// Whether this is an alignment angle (it turns the truth, not the sensed values).
    pub fn is_alignment(&self) -> bool {
        matches!(self.kind, ParamKind::Mount | ParamKind::AxisZero)
    }
}

fn six(s: &Sensed) -> [f64; 6] {
    let (w, f) = (s.omega_ib_body_rad_s, s.f_axis_mps2);
    [w.x, w.y, w.z, f.x, f.y, f.z]
}

fn put(u: &mut DMatrix<f64>, col: usize, df: &Vector3<f64>, nu: &Vector3<f64>) {
    u[(0, col)] = df.x;
    u[(1, col)] = df.y;
    u[(2, col)] = nu.x;
    u[(3, col)] = nu.y;
    u[(4, col)] = nu.z;
}

/// The current parameters per channel (gyro 0..3, accelerometer 3..6).
#[derive(Clone, Copy, Debug, Default)]
struct Theta {
    delay_s: [f64; 6],
    /// rad/s for the gyros, m/s² for the accelerometers.
    bias_si: [f64; 6],
    /// Dimensionless.
    scale: [f64; 6],
    /// Misalignments per channel (row, gyro 0..3 then accelerometer 3..6) and sensed
    /// axis of its triad (column); the diagonal stays zero.
    mis: [[f64; 3]; 6],
    /// Mount rotations about the instrument axes and gimbal zeros (rad).
    mount: [f64; 3],
    zero: [f64; MAX_ZEROS],
}

impl Theta {
    fn add(&mut self, params: &[Param], dx: &DVector<f64>) {
        for (p, d) in params.iter().zip(dx.iter()) {
            let ch = p.channel();
            match p.kind {
                ParamKind::Delay => self.delay_s[ch] += d,
                ParamKind::Bias => self.bias_si[ch] += d,
                ParamKind::ScaleFactor => self.scale[ch] += d,
                ParamKind::Misalignment(j) => self.mis[ch][j] += d,
                ParamKind::Mount => self.mount[p.axis] += d,
                ParamKind::AxisZero => self.zero[p.axis] += d,
            }
        }
    }

    /// The plan as the IMU runs it at these alignment angles (docs/physics.md#alignment).
    fn imu_plan(&self, plan: &Plan) -> Plan {
        let body_from_imu = Rotation3::new(Vector3::from(self.mount));
        plan.aligned(body_from_imu.matrix(), &self.zero)
    }

    /// Channel `ch`'s misalignment terms applied to its triad's `values`.
    fn cross_of(&self, ch: usize, values: &[f64; 6]) -> f64 {
        let base = if ch < 3 { 0 } else { 3 };
        (0..3).map(|j| self.mis[ch][j] * values[base + j]).sum()
    }

    fn get(&self, p: &Param) -> f64 {
        let ch = p.channel();
        match p.kind {
            ParamKind::Delay => self.delay_s[ch],
            ParamKind::Bias => self.bias_si[ch],
            ParamKind::ScaleFactor => self.scale[ch],
            ParamKind::Misalignment(j) => self.mis[ch][j],
            ParamKind::Mount => self.mount[p.axis],
            ParamKind::AxisZero => self.zero[p.axis],
        }
    }
}

/// The normal equations of one pass over the record.
struct Normal {
    n: DMatrix<f64>,
    y: DVector<f64>,
    chi2: f64,
}

/// One pass: propagates every epoch from its measured state with the sensor errors at
/// `theta`, and sums the weighted residuals against the next measured state.
fn pass(
    model: &Model<'_>,
    lti: &Lti,
    clock: SampleClock,
    noise: &WhiteNoise,
    points: &[(u64, ErrorState)],
    theta: &Theta,
) -> Normal {
    let np = model.params.len();
    let h = clock.interval_s();
    let g = model.plan.table.gravity_mps2;
    let mut normal = Normal {
        n: DMatrix::zeros(np, np),
        y: DVector::zeros(np),
        chi2: 0.0,
    };
    let a = DMatrix::from_column_slice(N_STATE, N_STATE, lti.a.as_slice());
    let b = [lti.b0, lti.bm, lti.b1]
        .map(|m| DMatrix::from_column_slice(N_STATE, N_INPUT, m.as_slice()));
    let floor = Mat7::from_diagonal(&ErrorState::from(FLOOR_SIGMA.map(|s| s * s)));
    let kin = PositionKinematics::at(model.plan);
    let mut x = DMatrix::zeros(N_STATE, 1 + np);
    let mut next = DMatrix::zeros(N_STATE, 1 + np);
    // The inputs at the start, middle and end of an interval; the end's are the next
    // interval's start (the epochs follow each other).
    let (mut u0, mut um, mut u1) = (Inputs::new(np), Inputs::new(np), Inputs::new(np));
    if let Some((k, _)) = points.first() {
        model.inputs_into(clock.t_s(*k), theta, &mut u0);
    }
    let aligned = model.aligned;
    let mut turns = Vec::with_capacity(np);
    for pair in points.windows(2) {
        let ((k0, x0), (k1, x1)) = (pair[0], pair[1]);
        x.fill(0.0);
        x.set_column(0, &DVector::from_column_slice(x0.as_slice()));
        // docs/physics.md#alignment: the IMU's actual attitude error is the measured
        // one plus the truth's misalignment at the epoch's start, and the measured one
        // at its end is the actual less the misalignment there.
        if aligned {
            model.turn(clock.t_s(k0), &mut x, 1.0, &mut turns);
        }
        let mut p = Mat7::zeros();
        for j in k0 + 1..=k1 {
            let t1 = clock.t_s(j);
            model.inputs_into(t1 - 0.5 * h, theta, &mut um);
            model.inputs_into(t1, theta, &mut u1);
            next.gemm(1.0, &a, &x, 0.0);
            next.gemm(1.0, &b[0], &u0.u, 1.0);
            next.gemm(1.0, &b[1], &um.u, 1.0);
            next.gemm(1.0, &b[2], &u1.u, 1.0);
            // The second-order terms of the predicted errors themselves, with the
            // attitude error at the start of the step.
            let psi = Vector3::new(x[(4, 0)], x[(5, 0)], x[(6, 0)]);
            let extra = lti.b0 * second_order(&u0, &psi, g)
                + lti.bm * second_order(&um, &psi, g)
                + lti.b1 * second_order(&u1, &psi, g);
            for r in 0..N_STATE {
                next[(r, 0)] += extra[r];
            }
            // The position error's own second-order kinematics (docs/physics.md#model-fit):
            // the navigation moves in longitude at its own latitude's radius.
            let (dve, dvn, drn) = (x[(2, 0)], x[(3, 0)], x[(1, 0)]);
            for col in 0..=model.params.len() {
                let d = if col == 0 {
                    (dve * drn, dvn * drn)
                } else {
                    (
                        dve * x[(1, col)] + drn * x[(2, col)],
                        dvn * x[(1, col)] + drn * x[(3, col)],
                    )
                };
                next[(0, col)] += h * kin.east * d.0;
                next[(1, col)] += h * kin.north * d.1;
            }
            // An alignment angle moves the attitude error itself (`turn`): the
            // second-order terms' derivative along it keeps Gauss–Newton's steps exact.
            if aligned {
                for (j, p) in model.params.iter().enumerate() {
                    if !p.is_alignment() {
                        continue;
                    }
                    let dpsi = Vector3::new(x[(4, 1 + j)], x[(5, 1 + j)], x[(6, 1 + j)]);
                    let d = lti.b0 * second_order_along(&u0, &psi, &dpsi, g)
                        + lti.bm * second_order_along(&um, &psi, &dpsi, g)
                        + lti.b1 * second_order_along(&u1, &psi, &dpsi, g);
                    for r in 0..N_STATE {
                        next[(r, 1 + j)] += d[r];
                    }
                }
            }
            std::mem::swap(&mut x, &mut next);
            p = lti.a * p * lti.a.transpose() + step_noise(&u1.c, noise, h);
            std::mem::swap(&mut u0, &mut u1);
        }
        if aligned {
            model.turn(clock.t_s(k1), &mut x, -1.0, &mut turns);
        }
        let r = x1 - ErrorState::from_iterator(x.column(0).iter().copied());
        let w = match (p + floor).try_inverse() {
            Some(w) => w,
            None => continue,
        };
        let jac = x.columns(1, np);
        let wj = DMatrix::from_column_slice(N_STATE, N_STATE, w.as_slice()) * jac;
        normal.n += jac.transpose() * &wj;
        let wr = w * r;
        normal.y += jac.transpose() * DVector::from_column_slice(wr.as_slice());
        normal.chi2 += r.dot(&wr);
    }
    normal
}

/// The second-order terms of the position error's kinematics. The errors are measured
/// as `dr_E = dlon (R_E + h) cos(lat)` and `dr_N = dlat (R_N + h)` at the true latitude,
/// while the navigation moves by its velocity over its own latitude's radii: so
/// `dr_E' = dv_E (1 + east dr_N)` and `dr_N' = dv_N (1 + north dr_N)`, with `east` and
/// `north` the relative derivatives of `1 / ((R_E + h) cos(lat))` and `1 / (R_N + h)`
/// per metre north. A velocity error of 1 m/s and a position error of 200 m make the
/// first 5e-5 m/s, far above an epoch's position noise (1e-6 m over 0.1 s).
struct PositionKinematics {
    east: f64,
    north: f64,
}

impl PositionKinematics {
    fn at(plan: &Plan) -> Self {
        let site = &plan.table.site;
        let (lat, h) = (site.latitude_rad, site.height_m);
        let e2 = sins_core::earth::WGS84_E2;
        let (s, c) = lat.sin_cos();
        let w = 1.0 - e2 * s * s;
        let r_n = sins_core::earth::meridian_radius_m(lat);
        let r_e = sins_core::earth::prime_vertical_radius_m(lat);
        // d/dlat of ln(R_E + h), ln(R_N + h) and ln(cos lat).
        let dln_re = r_e * e2 * s * c / w / (r_e + h);
        let dln_rn = 3.0 * r_n * e2 * s * c / w / (r_n + h);
        let per_m_north = 1.0 / (r_n + h);
        Self {
            east: (lat.tan() - dln_re) * per_m_north,
            north: -dln_rn * per_m_north,
        }
    }
}

/// The second-order part of the sensor errors' effect (docs/physics.md#model-fit): the
/// computed frame is off by `psi`, so the velocity sees `-psi x df` and the attitude
/// `+psi x nu / 2` beside the first-order `df` and `-nu`, and gravity in the tilted
/// frame its second-order `psi x (psi x g) / 2`.
fn second_order(i: &Inputs, psi: &Vector3<f64>, g: f64) -> SVector<f64, N_INPUT> {
    let u = &i.u;
    let df = Vector3::new(u[(0, 0)], u[(1, 0)], i.df_up);
    let nu = Vector3::new(u[(2, 0)], u[(3, 0)], u[(4, 0)]);
    let g_up = Vector3::new(0.0, 0.0, g);
    let ddf = -psi.cross(&df) + 0.5 * psi.cross(&psi.cross(&g_up));
    let dnu = -0.5 * psi.cross(&nu);
    SVector::<f64, N_INPUT>::from([ddf.x, ddf.y, dnu.x, dnu.y, dnu.z])
}

/// The derivative of [`second_order`] along `dpsi`.
fn second_order_along(
    i: &Inputs,
    psi: &Vector3<f64>,
    dpsi: &Vector3<f64>,
    g: f64,
) -> SVector<f64, N_INPUT> {
    let u = &i.u;
    let df = Vector3::new(u[(0, 0)], u[(1, 0)], i.df_up);
    let nu = Vector3::new(u[(2, 0)], u[(3, 0)], u[(4, 0)]);
    let g_up = Vector3::new(0.0, 0.0, g);
    let ddf =
        -dpsi.cross(&df) + 0.5 * (dpsi.cross(&psi.cross(&g_up)) + psi.cross(&dpsi.cross(&g_up)));
    let dnu = -0.5 * dpsi.cross(&nu);
    SVector::<f64, N_INPUT>::from([ddf.x, ddf.y, dnu.x, dnu.y, dnu.z])
}

/// The state covariance that the white noise of one step adds: velocity random walk
/// on `dv` (horizontal) and angle random walk on `psi`, rotated to ENU.
fn step_noise(c: &Matrix3<f64>, noise: &WhiteNoise, h: f64) -> Mat7 {
    let qa =
        c * Matrix3::from_diagonal(
            &noise
                .accel_mps_sqrt_s
                .component_mul(&noise.accel_mps_sqrt_s),
        ) * c.transpose()
            * h;
    let qg = c
        * Matrix3::from_diagonal(&noise.gyro_rad_sqrt_s.component_mul(&noise.gyro_rad_sqrt_s))
        * c.transpose()
        * h;
    let mut q = Mat7::zeros();
    for r in 0..2 {
        for k in 0..2 {
            q[(2 + r, 2 + k)] = qa[(r, k)];
        }
    }
    for r in 0..3 {
        for k in 0..3 {
            q[(4 + r, 4 + k)] = qg[(r, k)];
        }
    }
    q
}

/// What a run of `plan` would tell, before it is run (docs/physics.md#experiment-design):
/// the fit of a record without errors from sample `start_index` through `last_index`.
/// Its residuals are zero, so the estimate stays at zero after one pass, and its
/// covariance is the inverse of the plan's information (with the delays' prior) for an
/// IMU of `imu`'s rate and the noise densities of `opts` (or of `imu`): the predicted
/// 1σ of every parameter, the rank, the condition number and what the plan cannot see.
pub fn predict(
    plan: &Plan,
    imu: &ImuParams,
    start_index: u64,
    last_index: u64,
    opts: &EstimatorOptions,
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
    fit(plan, imu, &record, &once)
}

/// Fits the parameters `opts` asks for to `record`, a run of an IMU with `imu`'s rate
/// and noise densities on `plan`.
pub fn fit(
    plan: &Plan,
    imu: &ImuParams,
    record: &ErrorRecord,
    opts: &EstimatorOptions,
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
    let mut theta = Theta::default();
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
        let solved = solve(&normal.n);
        null = solved.null;
        scale = solved.scale;
        rank = solved.rank;
        cond = solved.condition;
        chi2 = normal.chi2;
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
        cov = solve(&n).cov;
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
    // A delay combination is observed only where the record, not the prior, sets it:
    // its 1σ at most half the prior's.
    let data_bound = |a: &DVector<f64>| -> bool {
        let delays = a
            .iter()
            .zip(&params)
            .filter(|(c, p)| **c != 0.0 && p.kind == ParamKind::Delay)
            .map(|(c, _)| c * c)
            .sum::<f64>();
        delays == 0.0
            || (a.transpose() * &cov * a)[(0, 0)].max(0.0) <= 0.25 * DELAY_PRIOR_S.powi(2) * delays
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
            let m = v.amax();
            params
                .iter()
                .zip(v.iter())
                .filter(|(_, c)| c.abs() > 1e-3 * m)
                .map(|(p, c)| (*p, c / m))
                .collect()
        })
        .collect();
    let epochs = points.len() - 1;
    let dof = (N_STATE * epochs).saturating_sub(rank).max(1);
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
        chi2_per_dof: chi2 / dof as f64,
        covariance: cov,
    })
}

/// The pseudo-inverse of an information matrix over its observed directions.
struct Solved {
    cov: DMatrix<f64>,
    /// Unobserved directions (unit vectors), in the normalised coordinates
    /// `theta_n = S^-1 theta`.
    null: Vec<DVector<f64>>,
    /// `S`: the inverse square roots of the information's diagonal (0: none).
    scale: DVector<f64>,
    rank: usize,
    condition: f64,
}

fn solve(n: &DMatrix<f64>) -> Solved {
    let np = n.nrows();
    // Normalise to unit diagonal: the parameters' units span many decades.
    let scale = DVector::from_fn(np, |i, _| {
        let d = n[(i, i)];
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
                rank: 0,
                condition_number: None,
                parameters: Vec::new(),
                delay_differences: Vec::new(),
                unobservable: Vec::new(),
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
        let plan = Arc::new(BenchConfig::from_toml(ROLL).unwrap().to_plan().unwrap());
        let imu = ImuConfig::from_toml(imu).unwrap().to_params().unwrap();
        let opts = NavOptions {
            estimate: Some(EstimatorOptions::default()),
            ..NavOptions::default()
        };
        let (report, _) = run_in_process(plan, imu, opts, 0.0, &Identity::default());
        report.predicted.model_fit.expect("asked for")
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

    /// docs/physics.md#model-fit: with white noise the weights are the noise's, so the
    /// weighted residual per degree of freedom is 1 within its spread (sqrt(2 / dof),
    /// 0.02 for ~900 epochs of 7 states; 0.15 is seven of those) and the truth lies
    /// within a few of the fit's own 1σ.
    #[test]
    fn with_noise_the_residual_matches_the_noise_model() {
        let f = fit_roll(
            "rate_hz = 500\naccel_delay_ns = [600000, 0, -200000]\ngyro_delay_ns = [0, 150000, 0]\n\
             seed = 3\n[accel_errors]\nvrw_mps_sqrt_h = [0.003, 0.003, 0.003]\n\
             [gyro_errors]\narw_deg_sqrt_h = [0.002, 0.002, 0.002]",
        );
        assert!((f.chi2_per_dof - 1.0).abs() < 0.15, "{}", f.chi2_per_dof);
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
