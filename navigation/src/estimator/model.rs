//! The estimator's model of one epoch: the linear error model's step as matrices, the
//! sensor-error inputs and their derivatives along every parameter at the current
//! estimate, and one pass of the normal equations over the record
//! (docs/physics.md#model-fit).

use super::*;
use crate::linear_model::local_frame_turn;
use sins_core::quadrature::{MAX_NODES, chebyshev};
/// The linear model's Runge–Kutta step as matrices:
/// `x1 = A x + B0 u0 + Bm um + B1 u1` (the model is time-invariant).
pub(super) struct Lti {
    pub(super) a: Mat7,
    pub(super) b0: Mat75,
    pub(super) bm: Mat75,
    pub(super) b1: Mat75,
}

pub(super) fn forcing_of(u: &SVector<f64, N_INPUT>) -> Forcing {
    (
        Vector3::new(u[0], u[1], 0.0),
        Vector3::new(u[2], u[3], u[4]),
    )
}

impl Lti {
    pub(super) fn new(model: &LinearErrorModel, h: f64) -> Self {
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
pub(super) struct Inputs {
    pub(super) u: DMatrix<f64>,
    /// `nav_from_body` at that time (for the noise).
    pub(super) c: Matrix3<f64>,
    /// The Up component of each column's `df` (the model has no vertical channel, the
    /// second-order terms and their derivatives need it).
    pub(super) df_up: Vec<f64>,
    /// The alignment parameters' turn axes at that time (`Model::turns_into`).
    pub(super) turns: Vec<Vector3<f64>>,
    /// Per parameter, the derivative of the IMU's own sensed values along its
    /// alignment angle (`Model::sensed_turn_into`; zero for the others): at that time,
    /// at each channel's delayed time, and a buffer.
    pub(super) sens_now: Vec<[f64; 6]>,
    pub(super) sens_delayed: Vec<[f64; 6]>,
    pub(super) sens_tmp: Vec<[f64; 6]>,
}

impl Inputs {
    pub(super) fn new(params: usize) -> Self {
        Self {
            u: DMatrix::zeros(N_INPUT, 1 + params),
            c: Matrix3::identity(),
            df_up: vec![0.0; 1 + params],
            turns: Vec::with_capacity(params),
            sens_now: Vec::with_capacity(params),
            sens_delayed: vec![[0.0; 6]; params],
            sens_tmp: Vec::with_capacity(params),
        }
    }
}

/// The time rate of the sensed values `sensed` (gyros, then accelerometers) at `t_s`,
/// whose kinematics are `kin`: analytically where the plan has it, else a central
/// difference over `DERIVATIVE_STEP_S` (the triads not asked for are zero).
pub(super) fn sensed_rate(
    plan: &Plan,
    kin: &Kinematics,
    sensed: &Sensed,
    t_s: f64,
    gyro: bool,
    accel: bool,
) -> [f64; 6] {
    if let Some(r) = plan.sensed_rate_of(kin, sensed, gyro, accel) {
        return six(&r);
    }
    let hi = six(&plan.sensed(t_s + 0.5 * DERIVATIVE_STEP_S, gyro, accel));
    let lo = six(&plan.sensed(t_s - 0.5 * DERIVATIVE_STEP_S, gyro, accel));
    std::array::from_fn(|k| (hi[k] - lo[k]) / DERIVATIVE_STEP_S)
}

/// Intervals of the record per block of [`DelayedBlocks`].
const DELAYED_BLOCK_INTERVALS: f64 = 32.0;

/// The six sensed values of the plan, their time rates and its attitude, each block of
/// [`DELAYED_BLOCK_INTERVALS`] IMU intervals (blocks aligned on the record's time)
/// interpolated by one Chebyshev series on the times its delayed channels read
/// (docs/physics.md#model-fit): [`Model::inputs_into`] reads a delayed channel from it
/// instead of evaluating the plan at each channel's delayed time, where the block's
/// span lies on one piece of the plan and needs at most `MAX_NODES` points for the
/// interpolation bound of `sins_core::quadrature::chebyshev` (1e-13 of each signal's
/// amplitude; one point on a still piece, where the truth is the same at every time);
/// elsewhere, and with alignment angles fitted (which need the delayed kinematics
/// themselves), the plan is evaluated. The current values and attitude come from the
/// same series.
pub(super) struct DelayedBlocks {
    block_s: f64,
    max_delay_s: f64,
    min_delay_s: f64,
    /// The block in hand: its index, and its interpolant where it has one.
    current: Option<(f64, Option<Interpolant>)>,
}

pub(super) struct Interpolant {
    lo: f64,
    hi: f64,
    mid: f64,
    half: f64,
    terms: usize,
    /// Chebyshev coefficients: the six sensed values, their six time rates, then the
    /// nine entries of `nav_from_body` (column by column).
    coef: [[f64; CHANNELS]; MAX_NODES],
}

/// What a block interpolates: six values, six rates, nine attitude entries.
const CHANNELS: usize = 21;

impl Interpolant {
    /// Every channel at `t` (Clenshaw's recurrence): the six values, their rates and
    /// `nav_from_body`.
    #[inline]
    pub(super) fn now(&self, t: f64) -> ([f64; 6], [f64; 6], Matrix3<f64>) {
        let x = (t - self.mid) / self.half;
        let (mut b1, mut b2) = ([0.0; CHANNELS], [0.0; CHANNELS]);
        for c in self.coef[1..self.terms].iter().rev() {
            let b0: [f64; CHANNELS] = std::array::from_fn(|k| c[k] + 2.0 * x * b1[k] - b2[k]);
            (b1, b2) = (b0, b1);
        }
        let v: [f64; CHANNELS] = std::array::from_fn(|k| self.coef[0][k] + x * b1[k] - b2[k]);
        (
            std::array::from_fn(|k| v[k]),
            std::array::from_fn(|k| v[6 + k]),
            Matrix3::from_column_slice(&v[12..]),
        )
    }

    /// The six values and their time rates, each channel `ch` at `t - delay_s[ch]`
    /// (Clenshaw's recurrence, the twelve recurrences stepped together: each lane's
    /// arithmetic is the one-channel recurrence's, in the same order, so a zero delay
    /// gives [`Self::now`]'s numbers).
    #[inline]
    pub(super) fn delayed(&self, t: f64, delay_s: &[f64; 6]) -> ([f64; 6], [f64; 6]) {
        let x: [f64; 6] = delay_s.map(|tau| (t - tau - self.mid) / self.half);
        let (mut a1, mut a2, mut b1, mut b2) = ([0.0; 6], [0.0; 6], [0.0; 6], [0.0; 6]);
        for c in self.coef[1..self.terms].iter().rev() {
            for ch in 0..6 {
                (a1[ch], a2[ch]) = (c[ch] + 2.0 * x[ch] * a1[ch] - a2[ch], a1[ch]);
                (b1[ch], b2[ch]) = (c[6 + ch] + 2.0 * x[ch] * b1[ch] - b2[ch], b1[ch]);
            }
        }
        (
            std::array::from_fn(|ch| self.coef[0][ch] + x[ch] * a1[ch] - a2[ch]),
            std::array::from_fn(|ch| self.coef[0][6 + ch] + x[ch] * b1[ch] - b2[ch]),
        )
    }
}

impl DelayedBlocks {
    /// Blocks of a record at `h_s` intervals for the delays of `theta` (the current
    /// time among the times each block reads: a zero delay).
    pub(super) fn new(h_s: f64, theta: &Theta) -> Self {
        let d = theta.delay_s;
        Self {
            block_s: DELAYED_BLOCK_INTERVALS * h_s,
            max_delay_s: d.iter().copied().fold(0.0, f64::max),
            min_delay_s: d.iter().copied().fold(0.0, f64::min),
            current: None,
        }
    }

    /// The interpolant that holds every delayed time of `t`, if there is one.
    pub(super) fn covering(&mut self, plan: &Plan, t: f64, delays: bool) -> Option<&Interpolant> {
        let b = (t / self.block_s).floor();
        if self.current.as_ref().is_none_or(|(n, _)| *n != b) {
            let built = self.build(plan, b, delays);
            self.current = Some((b, built));
        }
        let i = self.current.as_ref()?.1.as_ref()?;
        (t - self.max_delay_s >= i.lo && t - self.min_delay_s <= i.hi).then_some(i)
    }

    fn build(&self, plan: &Plan, b: f64, delays: bool) -> Option<Interpolant> {
        let start = b * self.block_s;
        let (lo, hi) = (
            start - self.max_delay_s,
            start + self.block_s - self.min_delay_s,
        );
        if !(hi - lo).is_finite() {
            return None;
        }
        let piece = plan.single_piece(lo, hi)?;
        // On a still piece the truth is the same at every time: one point.
        let m = if piece.still {
            1
        } else {
            chebyshev::points_for(piece.content_rad_s, hi - lo)?
        };
        let rule = chebyshev::rule(m);
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        let mut values = [[0.0; CHANNELS]; MAX_NODES];
        for (v, x) in values.iter_mut().zip(&rule.nodes) {
            let t = mid + half * x;
            let kin = plan.kinematics_on(piece, t);
            let sensed = plan.sensed_of(&kin, true, true);
            let r = if delays {
                sensed_rate(plan, &kin, &sensed, t, true, true)
            } else {
                [0.0; 6]
            };
            v[..6].copy_from_slice(&six(&sensed));
            v[6..12].copy_from_slice(&r);
            v[12..].copy_from_slice(kin.nav_from_body.as_slice());
        }
        let mut coef = [[0.0; CHANNELS]; MAX_NODES];
        chebyshev::coefficients_into(rule, &values[..m], &mut coef[..m]);
        Some(Interpolant {
            lo,
            hi,
            mid,
            half,
            terms: m,
            coef,
        })
    }
}

pub(super) struct Model<'a> {
    pub(super) plan: &'a Plan,
    /// With the alignment fitted, the plan as the IMU runs it at the current angles
    /// (`Plan::aligned`): the sensed values, and the IMU's attitude, are its own.
    pub(super) imu: Option<Plan>,
    pub(super) params: &'a [Param],
    pub(super) delays: bool,
    /// Whether any parameter is an alignment angle.
    pub(super) aligned: bool,
    /// Whether any parameter is a misalignment.
    pub(super) misaligned: bool,
}

impl Model<'_> {
    /// Sensor errors and their sensitivities at `t` for parameters `theta` (SI), into
    /// `out` (the buffers are reused: this runs three times per IMU interval); the
    /// delayed channels from `blocks` where it covers them.
    pub(super) fn inputs_into(
        &self,
        t: f64,
        theta: &Theta,
        out: &mut Inputs,
        blocks: &mut DelayedBlocks,
    ) {
        // docs/physics.md#alignment: the sensor errors are the IMU's own, from its own
        // motion, and reach ENU through its own attitude.
        let plan = self.imu.as_ref().unwrap_or(self.plan);
        // The current and the delayed values and their time derivatives: from the
        // block's interpolant where it covers them, else from the plan, one evaluation
        // per distinct delay.
        let mut delayed = [0.0; 6];
        let mut rate = [0.0; 6];
        let block = if self.aligned {
            None
        } else {
            blocks.covering(plan, t, self.delays)
        };
        let (c, now, truth) = if let Some(block) = block {
            let (now, now_rate, c) = block.now(t);
            (delayed, rate) = if theta.delay_s == [0.0; 6] {
                (now, now_rate)
            } else {
                block.delayed(t, &theta.delay_s)
            };
            (c, now, None)
        } else {
            let truth = plan.truth(t);
            let now = six(&Sensed {
                omega_ib_body_rad_s: truth.omega_ib_body_rad_s,
                f_axis_mps2: truth.f_axis_mps2,
            });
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
                let r = if self.delays {
                    sensed_rate(plan, &kin, &sensed, t - tau, gyro, accel)
                } else {
                    [0.0; 6]
                };
                for k in (0..6).filter(|&k| same[k]) {
                    delayed[k] = d[k];
                    rate[k] = r[k];
                    done[k] = true;
                }
            }
            (truth.kin.nav_from_body, now, Some(truth))
        };
        let u = &mut out.u;
        let up = &mut out.df_up;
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
        if self.aligned
            && let Some(truth) = &truth
        {
            self.turns_into(&truth.kin, &mut out.turns);
            self.sensed_turn_into(plan, &truth.kin, &now, &mut out.sens_now);
        }
        let df = c * df_b;
        let nu = c * nu_b;
        put(u, up, 0, &df, &nu);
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
                        Triad::Gyro => put(u, up, 1 + j, &zero, &col),
                        Triad::Accel => put(u, up, 1 + j, &col, &zero),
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
                    put(u, up, 1 + j, &ddf, &dnu);
                    continue;
                }
            };
            let col = c.column(p.axis) * d;
            let zero = Vector3::zeros();
            match p.triad {
                Triad::Gyro => put(u, up, 1 + j, &zero, &col),
                Triad::Accel => put(u, up, 1 + j, &col, &zero),
            }
        }
        out.c = c;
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
    pub(super) fn turn(
        &self,
        t: f64,
        x: &mut DMatrix<f64>,
        sign: f64,
        turns: &mut Vec<Vector3<f64>>,
    ) {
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
    pub(super) fn sensed_turn_into(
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
    pub(super) fn turns_into(&self, kin: &Kinematics, out: &mut Vec<Vector3<f64>>) {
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

pub(super) fn six(s: &Sensed) -> [f64; 6] {
    let (w, f) = (s.omega_ib_body_rad_s, s.f_axis_mps2);
    [w.x, w.y, w.z, f.x, f.y, f.z]
}

/// Writes column `col` of the inputs (`df` horizontal, `nu`) and `df`'s Up component.
pub(super) fn put(
    u: &mut DMatrix<f64>,
    up: &mut [f64],
    col: usize,
    df: &Vector3<f64>,
    nu: &Vector3<f64>,
) {
    up[col] = df.z;
    u[(0, col)] = df.x;
    u[(1, col)] = df.y;
    u[(2, col)] = nu.x;
    u[(3, col)] = nu.y;
    u[(4, col)] = nu.z;
}

/// The current parameters per channel (gyro 0..3, accelerometer 3..6).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Theta {
    pub(super) delay_s: [f64; 6],
    /// rad/s for the gyros, m/s² for the accelerometers.
    pub(super) bias_si: [f64; 6],
    /// Dimensionless.
    pub(super) scale: [f64; 6],
    /// Misalignments per channel (row, gyro 0..3 then accelerometer 3..6) and sensed
    /// axis of its triad (column); the diagonal stays zero.
    pub(super) mis: [[f64; 3]; 6],
    /// Mount rotations about the instrument axes and gimbal zeros (rad).
    pub(super) mount: [f64; 3],
    pub(super) zero: [f64; MAX_ZEROS],
}

impl Theta {
    pub(super) fn add(&mut self, params: &[Param], dx: &DVector<f64>) {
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
    pub(super) fn imu_plan(&self, plan: &Plan) -> Plan {
        let body_from_imu = Rotation3::new(Vector3::from(self.mount));
        plan.aligned(body_from_imu.matrix(), &self.zero)
    }

    /// Channel `ch`'s misalignment terms applied to its triad's `values`.
    pub(super) fn cross_of(&self, ch: usize, values: &[f64; 6]) -> f64 {
        let base = if ch < 3 { 0 } else { 3 };
        (0..3).map(|j| self.mis[ch][j] * values[base + j]).sum()
    }

    pub(super) fn get(&self, p: &Param) -> f64 {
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

/// A state enters the whiteness test where its noise variance is at least this many
/// times its floor's: the floor's share of its normalised residual is then below 1 %.
const NOISE_OVER_FLOOR: f64 = 100.0;

/// The normal equations of one pass over the record, and what the consistency gate
/// reads of its residuals (docs/physics.md#model-fit).
pub(super) struct Normal {
    pub(super) n: DMatrix<f64>,
    pub(super) y: DVector<f64>,
    pub(super) chi2: f64,
    /// `sum_k tr(W_k P_k)`: the weighted residual the white noise alone would give
    /// (zero without noise, where the floors weigh).
    pub(super) chi2_noise: f64,
    /// Residuals normalised per state by their standard deviation (noise and floor):
    /// the sums of `z_k . z_(k+1)` over consecutive epochs and of `z_k . z_k`, and the
    /// number of consecutive pairs.
    pub(super) lag1: f64,
    pub(super) zz: f64,
    pub(super) pairs: usize,
}

/// One pass: propagates every epoch from its measured state with the sensor errors at
/// `theta`, and sums the weighted residuals against the next measured state.
pub(super) fn pass(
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
        chi2_noise: 0.0,
        lag1: 0.0,
        zz: 0.0,
        pairs: 0,
    };
    let mut prev_z: Option<ErrorState> = None;
    let rounding = PositionRounding::at(model.plan);
    let kin = PositionKinematics::at(model.plan);
    let mut x = DMatrix::zeros(N_STATE, 1 + np);
    let mut next = DMatrix::zeros(N_STATE, 1 + np);
    // The inputs at the start, middle and end of an interval; the end's are the next
    // interval's start (the epochs follow each other).
    let (mut u0, mut um, mut u1) = (Inputs::new(np), Inputs::new(np), Inputs::new(np));
    let mut blocks = DelayedBlocks::new(h, theta);
    if let Some((k, _)) = points.first() {
        model.inputs_into(clock.t_s(*k), theta, &mut u0, &mut blocks);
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
            model.inputs_into(t1 - 0.5 * h, theta, &mut um, &mut blocks);
            model.inputs_into(t1, theta, &mut u1, &mut blocks);
            first_order_step(lti, &x, [&u0.u, &um.u, &u1.u], &mut next);
            // Every second-order term below, and its derivative along each parameter,
            // is a product with the predicted errors or the sensor errors: where both
            // are exactly zero (a design's prediction, without a record or errors)
            // they are exactly zero and are not computed.
            let zero = |m: &DMatrix<f64>| m.column(0).iter().all(|v| *v == 0.0);
            let second_order_zero = zero(&x)
                && zero(&next)
                && [&u0, &um, &u1]
                    .iter()
                    .all(|i| i.df_up[0] == 0.0 && zero(&i.u));
            if !second_order_zero {
                // The second-order terms of the predicted errors themselves, each input
                // with the attitude error at its own time: at the step's start, at its end
                // as the first-order step predicts it, and their mean in the middle (the
                // attitude error moves by `nu h`, 2e-7 rad a step at 30 deg/s and 300 ppm;
                // taken at the start, `psi x (psi x g)` would be off by 2e-9 m/s² a step).
                let psi_at = |m: &DMatrix<f64>, col: usize| {
                    Vector3::new(m[(4, col)], m[(5, col)], m[(6, col)])
                };
                let (psi0, psi1) = (psi_at(&x, 0), psi_at(&next, 0));
                let psim = 0.5 * (psi0 + psi1);
                let (th0, th1) = (
                    kin.position_angle_rad(&x, 0),
                    kin.position_angle_rad(&next, 0),
                );
                let thm = 0.5 * (th0 + th1);
                let extra = lti.b0 * second_order(&u0, &psi0, &th0, g)
                    + lti.bm * second_order(&um, &psim, &thm, g)
                    + lti.b1 * second_order(&u1, &psi1, &th1, g);
                for r in 0..N_STATE {
                    next[(r, 0)] += extra[r];
                }
                // The position error's own second-order kinematics (docs/physics.md#model-fit):
                // the navigation moves in longitude at its own latitude's radius; and the
                // computed frame turns at the transport rate of the velocity error,
                // `rho = [-dv_N / R_N, dv_E / R_E, dv_E tan(lat) / R_E]`, which adds
                // `-rho x dv` to the velocity and `-rho x psi` to the attitude error.
                let (dve, dvn, drn) = (x[(2, 0)], x[(3, 0)], x[(1, 0)]);
                let rho = kin.transport_rate_rad_s(dve, dvn);
                for col in 0..=model.params.len() {
                    let psi_c = psi_at(&x, col);
                    let (d, dv, dpsi) = if col == 0 {
                        (
                            (dve * drn, dvn * drn),
                            (rho.z * dvn, -rho.z * dve),
                            -rho.cross(&psi_c),
                        )
                    } else {
                        let (e, n) = (x[(2, col)], x[(3, col)]);
                        let drho = kin.transport_rate_rad_s(e, n);
                        (
                            (dve * x[(1, col)] + drn * e, dvn * x[(1, col)] + drn * n),
                            (drho.z * dvn + rho.z * n, -drho.z * dve - rho.z * e),
                            -drho.cross(&psi0) - rho.cross(&psi_c),
                        )
                    };
                    next[(0, col)] += h * kin.east * d.0;
                    next[(1, col)] += h * kin.north * d.1;
                    next[(2, col)] += h * dv.0;
                    next[(3, col)] += h * dv.1;
                    for r in 0..3 {
                        next[(4 + r, col)] += h * dpsi[r];
                    }
                }
                // The second-order terms' derivative along every parameter: through the
                // attitude error it moves (`dpsi`, the column's own) and through the sensor
                // errors it moves (the inputs' column). Without it a combination seen only
                // at second order (a scale factor common to the three accelerometers puts
                // its error on the vertical, which reaches the horizontal channels only
                // through `psi`) would look unobservable while the prediction carries it.
                for j in 0..model.params.len() {
                    let (d0, d1) = (psi_at(&x, 1 + j), psi_at(&next, 1 + j));
                    let dm = 0.5 * (d0 + d1);
                    let (e0, e1) = (
                        kin.position_angle_rad(&x, 1 + j),
                        kin.position_angle_rad(&next, 1 + j),
                    );
                    let em = 0.5 * (e0 + e1);
                    let d = lti.b0 * second_order_along(&u0, 1 + j, (&psi0, &d0), (&th0, &e0), g)
                        + lti.bm * second_order_along(&um, 1 + j, (&psim, &dm), (&thm, &em), g)
                        + lti.b1 * second_order_along(&u1, 1 + j, (&psi1, &d1), (&th1, &e1), g);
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
        let floor = rounding.floor(k1 - k0);
        let w = match (p + floor).try_inverse() {
            Some(w) => w,
            None => {
                prev_z = None;
                continue;
            }
        };
        normal.chi2_noise += (w * p).trace();
        // The whiteness test reads the states the noise weighs (its variance at least
        // a hundred times the floor's): a state weighed by its floor carries the
        // model's own smooth misfit, which is correlated from epoch to epoch.
        let z = ErrorState::from_fn(|i, _| {
            let (v, f) = (p[(i, i)], floor[(i, i)]);
            if v >= NOISE_OVER_FLOOR * f {
                r[i] / (v + f).sqrt()
            } else {
                0.0
            }
        });
        if let Some(z0) = prev_z {
            normal.lag1 += z0.dot(&z);
            normal.pairs += 1;
        }
        normal.zz += z.dot(&z);
        prev_z = Some(z);
        let jac = x.columns(1, np);
        let wj = DMatrix::from_column_slice(N_STATE, N_STATE, w.as_slice()) * jac;
        normal.n += jac.transpose() * &wj;
        let wr = w * r;
        normal.y += jac.transpose() * DVector::from_column_slice(wr.as_slice());
        normal.chi2 += r.dot(&wr);
    }
    normal
}

/// The first-order step of the state and of every Jacobian column,
/// `next = A x + B0 u0 + Bm um + B1 u1`, column by column in the fixed sizes (a general
/// matrix product of these small sizes spends more on packing and allocating than on
/// the arithmetic).
fn first_order_step(lti: &Lti, x: &DMatrix<f64>, u: [&DMatrix<f64>; 3], next: &mut DMatrix<f64>) {
    for c in 0..x.ncols() {
        let xc: SVector<f64, N_STATE> = x.fixed_view::<N_STATE, 1>(0, c).into_owned();
        let ui = |m: &DMatrix<f64>| -> SVector<f64, N_INPUT> {
            m.fixed_view::<N_INPUT, 1>(0, c).into_owned()
        };
        let v = lti.a * xc + lti.b0 * ui(u[0]) + lti.bm * ui(u[1]) + lti.b1 * ui(u[2]);
        next.fixed_view_mut::<N_STATE, 1>(0, c).copy_from(&v);
    }
}

/// The navigator's own rounding of its position: it keeps latitude and longitude in
/// radians, so each step's update is rounded to an ulp of them (1.1e-16 rad, 0.7 nm
/// North at mid latitudes). Over an epoch of `n` steps that is at most `n` half-ulps,
/// which the position floor covers: 7e-8 m over 0.1 s at 2 kHz, above
/// `FLOOR_SIGMA`'s 1e-8 m (a noise-free rocking record at 2 kHz showed 1.5e-8 m).
pub(super) struct PositionRounding {
    east_m: f64,
    north_m: f64,
}

impl PositionRounding {
    pub(super) fn at(plan: &Plan) -> Self {
        let site = &plan.table.site;
        let (lat, lon, h) = (site.latitude_rad, site.longitude_rad, site.height_m);
        let ulp = |x: f64| x.abs().next_up() - x.abs();
        let r_n = sins_core::earth::meridian_radius_m(lat) + h;
        let r_e = (sins_core::earth::prime_vertical_radius_m(lat) + h) * lat.cos();
        Self {
            east_m: 0.5 * ulp(lon) * r_e,
            north_m: 0.5 * ulp(lat) * r_n,
        }
    }

    /// The floor of an epoch of `steps` IMU intervals (variances on the diagonal).
    pub(super) fn floor(&self, steps: u64) -> Mat7 {
        let n = steps as f64;
        let mut sigma = FLOOR_SIGMA;
        sigma[0] = sigma[0].max(n * self.east_m);
        sigma[1] = sigma[1].max(n * self.north_m);
        Mat7::from_diagonal(&ErrorState::from(sigma.map(|s| s * s)))
    }
}

/// The second-order terms of the position error's kinematics. The errors are measured
/// as `dr_E = dlon (R_E + h) cos(lat)` and `dr_N = dlat (R_N + h)` at the true latitude,
/// while the navigation moves by its velocity over its own latitude's radii: so
/// `dr_E' = dv_E (1 + east dr_N)` and `dr_N' = dv_N (1 + north dr_N)`, with `east` and
/// `north` the relative derivatives of `1 / ((R_E + h) cos(lat))` and `1 / (R_N + h)`
/// per metre north. A velocity error of 1 m/s and a position error of 200 m make the
/// first 5e-5 m/s, far above an epoch's position noise (1e-6 m over 0.1 s).
pub(super) struct PositionKinematics {
    pub(super) east: f64,
    pub(super) north: f64,
    /// `R_E + h`, `R_N + h` (m) and `tan(lat)` at the site.
    r_east_m: f64,
    r_north_m: f64,
    tan_lat: f64,
}

impl PositionKinematics {
    pub(super) fn at(plan: &Plan) -> Self {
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
            r_east_m: r_e + h,
            r_north_m: r_n + h,
            tan_lat: lat.tan(),
        }
    }

    /// The position angle of column `col` of `x` (its position error, rad): the turn
    /// from the ENU frame at the computed position to the true one.
    pub(super) fn position_angle_rad(&self, x: &DMatrix<f64>, col: usize) -> Vector3<f64> {
        local_frame_turn(
            x[(0, col)],
            x[(1, col)],
            self.r_east_m,
            self.r_north_m,
            self.tan_lat,
        )
    }

    /// The transport rate of a horizontal velocity (rad/s, ENU).
    pub(super) fn transport_rate_rad_s(&self, dv_e_mps: f64, dv_n_mps: f64) -> Vector3<f64> {
        local_frame_turn(
            dv_e_mps,
            dv_n_mps,
            self.r_east_m,
            self.r_north_m,
            self.tan_lat,
        )
    }
}

/// The part of the errors' effect beyond the linear model's first order
/// (docs/physics.md#model-fit). The computed frame is off by `psi`, `E = exp(-[psi x])`:
/// the velocity sees `E (g + df) - g` where the linear model has `df - psi x g`, so
/// this adds `E (g + df) - g - df + psi x g`, exactly (Rodrigues' formula; its third-
/// order part, `|psi|^2 / 6` of `psi x g`, is 1e-8 m/s² at the 2 mrad a gyro scale
/// factor of 300 ppm leaves after a turn). The attitude sees `-J_r^-1 nu`, the
/// rotation vector's own kinematics: `+psi x nu / 2 - psi x (psi x nu) / 12` beside
/// the first-order `-nu` (the next term is of fourth order).
pub(super) fn second_order(
    i: &Inputs,
    psi: &Vector3<f64>,
    dth: &Vector3<f64>,
    g: f64,
) -> SVector<f64, N_INPUT> {
    let u = &i.u;
    let df = Vector3::new(u[(0, 0)], u[(1, 0)], i.df_up[0]);
    let nu = Vector3::new(u[(2, 0)], u[(3, 0)], u[(4, 0)]);
    let g_up = Vector3::new(0.0, 0.0, g);
    let to_computed = Rotation3::new(-dth);
    let sensed = to_computed * (g_up + df);
    let ddf = (Rotation3::new(-psi) * sensed - g_up - df) + (psi + dth).cross(&g_up);
    let nu_c = to_computed * nu;
    let dnu = (nu_c - nu) - 0.5 * psi.cross(&nu_c) + psi.cross(&psi.cross(&nu_c)) / 12.0;
    SVector::<f64, N_INPUT>::from([ddf.x, ddf.y, dnu.x, dnu.y, dnu.z])
}

/// The derivative of [`second_order`] along one parameter: `dpsi` the attitude
/// error's derivative along it, column `col` of the inputs the sensor errors'.
pub(super) fn second_order_along(
    i: &Inputs,
    col: usize,
    (psi, dpsi): (&Vector3<f64>, &Vector3<f64>),
    (dth, ddth): (&Vector3<f64>, &Vector3<f64>),
    g: f64,
) -> SVector<f64, N_INPUT> {
    let u = &i.u;
    let df = Vector3::new(u[(0, 0)], u[(1, 0)], i.df_up[0]);
    let nu = Vector3::new(u[(2, 0)], u[(3, 0)], u[(4, 0)]);
    let d_df = Vector3::new(u[(0, col)], u[(1, col)], i.df_up[col]);
    let d_nu = Vector3::new(u[(2, col)], u[(3, col)], u[(4, col)]);
    let g_up = Vector3::new(0.0, 0.0, g);
    let (pg, dg) = (psi.cross(&g_up), dth.cross(&g_up));
    let ddf = -dpsi.cross(&df) - psi.cross(&d_df)
        + 0.5 * (dpsi.cross(&pg) + psi.cross(&dpsi.cross(&g_up)))
        + dpsi.cross(&dg)
        + psi.cross(&ddth.cross(&g_up))
        + 0.5 * (ddth.cross(&dg) + dth.cross(&ddth.cross(&g_up)));
    let ddf = ddf - ddth.cross(&df) - dth.cross(&d_df);
    let dnu = -0.5 * (dpsi.cross(&nu) + psi.cross(&d_nu)) - ddth.cross(&nu) - dth.cross(&d_nu);
    SVector::<f64, N_INPUT>::from([ddf.x, ddf.y, dnu.x, dnu.y, dnu.z])
}

/// The state covariance that the white noise of one step adds: velocity random walk
/// on `dv` (horizontal) and angle random walk on `psi`, rotated to ENU.
pub(super) fn step_noise(c: &Matrix3<f64>, noise: &WhiteNoise, h: f64) -> Mat7 {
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
