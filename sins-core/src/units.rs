//! Unit conversions for the edges of the system (configs, reports). Inside, radians and SI.

/// Degrees to radians.
pub const fn deg_to_rad(deg: f64) -> f64 {
    deg * (std::f64::consts::PI / 180.0)
}

/// Radians to degrees.
pub const fn rad_to_deg(rad: f64) -> f64 {
    rad * (180.0 / std::f64::consts::PI)
}

/// Seconds per hour.
pub const S_PER_H: f64 = 3600.0;

/// rad/s to deg/h.
pub const fn rad_s_to_deg_h(rate_rad_s: f64) -> f64 {
    rad_to_deg(rate_rad_s) * S_PER_H
}

/// deg/h to rad/s.
pub const fn deg_h_to_rad_s(rate_deg_h: f64) -> f64 {
    deg_to_rad(rate_deg_h) / S_PER_H
}

/// Arc minutes to radians.
pub const fn arcmin_to_rad(arcmin: f64) -> f64 {
    deg_to_rad(arcmin / 60.0)
}

/// Nanoseconds (integer, wire) to seconds.
pub fn ns_to_s(t_ns: i64) -> f64 {
    t_ns as f64 * 1e-9
}

/// Seconds to the nearest nanosecond.
pub fn s_to_ns(t_s: f64) -> i64 {
    (t_s * 1e9).round() as i64
}
