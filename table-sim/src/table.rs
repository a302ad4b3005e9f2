//! The table's geometry: site, gimbal axes, limits, IMU mounting and lever arms.

use nalgebra::{Matrix3, Vector3};
use sins_core::earth;

/// Geodetic site of the bench on WGS-84.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Site {
    pub latitude_rad: f64,
    pub longitude_rad: f64,
    pub height_m: f64,
}

/// Limits of one gimbal axis; `None` means unlimited (an ideal table).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AxisLimits {
    pub max_rate_rad_s: Option<f64>,
    pub max_accel_rad_s2: Option<f64>,
    /// `(min, max)` for an axis with a limited range.
    pub angle_range_rad: Option<(f64, f64)>,
}

/// One gimbal axis.
#[derive(Clone, Debug, PartialEq)]
pub struct GimbalAxis {
    pub name: String,
    /// Unit direction in the parent gimbal's frame (ENU when all angles are zero).
    pub direction_parent: Vector3<f64>,
    pub limits: AxisLimits,
    pub initial_angle_rad: f64,
}

/// A 1-, 2- or 3-axis rate table at a site, with the IMU mounted on its inner gimbal.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub site: Site,
    /// Outer axis first.
    pub axes: Vec<GimbalAxis>,
    /// Mounting: rotation from the IMU body frame to the inner gimbal frame.
    pub inner_from_body: Matrix3<f64>,
    /// Accelerometer measurement centre relative to the axes' intersection (body, m).
    pub lever_arm_body_m: Vector3<f64>,
    /// Per-accelerometer-axis offsets from that centre (size effect), body frame.
    pub accel_axis_offset_body_m: Option<[Vector3<f64>; 3]>,
    /// Normal gravity at the site (m/s^2), cached.
    pub gravity_mps2: f64,
    /// Earth rate in ENU at the site (rad/s), cached.
    pub earth_rate_enu_rad_s: Vector3<f64>,
}

impl Table {
    /// Builds a table; `axes` must already be validated (see [`crate::config`]).
    pub fn new(
        site: Site,
        axes: Vec<GimbalAxis>,
        inner_from_body: Matrix3<f64>,
        lever_arm_body_m: Vector3<f64>,
        accel_axis_offset_body_m: Option<[Vector3<f64>; 3]>,
    ) -> Self {
        Self {
            gravity_mps2: earth::normal_gravity_mps2(site.latitude_rad, site.height_m),
            earth_rate_enu_rad_s: earth::earth_rate_enu_rad_s(site.latitude_rad),
            site,
            axes,
            inner_from_body,
            lever_arm_body_m,
            accel_axis_offset_body_m,
        }
    }

    /// Measurement centre of accelerometer axis `i` (body, m).
    pub fn accel_centre_body_m(&self, i: usize) -> Vector3<f64> {
        match &self.accel_axis_offset_body_m {
            Some(off) => self.lever_arm_body_m + off[i],
            None => self.lever_arm_body_m,
        }
    }

    /// True when every accelerometer axis measures at the same point.
    pub fn single_accel_centre(&self) -> bool {
        self.accel_axis_offset_body_m.is_none()
    }

    /// Minus the normal-gravity vector at a point displaced by `offset_enu_m` from the
    /// site, ENU (m/s^2): vertical `g(lat, h + up)` with its height term, and the
    /// horizontal tilt `g * offset / R` of the plumb line (spherical approximation of the
    /// horizontal gradient, exact to O(offset^2 / R^2)). At the site: `[0, 0, g]`.
    pub fn minus_gravity_enu_mps2(&self, offset_enu_m: &Vector3<f64>) -> Vector3<f64> {
        if *offset_enu_m == Vector3::zeros() {
            return Vector3::new(0.0, 0.0, self.gravity_mps2);
        }
        let lat = self.site.latitude_rad;
        let h = self.site.height_m;
        let g = earth::normal_gravity_mps2(lat, h + offset_enu_m.z);
        let r_e = earth::prime_vertical_radius_m(lat) + h;
        let r_n = earth::meridian_radius_m(lat) + h;
        Vector3::new(g * offset_enu_m.x / r_e, g * offset_enu_m.y / r_n, g)
    }
}
