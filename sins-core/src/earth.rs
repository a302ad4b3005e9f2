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

/// Earth-centred, Earth-fixed coordinates (m) of the geodetic point (`lat_rad`,
/// `lon_rad`, `height_m`) on WGS-84 (docs/physics.md#local-enu):
/// `((N + h) cos lat cos lon, (N + h) cos lat sin lon, (N (1 - e²) + h) sin lat)`.
pub fn ecef_from_geodetic_m(lat_rad: f64, lon_rad: f64, height_m: f64) -> Vector3<f64> {
    let n = prime_vertical_radius_m(lat_rad);
    let (sl, cl) = lat_rad.sin_cos();
    let (so, co) = lon_rad.sin_cos();
    Vector3::new(
        (n + height_m) * cl * co,
        (n + height_m) * cl * so,
        (n * (1.0 - WGS84_E2) + height_m) * sl,
    )
}

/// The geodetic point (latitude, longitude in radians; height in m) of the
/// Earth-centred, Earth-fixed position `ecef_m` (docs/physics.md#local-enu): the
/// latitude by the fixed-point iteration `tan lat = (z + e² N sin lat) / p`, which
/// contracts by about e² per step; iterated until it no longer changes (at most 16
/// steps, 6 reach the last bit near the Earth's surface). The height is taken along
/// whichever of `p` and `z` is better conditioned at that latitude (`p` is the
/// distance from the polar axis).
pub fn geodetic_from_ecef_m(ecef_m: &Vector3<f64>) -> (f64, f64, f64) {
    let (x, y, z) = (ecef_m.x, ecef_m.y, ecef_m.z);
    let p = x.hypot(y);
    let lon = y.atan2(x);
    let mut lat = z.atan2(p * (1.0 - WGS84_E2));
    for _ in 0..16 {
        let n = prime_vertical_radius_m(lat);
        let next = (z + WGS84_E2 * n * lat.sin()).atan2(p);
        let done = next == lat;
        lat = next;
        if done {
            break;
        }
    }
    let n = prime_vertical_radius_m(lat);
    let (sl, cl) = lat.sin_cos();
    let h = if cl.abs() > sl.abs() {
        p / cl - n
    } else {
        z / sl - n * (1.0 - WGS84_E2)
    };
    (lat, lon, h)
}

/// The rotation from Earth-fixed axes to the local east, north and up axes at
/// (`lat_rad`, `lon_rad`): its rows are the east, north and up unit vectors in ECEF.
pub fn enu_from_ecef(lat_rad: f64, lon_rad: f64) -> nalgebra::Matrix3<f64> {
    let (sl, cl) = lat_rad.sin_cos();
    let (so, co) = lon_rad.sin_cos();
    nalgebra::Matrix3::new(-so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl)
}

/// The geodetic point at `enu_m` in the local tangent-plane (east, north, up) frame
/// whose origin is the geodetic point (`lat0_rad`, `lon0_rad`, `h0_m`): exact, through
/// Earth-fixed coordinates (docs/physics.md#local-enu), so an offset of kilometres
/// comes back without the flat-Earth approximation's error.
pub fn geodetic_from_local_enu(
    lat0_rad: f64,
    lon0_rad: f64,
    h0_m: f64,
    enu_m: &Vector3<f64>,
) -> (f64, f64, f64) {
    let origin = ecef_from_geodetic_m(lat0_rad, lon0_rad, h0_m);
    geodetic_from_ecef_m(&(origin + enu_from_ecef(lat0_rad, lon0_rad).transpose() * enu_m))
}

/// The inverse of [`geodetic_from_local_enu`]: the local (east, north, up) coordinates
/// of a geodetic point, about the origin (`lat0_rad`, `lon0_rad`, `h0_m`).
pub fn local_enu_from_geodetic(
    lat0_rad: f64,
    lon0_rad: f64,
    h0_m: f64,
    lat_rad: f64,
    lon_rad: f64,
    height_m: f64,
) -> Vector3<f64> {
    let d = ecef_from_geodetic_m(lat_rad, lon_rad, height_m)
        - ecef_from_geodetic_m(lat0_rad, lon0_rad, h0_m);
    enu_from_ecef(lat0_rad, lon0_rad) * d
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

    #[test]
    fn ecef_reference_points() {
        // docs/physics.md#local-enu, TR8350.2 table 3.1: on the equator at longitude 0
        // the point is (a, 0, 0); at the north pole (0, 0, b). 1e-9 m is the rounding
        // of coordinates of 6.4e6 m.
        let e = ecef_from_geodetic_m(0.0, 0.0, 0.0);
        assert!((e - Vector3::new(WGS84_A_M, 0.0, 0.0)).norm() < 1e-9);
        let n = ecef_from_geodetic_m(deg_to_rad(90.0), 0.3, 10.0);
        assert!((n - Vector3::new(0.0, 0.0, WGS84_B_M + 10.0)).norm() < 1e-9);
        let (lat, _, h) = geodetic_from_ecef_m(&Vector3::new(0.0, 0.0, -WGS84_B_M - 5.0));
        assert_eq!(lat, -std::f64::consts::FRAC_PI_2);
        assert!((h - 5.0).abs() < 1e-9);
    }

    #[test]
    fn local_enu_axes_point_east_north_up() {
        // docs/physics.md#local-enu: 1 m north of a site on the meridian moves the
        // latitude by 1 / (M + h) radians (the meridian radius), 1 m east the longitude
        // by 1 / ((N + h) cos lat). Second-order terms are of 1 m / 6.4e6 m relative:
        // 1e-6 of the step.
        let (lat0, lon0, h0) = (deg_to_rad(55.75), deg_to_rad(37.6), 150.0);
        let (lat, lon, h) = geodetic_from_local_enu(lat0, lon0, h0, &Vector3::new(0.0, 1.0, 0.0));
        let dlat = (lat - lat0) * (meridian_radius_m(lat0) + h0);
        assert!(
            (dlat - 1.0).abs() < 1e-6 && (lon - lon0).abs() < 1e-15,
            "{dlat}"
        );
        assert!(h - h0 > 0.0 && h - h0 < 1e-6);
        let (_, lon, _) = geodetic_from_local_enu(lat0, lon0, h0, &Vector3::new(1.0, 0.0, 0.0));
        let dlon = (lon - lon0) * (prime_vertical_radius_m(lat0) + h0) * lat0.cos();
        assert!((dlon - 1.0).abs() < 1e-6, "{dlon}");
        let (_, _, h) = geodetic_from_local_enu(lat0, lon0, h0, &Vector3::new(0.0, 0.0, 1.0));
        assert!((h - h0 - 1.0).abs() < 1e-9);
    }

    proptest::proptest! {
        /// Geodetic -> ECEF -> geodetic and local ENU -> geodetic -> local ENU are
        /// identities (docs/physics.md#local-enu), to the rounding of Earth-fixed
        /// coordinates of 6.4e6 m: their f64 spacing is 9.3e-10 m, and each way
        /// rounds about ten operations on quantities of that size, so the bound is
        /// 1e-8 m (about 11 spacings). The worst of 2e6 random points in this domain
        /// was 3.2e-9 m (the height); a wrong constant or formula is off by metres.
        #[test]
        fn geodetic_and_local_enu_round_trip(
            lat_deg in -90.0f64..=90.0,
            lon_deg in -180.0f64..180.0,
            h in -1.0e4f64..1.0e5,
            e in -5.0e4f64..5.0e4,
            n in -5.0e4f64..5.0e4,
            u in -1.0e3f64..1.0e3,
        ) {
            let (lat, lon) = (deg_to_rad(lat_deg), deg_to_rad(lon_deg));
            let x = ecef_from_geodetic_m(lat, lon, h);
            let (lat2, lon2, h2) = geodetic_from_ecef_m(&x);
            let back = ecef_from_geodetic_m(lat2, lon2, h2);
            proptest::prop_assert!((back - x).norm() < 1e-8, "{}", (back - x).norm());
            proptest::prop_assert!((h2 - h).abs() < 1e-8, "{} {}", h2, h);
            let enu = Vector3::new(e, n, u);
            let (la, lo, hh) = geodetic_from_local_enu(lat, lon, h, &enu);
            let enu2 = local_enu_from_geodetic(lat, lon, h, la, lo, hh);
            proptest::prop_assert!((enu2 - enu).norm() < 1e-8, "{}", (enu2 - enu).norm());
        }
    }
}
