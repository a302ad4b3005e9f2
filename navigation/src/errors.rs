//! Navigation errors against the table's truth.
//!
//! Conventions (also in the report): velocity and position errors are computed minus
//! true, in ENU; the attitude error `att_err_enu_rad` is the small rotation `phi` with
//! `C_true C_computed^T = exp([phi x])`, i.e. the computed ENU frame is turned by `phi`
//! relative to the true one (docs/physics.md#linear-model); the heading error is its
//! Up component, computed minus true heading (see [`heading_error_rad`]).

use crate::strapdown::NavState;
use nalgebra::{Matrix3, Vector3};
use sins_core::earth;
use sins_core::rotation::rotation_vector_between;
use sinsbench_motion::{Plan, Truth};

/// True navigation quantities of the accelerometer measurement centre at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruePoint {
    pub t_s: f64,
    pub latitude_rad: f64,
    pub longitude_rad: f64,
    pub height_m: f64,
    pub vel_enu_mps: Vector3<f64>,
    pub nav_from_body: Matrix3<f64>,
}

/// The truth of the measurement centre at `t_s`: the site plus the lever arm rotated
/// with the body (latitude and longitude to first order in the offset / radius).
pub fn true_point(plan: &Plan, t_s: f64) -> TruePoint {
    true_point_of(plan, t_s, &plan.truth(t_s))
}

/// [`true_point`] from `tr`, the truth of `plan` at `t_s` already evaluated.
pub fn true_point_of(plan: &Plan, t_s: f64, tr: &Truth) -> TruePoint {
    let p = tr.centre_position_on(&plan.table);
    TruePoint {
        t_s,
        latitude_rad: p.latitude_rad,
        longitude_rad: p.longitude_rad,
        height_m: p.height_m,
        vel_enu_mps: tr.centre_vel_enu_mps,
        nav_from_body: tr.kin.nav_from_body,
    }
}

/// The navigator's initial state: the truth at `t_s` (exact alignment).
pub fn initial_state(truth: &TruePoint) -> NavState {
    NavState {
        t_s: truth.t_s,
        latitude_rad: truth.latitude_rad,
        longitude_rad: truth.longitude_rad,
        height_m: truth.height_m,
        vel_enu_mps: truth.vel_enu_mps,
        nav_from_body: nalgebra::UnitQuaternion::from_matrix(&truth.nav_from_body),
    }
}

/// Errors of one solution against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NavErrors {
    pub t_s: f64,
    pub vel_err_enu_mps: Vector3<f64>,
    pub pos_err_enu_m: Vector3<f64>,
    pub att_err_enu_rad: Vector3<f64>,
    pub heading_err_rad: f64,
}

/// Heading error from the attitude error: the Up component of `phi`. The computed ENU
/// frame is turned counterclockwise (seen from above) by `phi_up`; azimuths count
/// clockwise from North, so every body direction's computed heading is larger by
/// `phi_up`: the heading error, computed minus true, is `+phi_up`.
pub fn heading_error_rad(att_err_enu_rad: &Vector3<f64>) -> f64 {
    att_err_enu_rad.z
}

/// Errors of `nav` against `truth` (both at the same time).
pub fn nav_errors(nav: &NavState, truth: &TruePoint) -> NavErrors {
    nav_errors_at(nav, truth, &Radii::of(truth))
}

/// The radii of curvature at a true position and the cosine of its latitude, as
/// [`nav_errors`] uses them: a caller scoring many solutions at one position (a bench
/// at rest) evaluates them once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Radii {
    latitude_rad: f64,
    height_m: f64,
    r_n: f64,
    r_e: f64,
    cos_lat: f64,
}

impl Radii {
    /// At `truth`'s position.
    pub fn of(truth: &TruePoint) -> Self {
        let lat = truth.latitude_rad;
        Self {
            latitude_rad: lat,
            height_m: truth.height_m,
            r_n: earth::meridian_radius_m(lat) + truth.height_m,
            r_e: earth::prime_vertical_radius_m(lat) + truth.height_m,
            cos_lat: lat.cos(),
        }
    }

    /// These radii if they are for `truth`'s position (the same bits), else new ones.
    pub fn for_point(self, truth: &TruePoint) -> Self {
        if self.latitude_rad.to_bits() == truth.latitude_rad.to_bits()
            && self.height_m.to_bits() == truth.height_m.to_bits()
        {
            self
        } else {
            Self::of(truth)
        }
    }
}

/// [`nav_errors`] with the radii at `truth`'s position (see [`Radii::for_point`]).
pub fn nav_errors_at(nav: &NavState, truth: &TruePoint, radii: &Radii) -> NavErrors {
    let (r_n, r_e) = (radii.r_n, radii.r_e);
    let c_nav = nav.nav_from_body.to_rotation_matrix().into_inner();
    let att = rotation_vector_between(&truth.nav_from_body, &c_nav);
    NavErrors {
        t_s: nav.t_s,
        vel_err_enu_mps: nav.vel_enu_mps - truth.vel_enu_mps,
        pos_err_enu_m: Vector3::new(
            (nav.longitude_rad - truth.longitude_rad) * r_e * radii.cos_lat,
            (nav.latitude_rad - truth.latitude_rad) * r_n,
            nav.height_m - truth.height_m,
        ),
        att_err_enu_rad: att,
        heading_err_rad: heading_error_rad(&att),
    }
}

/// Least-squares line `y = a + b t` over the points pushed, by running sums (O(1)
/// memory); times are taken relative to the first point for conditioning.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineFit {
    t0: Option<f64>,
    n: f64,
    st: f64,
    stt: f64,
    sy: f64,
    sty: f64,
}

impl LineFit {
    pub fn push(&mut self, t: f64, y: f64) {
        let t0 = *self.t0.get_or_insert(t);
        let x = t - t0;
        self.n += 1.0;
        self.st += x;
        self.stt += x * x;
        self.sy += y;
        self.sty += x * y;
    }

    /// Number of points.
    pub fn count(&self) -> usize {
        self.n as usize
    }

    /// The slope `b`, or `None` with fewer than two distinct times.
    pub fn slope(&self) -> Option<f64> {
        let d = self.n * self.stt - self.st * self.st;
        (self.n >= 2.0 && d > 0.0).then(|| (self.n * self.sty - self.st * self.sy) / d)
    }

    /// The fitted line's value at `t`, or `None` with fewer than two distinct times.
    pub fn value_at(&self, t: f64) -> Option<f64> {
        let b = self.slope()?;
        let t0 = self.t0?;
        // The line passes through the centroid of the points.
        let (mean_x, mean_y) = (self.st / self.n, self.sy / self.n);
        Some(mean_y + b * (t - t0 - mean_x))
    }
}

#[cfg(test)]
mod tests {
    use super::LineFit;

    #[test]
    fn a_line_fit_recovers_a_line_and_its_value_anywhere() {
        // y = 3 - 0.5 t sampled on [10, 12]: exact up to rounding (values ~1, 1e-15).
        let mut f = LineFit::default();
        for k in 0..=200 {
            let t = 10.0 + 0.01 * f64::from(k);
            f.push(t, 3.0 - 0.5 * t);
        }
        assert!((f.slope().unwrap() + 0.5).abs() < 1e-12);
        assert!((f.value_at(20.0).unwrap() - (3.0 - 10.0)).abs() < 1e-11);
        let mut one = LineFit::default();
        one.push(1.0, 1.0);
        assert_eq!(one.value_at(2.0), None);
    }
}
