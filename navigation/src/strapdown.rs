//! Full nonlinear strapdown mechanization in the local-level ENU frame on WGS-84.
//!
//! Per IMU interval `h` (increments `dtheta`, `dv` over `[t_{k-1}, t_k]`):
//! - attitude: `q_k = q(-zeta) ⊗ q_{k-1} ⊗ q(phi)`, with the body rotation vector from
//!   the two-sample ("one-plus-previous") coning algorithm
//!   `phi = dtheta_k + dtheta_{k-1} x dtheta_k / 12`, and the nav-frame rotation
//!   `zeta = (u_enu + rho) h` (Earth rate and transport rate at mid-step);
//! - velocity: the body-frame specific-force increment with rotation compensation to
//!   second order and two-sample sculling,
//!   `dv_b = dv + dtheta x dv / 2 + dtheta x (dtheta x dv) / 6
//!          + (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12`,
//!   rotated to ENU with the first-order nav-frame rotation `(I - [zeta x]/2) C_{k-1}`,
//!   plus `(g_enu - (2 u + rho) x v) h` at mid-step (normal gravity with height term);
//! - position: trapezoidal (second order) in latitude, longitude and height.
//!
//! The `dtheta x (dtheta x dv) / 6` term is the second-order part of the body rotation
//! over the interval; without it a roll at rate w leaves a velocity error growing as
//! `w^2 h^2 g t / 12` (2.6e-6 m/s per 2π roll at 30 deg/s, 1 kHz), with it the residual
//! is third order (`w^3 h^3 g t / 24`).
//!
//! Instantaneous rates are turned into increments of the same order first (three-point
//! rule, error O(h^4) per interval) and go through the same update.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use sins_core::earth::{self, EARTH_RATE_RAD_S};

/// Position, velocity and attitude of the navigation solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavState {
    pub t_s: f64,
    pub latitude_rad: f64,
    pub longitude_rad: f64,
    pub height_m: f64,
    pub vel_enu_mps: Vector3<f64>,
    pub nav_from_body: UnitQuaternion<f64>,
}

/// How the vertical channel is handled (it is unstable in free inertial navigation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VerticalChannel {
    /// Height and vertical velocity held at the reference (a bench at a known height).
    Held,
    /// Second-order damping towards the reference height:
    /// `h' = v_up - k1 (h - h_ref)`, `v_up' = ... - k2 (h - h_ref)`.
    Damped { k1_per_s: f64, k2_per_s2: f64 },
    /// Free inertial vertical channel.
    Free,
}

impl VerticalChannel {
    /// Critically damped gains for a time constant `tau_s`: k1 = 2/tau, k2 = 1/tau^2.
    pub fn damped_with_time_constant(tau_s: f64) -> Self {
        VerticalChannel::Damped {
            k1_per_s: 2.0 / tau_s,
            k2_per_s2: 1.0 / (tau_s * tau_s),
        }
    }

    /// Name used in reports.
    pub fn name(&self) -> &'static str {
        match self {
            VerticalChannel::Held => "held",
            VerticalChannel::Damped { .. } => "damped",
            VerticalChannel::Free => "free",
        }
    }
}

/// Mechanization options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrapdownOptions {
    pub vertical: VerticalChannel,
    /// Reference height for the held or damped vertical channel (m).
    pub reference_height_m: f64,
    /// Two-sample coning correction on (the default).
    pub coning: bool,
    /// Rotation (second order) and two-sample sculling compensation on (the default).
    pub sculling: bool,
}

/// `q(v)`: the unit quaternion of the rotation vector `v`, with a series for small
/// angles (exact to rounding below 1e-2 rad).
#[inline]
pub fn quat_from_rotation_vector(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    let a2 = v.norm_squared();
    let (c, k) = if a2 < 1e-4 {
        // cos(a/2) and sin(a/2)/a to O(a^8): terms below 1e-20 at a = 1e-2.
        (
            1.0 - a2 / 8.0 + a2 * a2 / 384.0 - a2 * a2 * a2 / 46080.0,
            0.5 - a2 / 48.0 + a2 * a2 / 3840.0 - a2 * a2 * a2 / 645120.0,
        )
    } else {
        let a = a2.sqrt();
        let (s, c) = (0.5 * a).sin_cos();
        (c, s / a)
    };
    UnitQuaternion::new_unchecked(Quaternion::new(c, k * v.x, k * v.y, k * v.z))
}

/// The strapdown navigator.
#[derive(Clone, Debug)]
pub struct Strapdown {
    state: NavState,
    options: StrapdownOptions,
    prev_dtheta: Option<Vector3<f64>>,
    prev_dv: Option<Vector3<f64>>,
    prev_rates: [Option<(Vector3<f64>, Vector3<f64>)>; 2],
    /// Vertical velocity of the damped channel's state (unused when held).
    prev_vel_enu: Vector3<f64>,
}

impl Strapdown {
    /// A navigator starting from `initial` (exact alignment on the bench).
    pub fn new(initial: NavState, options: StrapdownOptions) -> Self {
        Self {
            prev_vel_enu: initial.vel_enu_mps,
            state: initial,
            options,
            prev_dtheta: None,
            prev_dv: None,
            prev_rates: [None, None],
        }
    }

    /// Current solution.
    pub fn state(&self) -> &NavState {
        &self.state
    }

    /// Options.
    pub fn options(&self) -> &StrapdownOptions {
        &self.options
    }

    /// One update from increments over an interval `h_s` ending at `t_end_s`.
    pub fn step_increments(
        &mut self,
        t_end_s: f64,
        dtheta: Vector3<f64>,
        dv: Vector3<f64>,
        h_s: f64,
    ) -> &NavState {
        let s = self.state;
        let opt = self.options;
        // Earth and frame rates at mid-step (velocity extrapolated half a step).
        let v_mid = s.vel_enu_mps + 0.5 * (s.vel_enu_mps - self.prev_vel_enu);
        let (sin_lat, cos_lat) = s.latitude_rad.sin_cos();
        let e2s = 1.0 - earth::WGS84_E2 * sin_lat * sin_lat;
        let r_east = earth::WGS84_A_M / e2s.sqrt() + s.height_m;
        let r_north = earth::WGS84_A_M * (1.0 - earth::WGS84_E2) / (e2s * e2s.sqrt()) + s.height_m;
        let u = Vector3::new(0.0, EARTH_RATE_RAD_S * cos_lat, EARTH_RATE_RAD_S * sin_lat);
        let rho = Vector3::new(
            -v_mid.y / r_north,
            v_mid.x / r_east,
            v_mid.x * sin_lat / (cos_lat * r_east),
        );
        let zeta = (u + rho) * h_s;

        // Body rotation vector with two-sample coning.
        let mut phi = dtheta;
        if opt.coning
            && let Some(p) = self.prev_dtheta
        {
            phi += p.cross(&dtheta) / 12.0;
        }
        // Specific-force increment in the body frame at t_{k-1}.
        let mut dv_b = dv;
        if opt.sculling {
            let tx = dtheta.cross(&dv);
            dv_b += 0.5 * tx + dtheta.cross(&tx) / 6.0;
            if let (Some(pt), Some(pv)) = (self.prev_dtheta, self.prev_dv) {
                dv_b += (pt.cross(&dv) + pv.cross(&dtheta)) / 12.0;
            }
        }
        let dv_sf = s.nav_from_body * dv_b;
        let dv_sf = dv_sf - 0.5 * zeta.cross(&dv_sf);
        let g = earth::normal_gravity_mps2(s.latitude_rad, s.height_m);
        let coriolis = (2.0 * u + rho).cross(&v_mid);
        let mut vel = s.vel_enu_mps + dv_sf + (Vector3::new(0.0, 0.0, -g) - coriolis) * h_s;

        // Attitude: nav-frame rotation on the left, body rotation on the right.
        let q =
            quat_from_rotation_vector(&(-zeta)) * s.nav_from_body * quat_from_rotation_vector(&phi);
        let q = UnitQuaternion::new_normalize(q.into_inner());

        // Vertical channel and position (trapezoidal).
        let mut height = s.height_m;
        match opt.vertical {
            VerticalChannel::Held => {
                vel.z = 0.0;
                height = opt.reference_height_m;
            }
            VerticalChannel::Damped {
                k1_per_s,
                k2_per_s2,
            } => {
                let dh = s.height_m - opt.reference_height_m;
                vel.z -= k2_per_s2 * dh * h_s;
                height += (0.5 * (s.vel_enu_mps.z + vel.z) - k1_per_s * dh) * h_s;
            }
            VerticalChannel::Free => {
                height += 0.5 * (s.vel_enu_mps.z + vel.z) * h_s;
            }
        }
        let v_avg = 0.5 * (s.vel_enu_mps + vel);
        let lat = s.latitude_rad + v_avg.y / r_north * h_s;
        let lon = s.longitude_rad + v_avg.x / (r_east * cos_lat) * h_s;

        self.prev_vel_enu = s.vel_enu_mps;
        self.prev_dtheta = Some(dtheta);
        self.prev_dv = Some(dv);
        self.state = NavState {
            t_s: t_end_s,
            latitude_rad: lat,
            longitude_rad: lon,
            height_m: height,
            vel_enu_mps: vel,
            nav_from_body: q,
        };
        &self.state
    }

    /// One update from instantaneous rates at `t_s` (the end of the interval `h_s`):
    /// the interval's increments come from the three-point rule
    /// `int_{t-h}^{t} x = h (5 x_k + 8 x_{k-1} - x_{k-2}) / 12` (trapezoid for the second
    /// sample, and the first sample only starts the stream).
    pub fn step_rates(
        &mut self,
        t_s: f64,
        omega: Vector3<f64>,
        f: Vector3<f64>,
        h_s: f64,
    ) -> Option<&NavState> {
        let out = match self.prev_rates {
            [None, _] => None,
            [Some((w1, f1)), None] => Some(((w1 + omega) * 0.5 * h_s, (f1 + f) * 0.5 * h_s)),
            [Some((w1, f1)), Some((w2, f2))] => Some((
                (5.0 * omega + 8.0 * w1 - w2) * (h_s / 12.0),
                (5.0 * f + 8.0 * f1 - f2) * (h_s / 12.0),
            )),
        };
        self.prev_rates = [Some((omega, f)), self.prev_rates[0]];
        match out {
            None => {
                self.state.t_s = t_s;
                None
            }
            Some((dtheta, dv)) => Some(self.step_increments(t_s, dtheta, dv, h_s)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_angle_series_matches_the_trig_form() {
        // Both branches agree at the switch (1e-2 rad) to rounding.
        let v = Vector3::new(0.006, -0.007, 0.004);
        let q = quat_from_rotation_vector(&v);
        let r = UnitQuaternion::from_scaled_axis(v);
        assert!((q.into_inner() - r.into_inner()).norm() < 1e-17);
    }
}
