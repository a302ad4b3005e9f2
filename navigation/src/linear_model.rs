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

use nalgebra::{SVector, Vector3};
use sins_core::earth::{self, EARTH_RATE_RAD_S};
use sinsbench_motion::Plan;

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
    let now = plan.truth(t_s);
    let mut df_b = Vector3::zeros();
    let mut nu_b = Vector3::zeros();
    for i in 0..3 {
        if accel_delay_s[i] != 0.0 {
            df_b[i] = plan.truth(t_s - accel_delay_s[i]).f_axis_mps2[i] - now.f_axis_mps2[i];
        }
        if gyro_delay_s[i] != 0.0 {
            nu_b[i] = plan.truth(t_s - gyro_delay_s[i]).omega_ib_body_rad_s[i]
                - now.omega_ib_body_rad_s[i];
        }
    }
    let c = now.kin.nav_from_body;
    (c * df_b, c * nu_b)
}

/// The 7-state model at a site.
#[derive(Clone, Debug)]
pub struct LinearErrorModel {
    x: State,
    g: f64,
    r_east: f64,
    r_north: f64,
    lat: f64,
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
            lat: site.latitude_rad,
            u: plan.table.earth_rate_enu_rad_s,
        }
    }

    fn derivative(&self, x: &State, (df, nu): &Forcing) -> State {
        let two_u_s = 2.0 * EARTH_RATE_RAD_S * self.lat.sin();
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

    /// Predicted velocity error (ENU; vertical held, so 0).
    pub fn vel_err_enu_mps(&self) -> Vector3<f64> {
        Vector3::new(self.x[2], self.x[3], 0.0)
    }

    /// Predicted position error (ENU).
    pub fn pos_err_enu_m(&self) -> Vector3<f64> {
        Vector3::new(self.x[0], self.x[1], 0.0)
    }

    /// Predicted attitude error against the true ENU frame, `psi + dtheta`.
    pub fn att_err_enu_rad(&self) -> Vector3<f64> {
        let (de, dn) = (self.x[0], self.x[1]);
        Vector3::new(
            self.x[4] - dn / self.r_north,
            self.x[5] + de / self.r_east,
            self.x[6] + de * self.lat.tan() / self.r_east,
        )
    }
}
