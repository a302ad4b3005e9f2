//! Exact delayed IMU samples from the analytic truth.
//!
//! Sample `k >= 1` has the nominal time `t_k = k / rate_hz`. With per-axis delays
//! `tau_a_i`, `tau_g_i` (docs/physics.md#delay-model, paper eqs. 1-2):
//! - rates: `omega_i = omega_ib_i(t_k - tau_g_i)`, `f_i = f_i(t_k - tau_a_i)`;
//! - increments: `dtheta_i` integrates `omega_ib_i` over `[t_{k-1} - tau_g_i, t_k - tau_g_i]`,
//!   `dv_i` integrates `f_i` over the window shifted by `tau_a_i`; stamped `t_k`.
//!
//! The increments integrate the truth by Gauss–Legendre quadrature on each piece where
//! the motion is analytic (split at every phase change of the plan), with the node count
//! chosen from the motion's frequency content for a relative error below 1e-15
//! ([`sins_core::quadrature`]). Channels that share a delay share their evaluations.
//!
//! Where a block of [`BLOCK_SAMPLES`] samples (aligned on the sample index, so that a
//! sample's value does not depend on where a run started or resumed) reads only one
//! moving piece of the motion, all six signals are interpolated once for the block by
//! Chebyshev points chosen for the same bound, and each sample's windows are integrated
//! exactly from the interpolant: a fraction of a truth evaluation per sample instead of
//! several (docs/physics.md#imu-exactness).

use crate::config::{ImuParams, OutputForm};
use crate::errors::ChannelState;
use nalgebra::Vector3;
use sins_core::quadrature::{self, MAX_NODES, chebyshev, integrate};
use sinsbench_motion::Plan;
use sinsbench_motion::plan::{Piece, StillKey};
use std::ops::{Add, Mul};
use std::sync::Arc;

/// Increments over `[t_{k-1}, t_k]` (per-axis delayed windows), body axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Increments {
    pub dtheta_body_rad: Vector3<f64>,
    pub dv_body_mps: Vector3<f64>,
}

/// Instantaneous values at `t_k` (per-axis delayed), body axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    pub omega_body_rad_s: Vector3<f64>,
    pub f_body_mps2: Vector3<f64>,
}

/// One IMU sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    /// Sample index k (1 for the first sample).
    pub index: u64,
    /// Nominal time `t_k = k / rate_hz`, rounded to the nanosecond.
    pub t_ns: i64,
    pub increments: Option<Increments>,
    pub rates: Option<Rates>,
}

/// Gyro (0..3) and accelerometer (3..6) values, summed by quadrature.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Six([f64; 6]);

impl Add for Six {
    type Output = Six;
    fn add(mut self, o: Six) -> Six {
        for (a, b) in self.0.iter_mut().zip(o.0) {
            *a += b;
        }
        self
    }
}

impl Mul<f64> for Six {
    type Output = Six;
    fn mul(mut self, k: f64) -> Six {
        for a in &mut self.0 {
            *a *= k;
        }
        self
    }
}

/// Channels sharing one delay value.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DelayGroup {
    delay_s: f64,
    /// Which of the six channels (gyro 1-3, accel 1-3) have this delay.
    channels: [bool; 6],
}

impl DelayGroup {
    fn needs_gyro(&self) -> bool {
        self.channels[..3].iter().any(|&c| c)
    }
    fn needs_accel(&self) -> bool {
        self.channels[3..].iter().any(|&c| c)
    }
}

/// Samples per interpolation block.
pub const BLOCK_SAMPLES: u64 = 32;

/// The longest span (in sample intervals) a block's interpolant may cover: the
/// integral over one interval is a difference of antiderivatives across the span,
/// whose rounding grows with the span's ratio to the interval (about `span / h` ulps).
const MAX_BLOCK_SPAN_INTERVALS: f64 = 2.0 * BLOCK_SAMPLES as f64;

/// One block's interpolant of the six sensed signals, as the Chebyshev series of its
/// antiderivative.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Block {
    /// Terms of the antiderivative's series (the interpolant's points plus one).
    terms: usize,
    mid_s: f64,
    half_s: f64,
    /// `b_k` of `S(x) = sum_k b_k T_k(x)`, an antiderivative (on [-1, 1]) of the
    /// interpolant `sum_n c_n T_n(x)`: `b_k = (c'_{k-1} - c_{k+1}) / 2k` with
    /// `c'_0 = 2 c_0` (the integral of `T_n` is `T_{n+1}/2(n+1) - T_{n-1}/2(n-1)`,
    /// of `T_0` it is `T_1`), and `b_0 = 0`.
    anti: [[f64; 6]; MAX_NODES + 1],
    /// `S` at the end of the latest sample's windows (its index, and the value per
    /// channel at that channel's delayed time): the start of the next one's, the same
    /// number computed from the same time.
    edge: (u64, [f64; 6]),
}

impl Block {
    /// `S(x_c)` of every channel `c` at its own `x_c` (Clenshaw's recurrence, the six
    /// independent recurrences stepped together: each lane's arithmetic is the
    /// one-channel recurrence's, in the same order).
    #[inline]
    fn antiderivative(&self, x: &[f64; 6]) -> [f64; 6] {
        let (mut u1, mut u2) = ([0.0; 6], [0.0; 6]);
        for b in self.anti[1..self.terms].iter().rev() {
            for c in 0..6 {
                (u1[c], u2[c]) = (b[c] + 2.0 * x[c] * u1[c] - u2[c], u1[c]);
            }
        }
        std::array::from_fn(|c| self.anti[0][c] + x[c] * u1[c] - u2[c])
    }
}

/// A plan revision the IMU cannot take.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanUpdateError {
    #[error("the new plan does not extend the current one (segments may only be appended)")]
    NotAnExtension,
    #[error(
        "the new plan changes the motion at {change_s:.6} s, but samples up to {horizon_s:.6} s \
         were already produced (raise [run] start_delay_s)"
    )]
    Late { change_s: f64, horizon_s: f64 },
}

/// The IMU emulator: yields samples 1, 2, ... of a plan.
#[derive(Clone, Debug)]
pub struct Imu {
    plan: Arc<Plan>,
    params: ImuParams,
    h_s: f64,
    next_index: u64,
    groups: Vec<DelayGroup>,
    /// Each channel's delay (gyro 1-3, accel 1-3), s: its group's.
    channel_delay_s: [f64; 6],
    min_delay_s: f64,
    max_delay_s: f64,
    accel_centres_body_m: [Vector3<f64>; 3],
    gyro_inc: ChannelState,
    accel_inc: ChannelState,
    gyro_rate: ChannelState,
    accel_rate: ChannelState,
    /// The sensed values on the latest still piece (all six channels), which are the
    /// same at every time in it: evaluated once per hold.
    still: std::cell::Cell<Option<(StillKey, Six)>>,
    /// The latest block looked at (its number) and its interpolant, `None` where the
    /// block cannot be interpolated.
    block: std::cell::RefCell<Option<(u64, Option<Block>)>>,
}

fn delay_groups(gyro_ns: [i64; 3], accel_ns: [i64; 3]) -> Vec<DelayGroup> {
    let all: Vec<i64> = gyro_ns.iter().chain(accel_ns.iter()).copied().collect();
    let mut groups: Vec<DelayGroup> = Vec::new();
    for (c, &d) in all.iter().enumerate() {
        let delay_s = d as f64 * 1e-9;
        match groups.iter_mut().find(|g| g.delay_s == delay_s) {
            Some(g) => g.channels[c] = true,
            None => {
                let mut channels = [false; 6];
                channels[c] = true;
                groups.push(DelayGroup { delay_s, channels });
            }
        }
    }
    groups
}

impl Imu {
    /// An IMU on `plan`; its first sample will be k = 1 (covering `[0, h]`).
    pub fn new(plan: Arc<Plan>, params: ImuParams) -> Self {
        let e = &params.errors;
        let table = &plan.table;
        let groups = delay_groups(params.delays.gyro_delay_ns, params.delays.accel_delay_ns);
        let delays = groups.iter().map(|g| g.delay_s);
        let channel_delay_s = std::array::from_fn(|c| {
            groups
                .iter()
                .find(|g| g.channels[c])
                .map_or(0.0, |g| g.delay_s)
        });
        Self {
            channel_delay_s,
            min_delay_s: delays.clone().fold(f64::INFINITY, f64::min),
            max_delay_s: delays.fold(f64::NEG_INFINITY, f64::max),
            groups,
            h_s: params.interval_s(),
            next_index: 1,
            accel_centres_body_m: [0, 1, 2].map(|i| table.accel_centre_body_m(i)),
            gyro_inc: ChannelState::new(e.gyro.clone(), e.seed, 0),
            accel_inc: ChannelState::new(e.accel.clone(), e.seed, 1),
            gyro_rate: ChannelState::new(e.gyro.clone(), e.seed, 2),
            accel_rate: ChannelState::new(e.accel.clone(), e.seed, 3),
            still: std::cell::Cell::new(None),
            block: std::cell::RefCell::new(None),
            plan,
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &ImuParams {
        &self.params
    }

    /// The plan the IMU samples.
    pub fn plan(&self) -> &Arc<Plan> {
        &self.plan
    }

    /// Index of the next sample.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// Nominal time of sample `k` (s), `k / rate_hz`.
    pub fn nominal_time_s(&self, k: u64) -> f64 {
        self.params.clock().t_s(k)
    }

    /// Nominal time of sample `k` rounded to the nanosecond.
    pub fn nominal_time_ns(&self, k: u64) -> i64 {
        self.params.clock().t_ns(k)
    }

    /// True sensor values at `t_s`: gyro (absolute rate, body) and accelerometer
    /// (specific force, each axis at its own centre), only the triads asked for.
    fn sensed(&self, piece: Piece, t_s: f64, gyro: bool, accel: bool) -> Six {
        // On a still piece every time gives the same values, bit for bit: all six are
        // evaluated once and kept (the callers read only the channels they asked for).
        if let Some(key) = piece.still_key(t_s) {
            if let Some((k, v)) = self.still.get()
                && k == key
            {
                return v;
            }
            let v = self.sensed_now(piece, t_s, true, true);
            self.still.set(Some((key, v)));
            return v;
        }
        self.sensed_now(piece, t_s, gyro, accel)
    }

    /// [`Self::sensed`] evaluated from the motion.
    fn sensed_now(&self, piece: Piece, t_s: f64, gyro: bool, accel: bool) -> Six {
        let kin = self.plan.kinematics_on(piece, t_s);
        let mut out = [0.0; 6];
        if gyro {
            let w = self.plan.omega_ib_body(&kin);
            out[..3].copy_from_slice(w.as_slice());
        }
        if accel {
            if self.plan.table.single_accel_centre() {
                let f = self
                    .plan
                    .specific_force_body(&kin, &self.accel_centres_body_m[0]);
                out[3..].copy_from_slice(f.as_slice());
            } else {
                for i in 0..3 {
                    out[3 + i] = self
                        .plan
                        .specific_force_body(&kin, &self.accel_centres_body_m[i])[i];
                }
            }
        }
        Six(out)
    }

    /// Exact delayed increments of sample `k` (no instrument errors).
    ///
    /// Two exact methods, whichever needs fewer truth evaluations: Gauss–Legendre on each
    /// delay group's window, or (when the channels have several delays) one Chebyshev
    /// interpolant of all six signals on the union of the windows, integrated exactly
    /// over each window. Both keep the error below [`sins_core::quadrature::REL_TOL`].
    pub fn exact_increments(&self, k: u64) -> Increments {
        let (t0, t1) = (self.nominal_time_s(k - 1), self.nominal_time_s(k));
        if let Some(x) = self.increments_by_block(k, t0, t1) {
            return x;
        }
        if self.groups.len() > 1
            && let Some(x) = self.increments_by_interpolation(t0, t1)
        {
            return x;
        }
        let mut out = [0.0; 6];
        for g in &self.groups {
            let (a, b) = (t0 - g.delay_s, t1 - g.delay_s);
            let (gy, ac) = (g.needs_gyro(), g.needs_accel());
            let mut sum = Six::default();
            self.plan.for_each_smooth_piece(a, b, |lo, hi, piece| {
                sum = sum
                    + integrate(
                        |t| self.sensed(piece, t, gy, ac),
                        lo,
                        hi,
                        piece.content_rad_s,
                    );
            });
            for (c, used) in g.channels.iter().enumerate() {
                if *used {
                    out[c] = sum.0[c];
                }
            }
        }
        Increments {
            dtheta_body_rad: Vector3::new(out[0], out[1], out[2]),
            dv_body_mps: Vector3::new(out[3], out[4], out[5]),
        }
    }

    /// The interpolant of block `b` (samples `b B + 1 ..= (b + 1) B`): `None` where the
    /// block's delayed windows cross a phase change or a still piece (a hold costs one
    /// evaluation anyway), or need more points than [`MAX_NODES`].
    fn block_interpolant(&self, b: u64) -> Option<Block> {
        let clock = self.params.clock();
        let first = b.checked_mul(BLOCK_SAMPLES)?;
        let last = first.checked_add(BLOCK_SAMPLES)?;
        let (lo, hi) = (
            clock.t_s(first) - self.max_delay_s,
            clock.t_s(last) - self.min_delay_s,
        );
        let span_s = hi - lo;
        if span_s.is_nan() || span_s > MAX_BLOCK_SPAN_INTERVALS * self.h_s {
            return None;
        }
        let piece = self.plan.single_piece(lo, hi)?;
        if piece.still {
            return None;
        }
        let m = chebyshev::points_for(piece.content_rad_s, hi - lo)?;
        let rule = chebyshev::rule(m);
        let (mid_s, half_s) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        let mut values = [[0.0; 6]; MAX_NODES];
        for (v, x) in values.iter_mut().zip(&rule.nodes) {
            *v = self.sensed_now(piece, mid_s + half_s * x, true, true).0;
        }
        let mut coef = [[0.0; 6]; MAX_NODES + 2];
        chebyshev::coefficients_into(rule, &values[..m], &mut coef[..m]);
        let mut anti = [[0.0; 6]; MAX_NODES + 1];
        for k in 1..=m {
            for c in 0..6 {
                let before = if k == 1 {
                    2.0 * coef[0][c]
                } else {
                    coef[k - 1][c]
                };
                anti[k][c] = (before - coef[k + 1][c]) / (2 * k) as f64;
            }
        }
        Some(Block {
            terms: m + 1,
            mid_s,
            half_s,
            anti,
            edge: (u64::MAX, [0.0; 6]),
        })
    }

    /// The block method of [`Self::exact_increments`] for sample `k` (its interval
    /// `[t0, t1]`), or `None` where its block cannot be interpolated.
    fn increments_by_block(&self, k: u64, t0: f64, t1: f64) -> Option<Increments> {
        let b = (k - 1) / BLOCK_SAMPLES;
        let mut cache = self.block.borrow_mut();
        if cache.as_ref().is_none_or(|(n, _)| *n != b) {
            *cache = Some((b, self.block_interpolant(b)));
        }
        let blk = cache.as_mut().and_then(|(_, blk)| blk.as_mut())?;
        let to_x = |t: f64| (t - blk.mid_s) / blk.half_s;
        let start = match blk.edge {
            (i, s) if i == k - 1 => s,
            _ => blk.antiderivative(&self.channel_delay_s.map(|d| to_x(t0 - d))),
        };
        let end = blk.antiderivative(&self.channel_delay_s.map(|d| to_x(t1 - d)));
        blk.edge = (k, end);
        let out: [f64; 6] = std::array::from_fn(|c| blk.half_s * (end[c] - start[c]));
        Some(Increments {
            dtheta_body_rad: Vector3::new(out[0], out[1], out[2]),
            dv_body_mps: Vector3::new(out[3], out[4], out[5]),
        })
    }

    /// The interpolation method of [`Self::exact_increments`], or `None` when the union
    /// of the windows crosses a phase change or Gauss–Legendre is cheaper.
    fn increments_by_interpolation(&self, t0: f64, t1: f64) -> Option<Increments> {
        let (lo, hi) = (t0 - self.max_delay_s, t1 - self.min_delay_s);
        let piece = self.plan.single_piece(lo, hi)?;
        let m = chebyshev::points_for(piece.content_rad_s, hi - lo)?;
        let (n, parts) = quadrature::plan(piece.content_rad_s, t1 - t0);
        if m >= self.groups.len() * n * parts {
            return None;
        }
        let rule = chebyshev::rule(m);
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        let mut values = [[0.0; 6]; MAX_NODES];
        for (v, x) in values.iter_mut().zip(&rule.nodes) {
            *v = self.sensed(piece, mid + half * x, true, true).0;
        }
        let mut coef = [[0.0; 6]; MAX_NODES];
        chebyshev::coefficients_into(rule, &values[..m], &mut coef[..m]);
        let to_x = |t: f64| (t - mid) / half;
        let mut out = [0.0; 6];
        let mut d = [0.0; MAX_NODES];
        for g in &self.groups {
            chebyshev::window_weights(m, to_x(t0 - g.delay_s), to_x(t1 - g.delay_s), &mut d);
            for (c, used) in g.channels.iter().enumerate() {
                if *used {
                    out[c] = half
                        * coef[..m]
                            .iter()
                            .zip(&d)
                            .map(|(cn, dn)| cn[c] * dn)
                            .sum::<f64>();
                }
            }
        }
        Some(Increments {
            dtheta_body_rad: Vector3::new(out[0], out[1], out[2]),
            dv_body_mps: Vector3::new(out[3], out[4], out[5]),
        })
    }

    /// Exact delayed instantaneous values of sample `k` (no instrument errors).
    pub fn exact_rates(&self, k: u64) -> Rates {
        let t = self.nominal_time_s(k);
        let mut out = [0.0; 6];
        for g in &self.groups {
            let t = t - g.delay_s;
            let v = self.sensed(self.plan.piece_at(t), t, g.needs_gyro(), g.needs_accel());
            for (c, used) in g.channels.iter().enumerate() {
                if *used {
                    out[c] = v.0[c];
                }
            }
        }
        Rates {
            omega_body_rad_s: Vector3::new(out[0], out[1], out[2]),
            f_body_mps2: Vector3::new(out[3], out[4], out[5]),
        }
    }

    /// Positions the IMU so that its next sample is `k`, exactly as if it had yielded
    /// every sample before: directly for an ideal IMU (no state carries from sample to
    /// sample), otherwise by generating and discarding them (the noise and the
    /// quantization residual are sequential). A restarted imu-emu resumes this way.
    pub fn skip_to(&mut self, k: u64) {
        if self.params.errors.gyro.is_ideal() && self.params.errors.accel.is_ideal() {
            self.next_index = self.next_index.max(k);
            return;
        }
        while self.next_index < k {
            self.next_sample();
        }
    }

    /// The next sample, with instrument errors applied.
    pub fn next_sample(&mut self) -> ImuSample {
        let k = self.next_index;
        self.next_index += 1;
        let h = self.h_s;
        let form = self.params.form;
        let increments = matches!(form, OutputForm::Increments | OutputForm::Both).then(|| {
            let x = self.exact_increments(k);
            Increments {
                dtheta_body_rad: self.gyro_inc.increment(x.dtheta_body_rad, h),
                dv_body_mps: self.accel_inc.increment(x.dv_body_mps, h),
            }
        });
        let rates = matches!(form, OutputForm::Rates | OutputForm::Both).then(|| {
            let x = self.exact_rates(k);
            Rates {
                omega_body_rad_s: self.gyro_rate.rate(x.omega_body_rad_s, h),
                f_body_mps2: self.accel_rate.rate(x.f_body_mps2, h),
            }
        });
        ImuSample {
            index: k,
            t_ns: self.nominal_time_ns(k),
            increments,
            rates,
        }
    }

    /// Latest plan time that the samples produced so far depend on: sample `k` reads
    /// the motion up to `k h - tau` for each delay `tau` (later for a leading channel).
    pub fn horizon_s(&self) -> f64 {
        self.nominal_time_s(self.next_index - 1) - self.min_delay_s
    }

    /// Index of the last sample that reads no motion after `t_s` (with every delay).
    pub fn last_index_within(&self, t_s: f64) -> u64 {
        self.last_index_at(t_s + self.min_delay_s)
    }

    /// Goes on with `plan`, which must extend the current one (segments appended)
    /// without changing any motion the samples produced so far have read.
    pub fn extend_plan(&mut self, plan: Arc<Plan>) -> Result<(), PlanUpdateError> {
        let change_s = plan
            .first_change_after(&self.plan)
            .ok_or(PlanUpdateError::NotAnExtension)?;
        let horizon_s = self.horizon_s();
        if change_s < horizon_s {
            return Err(PlanUpdateError::Late {
                change_s,
                horizon_s,
            });
        }
        self.plan = plan;
        // A hold that was the last segment may now be followed by others; its values
        // stay the same, but the rest after the plan is another pose.
        self.still.set(None);
        // A block is looked at again with the new plan (the samples produced so far
        // read only the motion the two plans share).
        self.block.replace(None);
        Ok(())
    }

    /// Index of the last sample whose nominal time is at or before `t_s`.
    pub fn last_index_at(&self, t_s: f64) -> u64 {
        self.params.clock().last_index_at(t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ImuConfig;
    use sinsbench_motion::config::BenchConfig;

    fn plan() -> Arc<Plan> {
        let toml = r#"
            [site]
            latitude_deg = 45.0
            longitude_deg = 0.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            max_rate_deg_s = 100.0
            max_accel_deg_s2 = 100.0
            [[plan.segment]]
            kind = "rotate"
            axis = 1
            angle_deg = 30.0
            rate_deg_s = 60.0
        "#;
        Arc::new(
            BenchConfig::from_toml(toml)
                .and_then(|c| c.to_plan())
                .unwrap(),
        )
    }

    /// A 3-axis 1:2 precession (a moving piece well past its ramps) sampled at 1 kHz
    /// with six different delays, and no instrument error.
    fn precession_and_six_delays() -> (Arc<Plan>, ImuParams) {
        let plan = BenchConfig::from_toml(
            r#"
            [site]
            latitude_deg = 55.75
            longitude_deg = 37.62
            [table]
            lever_arm_body_m = [0.02, 0.01, -0.03]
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
            duration_s = 10.0
            "#,
        )
        .and_then(|c| c.to_plan())
        .unwrap();
        let imu = ImuConfig::from_toml(
            r#"
            rate_hz = 1000
            form = "increments"
            accel_delay_ns = [1000000, 500000, -250000]
            gyro_delay_ns = [1000, -2000, 3000]
            "#,
        )
        .unwrap()
        .to_params()
        .unwrap();
        (Arc::new(plan), imu)
    }

    /// The block interpolant's increments equal Gauss–Legendre's per delay group within
    /// the bound both keep (docs/physics.md#imu-exactness: 1e-13 relative to the
    /// signal's amplitude over the window; here 2e-13 of `|signal| h`, the two methods'
    /// errors added), and are the same bits whether the block was entered at its first
    /// sample or in its middle (a resumed IMU).
    #[test]
    fn block_interpolation_keeps_the_quadrature_bound_and_does_not_depend_on_history() {
        let (plan, params) = precession_and_six_delays();
        let imu = Imu::new(plan.clone(), params.clone());
        let h = imu.h_s;
        let mut blocks_used = 0;
        for k in 4_001..4_200u64 {
            let (t0, t1) = (imu.nominal_time_s(k - 1), imu.nominal_time_s(k));
            let by_block = imu.increments_by_block(k, t0, t1);
            let Some(x) = by_block else { continue };
            blocks_used += 1;
            let got = [x.dtheta_body_rad, x.dv_body_mps];
            for g in &imu.groups {
                let (a, b) = (t0 - g.delay_s, t1 - g.delay_s);
                let mut sum = Six::default();
                plan.for_each_smooth_piece(a, b, |lo, hi, piece| {
                    sum = sum
                        + integrate(
                            |t| imu.sensed_now(piece, t, true, true),
                            lo,
                            hi,
                            piece.content_rad_s,
                        );
                });
                let amp = imu.sensed_now(plan.piece_at(b), b, true, true);
                for (c, used) in g.channels.iter().enumerate() {
                    if *used {
                        let v = got[c / 3][c % 3];
                        // The triad's amplitude: a component may pass through zero.
                        let scale = amp.0[3 * (c / 3)..3 * (c / 3) + 3]
                            .iter()
                            .fold(0.0f64, |m, x| m.max(x.abs()));
                        assert!(
                            (v - sum.0[c]).abs() <= 2e-13 * scale * h,
                            "sample {k}, channel {c}: {v:e} vs {:e}",
                            sum.0[c]
                        );
                    }
                }
            }
            // A fresh IMU that starts at this sample, in the block's middle.
            let fresh = Imu::new(plan.clone(), params.clone());
            assert_eq!(
                fresh.exact_increments(k),
                imu.exact_increments(k),
                "sample {k}"
            );
        }
        assert!(
            blocks_used > 190,
            "the block method took {blocks_used} of 199 samples"
        );
    }

    #[test]
    fn skip_to_yields_what_an_uninterrupted_imu_yields() {
        // Exact resume: after skip_to(k) the next sample is the k-th sample of an IMU
        // that never stopped, bit for bit, with and without the sequential errors
        // (noise, bias random walk, quantization residual), in either form.
        let with_errors = r#"
            rate_hz = 400
            form = "both"
            accel_delay_ns = [1000000, 0, -5000]
            [accel_errors]
            vrw_mps_sqrt_h = [0.01, 0.01, 0.01]
            bias_rw_mps2_sqrt_h = [1e-4, 1e-4, 1e-4]
            quantum_mps = [1e-5, 1e-5, 1e-5]
            [gyro_errors]
            arw_deg_sqrt_h = [0.005, 0.005, 0.005]
            quantum_rad = [1e-7, 1e-7, 1e-7]
        "#;
        for toml in [with_errors, "rate_hz = 400\nform = \"both\""] {
            let p = ImuConfig::from_toml(toml).unwrap().to_params().unwrap();
            let mut a = Imu::new(plan(), p.clone());
            let all: Vec<ImuSample> = (0..300).map(|_| a.next_sample()).collect();
            for k in [1u64, 2, 37, 150, 300] {
                let mut b = Imu::new(plan(), p.clone());
                b.skip_to(k);
                assert_eq!(b.next_index(), k);
                assert_eq!(b.next_sample(), all[(k - 1) as usize], "sample {k}");
            }
        }
    }
}
