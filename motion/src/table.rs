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
    gravity_near_site: GravityNearSite,
    /// `R_N + h` and `(R_E + h) cos(lat)` at the site (m).
    site_radii_m: (f64, f64),
    /// True when `inner_from_body` is the identity (saves a product per evaluation).
    pub(crate) mount_is_identity: bool,
}

/// Normal gravity near the site, with the transcendental parts evaluated once:
/// `g(h) = g_ellipsoid (1 - c1 h + c2 h^2)` (the height term of
/// [`earth::normal_gravity_mps2`]) and the radii of curvature for the plumb-line tilt.
#[derive(Clone, Copy, Debug, PartialEq)]
struct GravityNearSite {
    g_ellipsoid_mps2: f64,
    c1_per_m: f64,
    c2_per_m2: f64,
    inv_east_radius_per_m: f64,
    inv_north_radius_per_m: f64,
}

impl GravityNearSite {
    fn new(site: &Site) -> Self {
        let lat = site.latitude_rad;
        let s2 = lat.sin().powi(2);
        let a = earth::WGS84_A_M;
        let m = earth::EARTH_RATE_RAD_S.powi(2) * a * a * earth::WGS84_B_M / earth::WGS84_GM_M3_S2;
        Self {
            g_ellipsoid_mps2: earth::normal_gravity_mps2(lat, 0.0),
            c1_per_m: 2.0 / a * (1.0 + earth::WGS84_F + m - 2.0 * earth::WGS84_F * s2),
            c2_per_m2: 3.0 / (a * a),
            inv_east_radius_per_m: 1.0 / (earth::prime_vertical_radius_m(lat) + site.height_m),
            inv_north_radius_per_m: 1.0 / (earth::meridian_radius_m(lat) + site.height_m),
        }
    }

    fn at_height(&self, h_m: f64) -> f64 {
        self.g_ellipsoid_mps2 * (1.0 - self.c1_per_m * h_m + self.c2_per_m2 * h_m * h_m)
    }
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
        let gravity_near_site = GravityNearSite::new(&site);
        let r_n = earth::meridian_radius_m(site.latitude_rad) + site.height_m;
        let r_e = earth::prime_vertical_radius_m(site.latitude_rad) + site.height_m;
        Self {
            site_radii_m: (r_n, r_e * site.latitude_rad.cos()),
            gravity_mps2: gravity_near_site.at_height(site.height_m),
            gravity_near_site,
            mount_is_identity: inner_from_body == Matrix3::identity(),
            earth_rate_enu_rad_s: earth::earth_rate_enu_rad_s(site.latitude_rad),
            site,
            axes,
            inner_from_body,
            lever_arm_body_m,
            accel_axis_offset_body_m,
        }
    }

    /// `R_N + h` and `(R_E + h) cos(lat)` at the site (m), evaluated once.
    #[inline]
    pub fn site_radii_m(&self) -> (f64, f64) {
        self.site_radii_m
    }

    /// Measurement centre of accelerometer axis `i` (body, m).
    #[inline]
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
    #[inline]
    pub fn minus_gravity_enu_mps2(&self, offset_enu_m: &Vector3<f64>) -> Vector3<f64> {
        if *offset_enu_m == Vector3::zeros() {
            return Vector3::new(0.0, 0.0, self.gravity_mps2);
        }
        let gs = &self.gravity_near_site;
        let g = gs.at_height(self.site.height_m + offset_enu_m.z);
        Vector3::new(
            g * offset_enu_m.x * gs.inv_east_radius_per_m,
            g * offset_enu_m.y * gs.inv_north_radius_per_m,
            g,
        )
    }
}
