//! The linear error model of a stationary-bench SINS (docs/physics.md#linear-model,
//! paper eqs. 3–6), integrated alongside the nonlinear navigator as an independent
//! prediction.
//!
//! State `x = [dr_E, dr_N, dv_E, dv_N, psi_E, psi_N, psi_U]` (position, velocity and the
//! attitude error `psi` of the computed frame relative to the ENU frame at the computed
//! position). Derived for a table at rest on the Earth (v = 0), vertical channel held,
//! from `v' = C' f~ + g(r') - (2u + rho') x v'` and `C'' = C'[w~ x] - [w_in' x] C'`:
//!
//! ```text
//! dr'   = dv
//! dv_E' = df_E - g psi_N - (g/R_E) dr_E + 2 U sin(lat) dv_N
//! dv_N' = df_N + g psi_E - (g/R_N) dr_N - 2 U sin(lat) dv_E
//! psi'  = -u x psi - nu
//! ```
//!
//! with `df = D_xp Delta f_p` and `nu = D_xp nu_p` (paper eq. 4), the sensor errors in
//! ENU. The `(g/R) dr` terms are the Schuler loop (gravity at the computed position);
//! `2 U sin(lat)` the Coriolis coupling. The reported attitude error (against the true
//! ENU frame) is `phi = psi + dtheta` with the position angle
//! `dtheta = [-dr_N/R_N, dr_E/R_E, dr_E tan(lat)/R_E]`.
//!
//! The delay forcing is the sensor error the delays produce, from the truth:
//! `Delta f_i(t) = f_i(t - tau_a_i) - f_i(t)`, `nu_i(t) = omega_i(t - tau_g_i) - omega_i(t)`,
//! whose first-order term is docs/physics.md#delay-model's `-T_a d/dt f_p`, `-T_g d/dt omega_p`.
//! Integration: classical Runge–Kutta at the IMU interval.

use nalgebra::{Rotation3, SVector, Vector3};
use sins_core::earth::{self, EARTH_RATE_RAD_S};
use sins_core::rotation::{compose_rotation_vectors, rotation_vector};
use sinsbench_motion::truth::Sensed;
use sinsbench_motion::{Plan, Truth};

type State = SVector<f64, 7>;

/// Sensor errors in ENU at one time: (`df_enu_mps2`, `nu_enu_rad_s`).
pub type Forcing = (Vector3<f64>, Vector3<f64>);

/// Delay forcing from the truth of `plan` (see the module docs).
pub fn delay_forcing(
    plan: &Plan,
    t_s: f64,
    accel_delay_s: &[f64; 3],
    gyro_delay_s: &[f64; 3],
) -> Forcing {
    DelayForcing::new(accel_delay_s, gyro_delay_s).at(plan, t_s, &plan.truth(t_s))
}

/// The delay forcing in body axes (`Delta f_i`, `nu_i`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyForcing {
    pub df_b: Vector3<f64>,
    pub nu_b: Vector3<f64>,
}

impl BodyForcing {
    /// In ENU, with the truth's attitude at the forcing's time.
    #[inline]
    pub fn rotated(&self, now: &Truth) -> Forcing {
        let c = now.kin.nav_from_body;
        (c * self.df_b, c * self.nu_b)
    }
}

/// Channels that share one nonzero delay: their delayed values come from one
/// evaluation of the motion.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DelayGroup {
    delay_s: f64,
    gyro: [bool; 3],
    accel: [bool; 3],
}

/// The delay forcing of one IMU's delays (see the module docs), evaluated from the
/// truth at the forcing's time when the caller already has it: one evaluation of the
/// motion per distinct delay instead of one per delayed channel.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayForcing {
    groups: Vec<DelayGroup>,
    /// Earliest and latest lag of the times read, `min(0, tau)` and `max(0, tau)` (s).
    lag_min_s: f64,
    lag_max_s: f64,
}

impl DelayForcing {
    /// The forcing of accelerometer and gyro delays (s, per instrument axis).
    pub fn new(accel_delay_s: &[f64; 3], gyro_delay_s: &[f64; 3]) -> Self {
        let mut groups: Vec<DelayGroup> = Vec::new();
        let channels = gyro_delay_s
            .iter()
            .enumerate()
            .map(|(i, d)| (false, i, *d))
            .chain(accel_delay_s.iter().enumerate().map(|(i, d)| (true, i, *d)));
        for (accel, i, d) in channels.filter(|c| c.2 != 0.0) {
            let g = match groups.iter_mut().position(|g| g.delay_s == d) {
                Some(k) => &mut groups[k],
                None => {
                    groups.push(DelayGroup {
                        delay_s: d,
                        gyro: [false; 3],
                        accel: [false; 3],
                    });
                    groups.last_mut().expect("just pushed")
                }
            };
            if accel {
                g.accel[i] = true;
            } else {
                g.gyro[i] = true;
            }
        }
        let delays = groups.iter().map(|g| g.delay_s);
        Self {
            lag_min_s: delays.clone().fold(0.0, f64::min),
            lag_max_s: delays.fold(0.0, f64::max),
            groups,
        }
    }

    /// The forcing at `t_s`, given `now`, the truth of `plan` at `t_s`: bit for bit
    /// what [`delay_forcing`] gives.
    #[inline]
    pub fn at(&self, plan: &Plan, t_s: f64, now: &Truth) -> Forcing {
        let now_sensed = Sensed {
            omega_ib_body_rad_s: now.omega_ib_body_rad_s,
            f_axis_mps2: now.f_axis_mps2,
        };
        self.combine(|g| self.lag(plan, t_s, g, &now_sensed))
            .rotated(now)
    }

    /// Group `g`'s delayed values at `t_s` minus the values `now`, evaluated from the
    /// motion.
    #[inline]
    pub fn lag(&self, plan: &Plan, t_s: f64, g: usize, now: &Sensed) -> Sensed {
        let d = self.evaluate(plan, t_s, g);
        Sensed {
            omega_ib_body_rad_s: d.omega_ib_body_rad_s - now.omega_ib_body_rad_s,
            f_axis_mps2: d.f_axis_mps2 - now.f_axis_mps2,
        }
    }

    /// The number of delay groups (distinct nonzero delays).
    pub fn group_count(&self) -> usize {
        self.groups.len()
    }

    /// The channels of group `g`: which gyro and which accelerometer axes it delays.
    pub fn group_channels(&self, g: usize) -> ([bool; 3], [bool; 3]) {
        (self.groups[g].gyro, self.groups[g].accel)
    }

    /// The delay of group `g` (s).
    pub fn group_delay_s(&self, g: usize) -> f64 {
        self.groups[g].delay_s
    }

    /// Group `g`'s delayed values at `t_s`, evaluated from the motion.
    #[inline]
    pub fn evaluate(&self, plan: &Plan, t_s: f64, g: usize) -> Sensed {
        let g = &self.groups[g];
        plan.sensed(
            t_s - g.delay_s,
            g.gyro.iter().any(|&x| x),
            g.accel.iter().any(|&x| x),
        )
    }

    /// The body-frame forcing from each group's delayed values minus the values now,
    /// `lag(g)`.
    #[inline]
    pub fn combine(&self, mut lag: impl FnMut(usize) -> Sensed) -> BodyForcing {
        let mut df_b = Vector3::zeros();
        let mut nu_b = Vector3::zeros();
        for (k, g) in self.groups.iter().enumerate() {
            let d = lag(k);
            for i in 0..3 {
                if g.accel[i] {
                    df_b[i] = d.f_axis_mps2[i];
                }
                if g.gyro[i] {
                    nu_b[i] = d.omega_ib_body_rad_s[i];
                }
            }
        }
        BodyForcing { df_b, nu_b }
    }

    /// The span of plan time the forcing at `t_s` reads, `[t - max(0, tau), t - min(0, tau)]`.
    #[inline]
    pub fn reads_s(&self, t_s: f64) -> (f64, f64) {
        (t_s - self.lag_max_s, t_s - self.lag_min_s)
    }

    /// True when no delay is set (the forcing is zero).
    pub fn is_zero(&self) -> bool {
        self.groups.is_empty()
    }
}

/// The most samples a delay may span for its delayed values to be interpolated from
/// the samples around them (longer delays are evaluated from the motion).
pub const MAX_STENCIL_LAG_SAMPLES: f64 = 100.0;

/// The largest `content h` at which delayed values are interpolated: the eight-point
/// rule's truncation error is at most `1.1e-3 (h w)^8 |f|`, below 3e-17 relative here,
/// under the rounding of the values themselves (docs/physics.md#linear-model).
pub const LAG_MAX_CONTENT_STEP: f64 = 0.02;

/// Eight-point Lagrange interpolation of a signal sampled every `h` at the lag `tau`
/// behind a sample: the two middle nodes bracket the delayed time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LagStencil {
    /// Offset of the first node from the sample (in samples; the others follow).
    pub first_offset: i64,
    pub weights: [f64; 8],
}

impl LagStencil {
    /// The stencil of a delay `tau_s` at the sample interval `h_s`, or `None` past
    /// [`MAX_STENCIL_LAG_SAMPLES`].
    pub fn new(tau_s: f64, h_s: f64) -> Option<Self> {
        let x = tau_s / h_s;
        if !x.is_finite() || x.abs() > MAX_STENCIL_LAG_SAMPLES {
            return None;
        }
        // Target at -x; nodes -m-4 ..= -m+3 with m = floor(x).
        let first_offset = -(x.floor() as i64) - 4;
        let node = |i: usize| (first_offset + i as i64) as f64;
        let weights = std::array::from_fn(|i| {
            (0..8)
                .filter(|&k| k != i)
                .map(|k| (-x - node(k)) / (node(i) - node(k)))
                .product()
        });
        Some(Self {
            first_offset,
            weights,
        })
    }

    /// The delayed values minus the values `now`, from the eight nodes' values, in the
    /// difference form `sum w_i (node_i - now)`: exact for a constant signal, and
    /// without the cancellation of subtracting two nearly equal values.
    #[inline]
    pub fn lag(&self, now: &Sensed, nodes: [&Sensed; 8]) -> Sensed {
        let mut dw = Vector3::zeros();
        let mut df = Vector3::zeros();
        for (w, n) in self.weights.iter().zip(nodes) {
            dw += (n.omega_ib_body_rad_s - now.omega_ib_body_rad_s) * *w;
            df += (n.f_axis_mps2 - now.f_axis_mps2) * *w;
        }
        Sensed {
            omega_ib_body_rad_s: dw,
            f_axis_mps2: df,
        }
    }

    /// [`LagStencil::lag`] of only the components asked for (`gyro`, `accel` per
    /// axis; the others zero), node `i` being `nodes(i)`: each component is the same
    /// sum in the same order, so bit for bit the same value.
    #[inline]
    pub fn lag_of(
        &self,
        now: &Sensed,
        gyro: [bool; 3],
        accel: [bool; 3],
        nodes: impl Fn(usize) -> Sensed,
    ) -> Sensed {
        let mut out = Sensed::default();
        for c in 0..3 {
            if gyro[c] {
                let mut sum = 0.0;
                for (i, w) in self.weights.iter().enumerate() {
                    sum += (nodes(i).omega_ib_body_rad_s[c] - now.omega_ib_body_rad_s[c]) * *w;
                }
                out.omega_ib_body_rad_s[c] = sum;
            }
            if accel[c] {
                let mut sum = 0.0;
                for (i, w) in self.weights.iter().enumerate() {
                    sum += (nodes(i).f_axis_mps2[c] - now.f_axis_mps2[c]) * *w;
                }
                out.f_axis_mps2[c] = sum;
            }
        }
        out
    }
}

/// Weights of the six-point Lagrange interpolation at the midpoint of the central
/// interval of six equally spaced samples: `(3, -25, 150, 150, -25, 3) / 256`.
pub const MIDPOINT_WEIGHTS: [f64; 6] = [
    3.0 / 256.0,
    -25.0 / 256.0,
    150.0 / 256.0,
    150.0 / 256.0,
    -25.0 / 256.0,
    3.0 / 256.0,
];

/// The largest `2 content h` (content: the frequency content bound of the motion's
/// piece, doubled for the product of the rotation and the body forcing) at which the
/// forcing at a midpoint is interpolated from the samples around it. The truncation
/// error of the six-point rule is `(225/1024)/720 (h w)^6 |u|`, about 3e-16 relative
/// here: below the rounding of the forcing itself (docs/physics.md#linear-model).
pub const MIDPOINT_MAX_CONTENT_STEP: f64 = 0.01;

/// The forcing at the midpoint of `u[2]` and `u[3]`, six consecutive sample values.
#[inline]
pub fn midpoint_forcing(u: [&Forcing; 6]) -> Forcing {
    let mut a = Vector3::zeros();
    let mut b = Vector3::zeros();
    for (w, f) in MIDPOINT_WEIGHTS.iter().zip(u) {
        a += f.0 * *w;
        b += f.1 * *w;
    }
    (a, b)
}

/// How the local ENU frame turns for a horizontal displacement or velocity `(e, n)`
/// (m, or m/s) at the radii `R_E + h`, `R_N + h` (m) and `tan(lat)`:
/// `[-n / R_N, e / R_E, e tan(lat) / R_E]` (rad, or rad/s). Of a position error, the
/// position angle `dtheta`; of a velocity error, its transport rate `rho`.
pub(crate) fn local_frame_turn(
    e: f64,
    n: f64,
    r_east_m: f64,
    r_north_m: f64,
    tan_lat: f64,
) -> Vector3<f64> {
    Vector3::new(-n / r_north_m, e / r_east_m, e * tan_lat / r_east_m)
}

/// The 7-state model at a site.
#[derive(Clone, Debug)]
pub struct LinearErrorModel {
    x: State,
    g: f64,
    r_east: f64,
    r_north: f64,
    /// `2 U sin(lat)` and `tan(lat)`, evaluated once.
    two_u_sin_lat: f64,
    tan_lat: f64,
    u: Vector3<f64>,
}

impl LinearErrorModel {
    /// Zero initial errors at the bench site of `plan`.
    pub fn new(plan: &Plan) -> Self {
        let site = &plan.table.site;
        Self {
            x: State::zeros(),
            g: plan.table.gravity_mps2,
            r_east: earth::prime_vertical_radius_m(site.latitude_rad) + site.height_m,
            r_north: earth::meridian_radius_m(site.latitude_rad) + site.height_m,
            two_u_sin_lat: 2.0 * EARTH_RATE_RAD_S * site.latitude_rad.sin(),
            tan_lat: site.latitude_rad.tan(),
            u: plan.table.earth_rate_enu_rad_s,
        }
    }

    fn derivative(&self, x: &State, (df, nu): &Forcing) -> State {
        let two_u_s = self.two_u_sin_lat;
        let psi = Vector3::new(x[4], x[5], x[6]);
        let dpsi = -self.u.cross(&psi) - nu;
        State::from_column_slice(&[
            x[2],
            x[3],
            df.x - self.g * x[5] - self.g / self.r_east * x[0] + two_u_s * x[3],
            df.y + self.g * x[4] - self.g / self.r_north * x[1] - two_u_s * x[2],
            dpsi.x,
            dpsi.y,
            dpsi.z,
        ])
    }

    /// One Runge–Kutta step of `h_s` with the forcing at the start, middle and end.
    pub fn step(&mut self, h_s: f64, f0: &Forcing, f_mid: &Forcing, f1: &Forcing) {
        let x = self.x;
        let k1 = self.derivative(&x, f0);
        let k2 = self.derivative(&(x + k1 * (0.5 * h_s)), f_mid);
        let k3 = self.derivative(&(x + k2 * (0.5 * h_s)), f_mid);
        let k4 = self.derivative(&(x + k3 * h_s), f1);
        self.x = x + (k1 + 2.0 * k2 + 2.0 * k3 + k4) * (h_s / 6.0);
    }

    /// The state `[dr_E, dr_N, dv_E, dv_N, psi_E, psi_N, psi_U]`.
    pub fn state(&self) -> [f64; 7] {
        self.x.into()
    }

    /// This model (same site) with the state `x`.
    pub fn with_state(&self, x: [f64; 7]) -> Self {
        Self {
            x: State::from(x),
            ..self.clone()
        }
    }

    /// The position angle `dtheta` of a position error `(de_m, dn_m)` (rad,
    /// [`local_frame_turn`]): the ENU frame at the computed position is the true one
    /// turned by `-dtheta`.
    fn position_angle_rad(&self, de_m: f64, dn_m: f64) -> Vector3<f64> {
        local_frame_turn(de_m, dn_m, self.r_east, self.r_north, self.tan_lat)
    }

    /// The state matching measured errors against the truth: position and horizontal
    /// velocity as they are, and `psi` from `exp([phi x]) = exp([dtheta x]) exp([psi x])`
    /// (the inverse of [`Self::att_err_enu_rad`]), exactly: the sum `psi = phi - dtheta`
    /// leaves out `dtheta x phi / 2`, whose change over an epoch is half the sensor
    /// error's turn into the computed frame, 1e-10 rad over 0.1 s at 60 m and 300 ppm
    /// of gyro scale factor.
    pub fn state_of(&self, e: &crate::errors::NavErrors) -> [f64; 7] {
        let (de, dn) = (e.pos_err_enu_m.x, e.pos_err_enu_m.y);
        let dth = self.position_angle_rad(de, dn);
        let psi =
            rotation_vector((Rotation3::new(-dth) * Rotation3::new(e.att_err_enu_rad)).matrix());
        [
            de,
            dn,
            e.vel_err_enu_mps.x,
            e.vel_err_enu_mps.y,
            psi.x,
            psi.y,
            psi.z,
        ]
    }

    /// Predicted velocity error (ENU; vertical held, so 0).
    pub fn vel_err_enu_mps(&self) -> Vector3<f64> {
        Vector3::new(self.x[2], self.x[3], 0.0)
    }

    /// Predicted position error (ENU).
    pub fn pos_err_enu_m(&self) -> Vector3<f64> {
        Vector3::new(self.x[0], self.x[1], 0.0)
    }

    /// Predicted attitude error against the true ENU frame: `phi` with
    /// `exp([phi x]) = exp([dtheta x]) exp([psi x])` (to first order `psi + dtheta`).
    pub fn att_err_enu_rad(&self) -> Vector3<f64> {
        let dth = self.position_angle_rad(self.x[0], self.x[1]);
        let psi = Vector3::new(self.x[4], self.x[5], self.x[6]);
        compose_rotation_vectors(&dth, &psi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sinsbench_motion::BenchConfig;

    /// A roll about North at 30 deg/s (the 1 h bench scenario's motion), 2 kHz.
    fn roll_plan() -> Plan {
        BenchConfig::from_toml(
            r#"
            [site]
            latitude_deg = 55.75
            longitude_deg = 37.62
            [table]
            lever_arm_body_m = [0.02, 0.01, -0.03]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            max_rate_deg_s = 100.0
            max_accel_deg_s2 = 100.0
            [[plan.segment]]
            kind = "roll"
            axis = 1
            turns = 1
            rate_deg_s = 30.0
            accel_deg_s2 = 30.0
            "#,
        )
        .and_then(|c| c.to_plan())
        .unwrap()
    }

    #[test]
    fn grouped_forcing_is_bit_for_bit_the_per_channel_formula() {
        // The module docs' forcing, one truth evaluation per delayed channel (the form
        // the fixtures were made with), against one evaluation per delay group.
        let plan = roll_plan();
        let a = [1e-3, 1e-3, -2.5e-4];
        let g = [1e-6, 0.0, 1e-6];
        for t in [0.0, 0.3, 1.0, 2.7, 6.1, 12.9] {
            let now = plan.truth(t);
            let mut df_b = Vector3::zeros();
            let mut nu_b = Vector3::zeros();
            for i in 0..3 {
                if a[i] != 0.0 {
                    df_b[i] = plan.truth(t - a[i]).f_axis_mps2[i] - now.f_axis_mps2[i];
                }
                if g[i] != 0.0 {
                    nu_b[i] =
                        plan.truth(t - g[i]).omega_ib_body_rad_s[i] - now.omega_ib_body_rad_s[i];
                }
            }
            let c = now.kin.nav_from_body;
            assert_eq!(
                delay_forcing(&plan, t, &a, &g),
                (c * df_b, c * nu_b),
                "t = {t}"
            );
        }
    }

    #[test]
    fn lag_stencils_are_exact_for_degree_seven() {
        // Lagrange interpolation on eight nodes reproduces any polynomial of degree 7;
        // checked on t^7 - 3 t^3 + 1 at lags of a fraction of a sample to 99 samples,
        // either sign. Values ~1e2 at the farthest nodes: 1e-11 absolute is rounding.
        let h = 5e-4;
        let p = |k: f64| {
            let x = k * 0.1;
            x.powi(7) - 3.0 * x.powi(3) + 1.0
        };
        for x in [0.3, 1.0, 2.0, 2.5, -0.7, -3.2, 41.6, 99.0] {
            let st = LagStencil::new(x * h, h).unwrap();
            assert!((st.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let now = 0.0;
            let value: f64 = st
                .weights
                .iter()
                .enumerate()
                .map(|(i, w)| w * (p((st.first_offset + i as i64) as f64) - p(now)))
                .sum();
            let want = p(-x) - p(now);
            assert!(
                (value - want).abs() < 1e-13 * want.abs().max(1.0),
                "lag {x}: {value} vs {want}"
            );
        }
        assert!(LagStencil::new(101.0 * h, h).is_none());
        assert!(LagStencil::new(f64::NAN, h).is_none());
    }

    #[test]
    fn interpolated_delayed_values_match_the_motion_to_rounding() {
        // docs/physics.md#linear-model, "Evaluating the forcing": on the cruise of a
        // 30 deg/s roll (content w ~ 1 rad/s with the lever arm, w h ~ 5e-4 at 2 kHz)
        // the eight-point rule gives the delayed values to its truncation error (far
        // below rounding). Near t = 6 s the direct evaluation's own floors are the
        // cancellation of f(t - tau) - f(t), 1e-16 |f| / |df| (~2e-13 relative for
        // 1 ms, 2e-10 for 1 µs), and ulp(t) / (2 tau) (4e-13 and 4e-10): the bound is
        // ten times their sum, for each delay and signal (the gyro difference on the
        // cruise is only the Earth rate turning in the body, ~1e-8 rad/s of 0.5: its
        // floor is 1e-8 relative).
        let plan = roll_plan();
        let h = 5e-4;
        for tau in [1e-3, 2.5e-4, -3e-4, 1e-6] {
            let st = LagStencil::new(tau, h).unwrap();
            for k in [12_000u64, 12_345, 12_999] {
                let t = k as f64 * h;
                let now = plan.sensed(t, true, true);
                let nodes: Vec<Sensed> = (0..8)
                    .map(|i| plan.sensed((k as i64 + st.first_offset + i) as f64 * h, true, true))
                    .collect();
                let lag = st.lag(&now, std::array::from_fn(|i| &nodes[i]));
                let d = plan.sensed(t - tau, true, true);
                let direct_f = d.f_axis_mps2 - now.f_axis_mps2;
                let direct_w = d.omega_ib_body_rad_s - now.omega_ib_body_rad_s;
                let ulp_t = f64::EPSILON * t;
                let check = |lag: Vector3<f64>, direct: Vector3<f64>, value: Vector3<f64>| {
                    let floor =
                        f64::EPSILON * value.norm() / direct.norm() + ulp_t / (2.0 * tau.abs());
                    let rel = (lag - direct).norm() / direct.norm();
                    assert!(rel < 10.0 * floor, "tau {tau}, k {k}: {rel:e} vs {floor:e}");
                };
                check(lag.f_axis_mps2, direct_f, now.f_axis_mps2);
                check(lag.omega_ib_body_rad_s, direct_w, now.omega_ib_body_rad_s);
            }
        }
    }

    #[test]
    fn midpoint_weights_are_exact_for_degree_five() {
        let p = |x: f64| 2.0 * x.powi(5) - x.powi(2) + 0.5;
        let f = |x: f64| (Vector3::repeat(p(x)), Vector3::repeat(-p(x)));
        let u: Vec<Forcing> = (-3..3).map(|i| f(f64::from(i) + 0.5)).collect();
        let m = midpoint_forcing(std::array::from_fn(|i| &u[i]));
        assert!((m.0.x - p(0.0)).abs() < 1e-13 && (m.1.y + p(0.0)).abs() < 1e-13);
    }
}
