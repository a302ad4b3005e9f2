//! WGS-84 Earth model: ellipsoid radii, normal gravity, Earth rate.
//!
//! Constants from NIMA TR8350.2 (WGS-84, 3rd ed., 2000), tables 3.1 and 3.4.

use nalgebra::Vector3;

/// Semi-major axis a (m).
pub const WGS84_A_M: f64 = 6_378_137.0;
/// Flattening f.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// Earth's angular rate U (rad/s).
pub const EARTH_RATE_RAD_S: f64 = 7.292_115e-5;
/// Geocentric gravitational constant GM (m^3/s^2).
pub const WGS84_GM_M3_S2: f64 = 3.986_004_418e14;
/// Normal gravity at the equator (m/s^2).
pub const GAMMA_E_MPS2: f64 = 9.780_325_335_9;
/// Normal gravity at the poles (m/s^2).
pub const GAMMA_P_MPS2: f64 = 9.832_184_937_8;

/// Semi-minor axis b (m).
pub const WGS84_B_M: f64 = WGS84_A_M * (1.0 - WGS84_F);
/// First eccentricity squared e^2 = f (2 - f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// Somigliana's constant k = b*gamma_p / (a*gamma_e) - 1.
const SOMIGLIANA_K: f64 = WGS84_B_M * GAMMA_P_MPS2 / (WGS84_A_M * GAMMA_E_MPS2) - 1.0;
/// m = U^2 a^2 b / GM.
const WGS84_M: f64 =
    EARTH_RATE_RAD_S * EARTH_RATE_RAD_S * WGS84_A_M * WGS84_A_M * WGS84_B_M / WGS84_GM_M3_S2;

/// Normal gravity magnitude (m/s^2) at geodetic latitude `lat_rad` and ellipsoidal height
/// `height_m`: Somigliana's closed formula on the ellipsoid with the second-order height
/// correction of TR8350.2 eq. 4-3:
/// `g = g0 * (1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2 / a^2)`.
/// It includes the centrifugal acceleration of the Earth's rotation, so it is what a
/// plumb line at rest feels, and the specific force at rest is `[0, 0, g]` in ENU.
pub fn normal_gravity_mps2(lat_rad: f64, height_m: f64) -> f64 {
    let s2 = lat_rad.sin().powi(2);
    let g0 = GAMMA_E_MPS2 * (1.0 + SOMIGLIANA_K * s2) / (1.0 - WGS84_E2 * s2).sqrt();
    g0 * (1.0 - 2.0 / WGS84_A_M * (1.0 + WGS84_F + WGS84_M - 2.0 * WGS84_F * s2) * height_m
        + 3.0 * height_m * height_m / (WGS84_A_M * WGS84_A_M))
}

/// Meridian radius of curvature M (m).
pub fn meridian_radius_m(lat_rad: f64) -> f64 {
    let d = 1.0 - WGS84_E2 * lat_rad.sin().powi(2);
    WGS84_A_M * (1.0 - WGS84_E2) / (d * d.sqrt())
}

/// Prime-vertical radius of curvature N (m).
pub fn prime_vertical_radius_m(lat_rad: f64) -> f64 {
    WGS84_A_M / (1.0 - WGS84_E2 * lat_rad.sin().powi(2)).sqrt()
}

/// Earth rate in ENU at latitude `lat_rad`: `[0, U cos(lat), U sin(lat)]` (rad/s).
pub fn earth_rate_enu_rad_s(lat_rad: f64) -> Vector3<f64> {
    Vector3::new(
        0.0,
        EARTH_RATE_RAD_S * lat_rad.cos(),
        EARTH_RATE_RAD_S * lat_rad.sin(),
    )
}

/// Schuler period `2 pi sqrt(R/g)` (s) at the site, with R the geometric mean radius.
pub fn schuler_period_s(lat_rad: f64, height_m: f64) -> f64 {
    let r = (meridian_radius_m(lat_rad) * prime_vertical_radius_m(lat_rad)).sqrt() + height_m;
    2.0 * std::f64::consts::PI * (r / normal_gravity_mps2(lat_rad, height_m)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::deg_to_rad;

    #[test]
    fn normal_gravity_reference_values() {
        // TR8350.2 table 3.4: gamma_e and gamma_p are the values on the ellipsoid at the
        // equator and the poles; the closed formula must return them to rounding (1e-12).
        assert!((normal_gravity_mps2(0.0, 0.0) - GAMMA_E_MPS2).abs() < 1e-12);
        assert!((normal_gravity_mps2(deg_to_rad(90.0), 0.0) - GAMMA_P_MPS2).abs() < 1e-12);
        // Independent check: the GRS-80 series g = g_e (1 + 0.0053024 sin^2 - 0.0000058
        // sin^2 2lat) (Moritz, Geodetic Reference System 1980), good to ~1e-6 m/s^2; at
        // 45 deg it must agree with the closed formula within 2e-6.
        let lat = deg_to_rad(45.0);
        let series = GAMMA_E_MPS2
            * (1.0 + 0.005_302_4 * lat.sin().powi(2) - 0.000_005_8 * (2.0 * lat).sin().powi(2));
        assert!((normal_gravity_mps2(lat, 0.0) - series).abs() < 2e-6);
        // Free-air gradient near the surface is about -3.086e-6 s^-2 (TR8350.2 sec. 4);
        // the formula's gradient at 45 deg differs from that round figure by < 1%.
        let grad = (normal_gravity_mps2(deg_to_rad(45.0), 100.0)
            - normal_gravity_mps2(deg_to_rad(45.0), 0.0))
            / 100.0;
        assert!((grad / -3.086e-6 - 1.0).abs() < 0.01, "gradient {grad}");
    }

    #[test]
    fn schuler_period_is_84_4_minutes() {
        // docs/physics.md#linear-model: the Schuler period is 84.4 min. The figure depends on the radius
        // and gravity used (2 pi sqrt(a/g) at the equator gives 84.45 min, the mean
        // radius at 55 deg 84.47 min): 0.1 min covers that choice, while a wrong formula
        // (a factor of 2, a missing square root) is off by minutes.
        let t = schuler_period_s(deg_to_rad(55.0), 0.0);
        assert!((t / 60.0 - 84.4).abs() < 0.1, "{} min", t / 60.0);
    }

    #[test]
    fn earth_rate_magnitude_and_direction() {
        let u = earth_rate_enu_rad_s(deg_to_rad(30.0));
        assert!((u.norm() - EARTH_RATE_RAD_S).abs() < 1e-20);
        assert_eq!(u.x, 0.0);
        assert!((u.z / u.y - deg_to_rad(30.0).tan()).abs() < 1e-14);
    }
}
