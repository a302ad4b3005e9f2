//! Analytic one-axis motion profiles. Each gives the axis angle (relative to the angle at
//! the segment start), rate and acceleration at any time of the segment in closed form.
//!
//! - [`Profile::Slew`]: rest → raised-cosine acceleration ramp → cruise at a constant
//!   rate → mirrored ramp → rest. Angle, rate and acceleration are continuous (the jerk
//!   is bounded), so it serves n×2π rolls, moves to a stop and constant-rate runs.
//! - [`Profile::Rocking`]: `A(t) sin(w t)` with a smooth amplitude envelope `A`.

use std::f64::consts::{PI, TAU};

/// Angle, rate and acceleration of one gimbal axis.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AxisKin {
    pub angle_rad: f64,
    pub rate_rad_s: f64,
    pub accel_rad_s2: f64,
}

/// A one-axis motion over a segment of known duration, starting at relative angle 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Profile {
    /// The axis holds its angle for `duration_s`.
    Hold { duration_s: f64 },
    /// Acceleration `a(s) = (rate/ramp) (1 - cos(2 pi s/ramp))` for `s` in `[0, ramp]`
    /// (peak `2 rate / ramp`), cruise at `peak_rate_rad_s` (signed) for `cruise_s`,
    /// then the mirror image down to rest. Total angle `rate * (ramp + cruise)`.
    Slew {
        peak_rate_rad_s: f64,
        ramp_s: f64,
        cruise_s: f64,
    },
    /// `angle = amplitude * E(t) * sin(omega t + phase)`, where the envelope `E` rises
    /// as `x - sin(2 pi x)/(2 pi)` (`x = t/ramp`) over `ramp_s`, stays 1, and falls
    /// mirrored over the last `ramp_s`; `ramp_s = 0` means no envelope (E = 1, and the
    /// phase 0: the angle may not jump).
    Rocking {
        amplitude_rad: f64,
        omega_rad_s: f64,
        ramp_s: f64,
        duration_s: f64,
        phase_rad: f64,
    },
}

/// Ramp-up part of a slew at time `s` in `[0, ramp]`: relative angle, rate, acceleration.
#[inline]
fn ramp_up(rate: f64, ramp: f64, s: f64) -> AxisKin {
    let k = rate / ramp;
    // With x = 2 pi s / ramp: sin x = 2 sin(x/2) cos(x/2) and 1 - cos x = 2 sin^2(x/2)
    // (no cancellation at small x), from one sin_cos.
    let (sh, ch) = (PI * s / ramp).sin_cos();
    let sx = 2.0 * sh * ch;
    let one_minus_cos = 2.0 * sh * sh;
    let r = ramp / TAU;
    AxisKin {
        angle_rad: k * (0.5 * s * s - r * r * one_minus_cos),
        rate_rad_s: k * (s - r * sx),
        accel_rad_s2: k * one_minus_cos,
    }
}

/// Envelope of a rocking ramp-up at `x = s/ramp` in `[0, 1]`: (E, dE/ds, d2E/ds2).
#[inline]
fn envelope_up(ramp: f64, s: f64) -> (f64, f64, f64) {
    let x = s / ramp;
    let (sh, ch) = (PI * x).sin_cos();
    let s2 = 2.0 * sh * ch;
    let one_minus_cos = 2.0 * sh * sh;
    (x - s2 / TAU, one_minus_cos / ramp, TAU * s2 / (ramp * ramp))
}

impl Profile {
    /// The part `[t0, t1]` of the profile (s from its start) where the axis moves
    /// steadily: a hold whole, a slew's cruise, a rocking between its amplitude ramps.
    pub fn steady_span_s(&self) -> (f64, f64) {
        match *self {
            Profile::Hold { duration_s } => (0.0, duration_s),
            Profile::Slew {
                ramp_s, cruise_s, ..
            } => (ramp_s, ramp_s + cruise_s),
            Profile::Rocking {
                ramp_s, duration_s, ..
            } => (ramp_s, (duration_s - ramp_s).max(ramp_s)),
        }
    }

    /// Duration of the profile (s).
    #[inline]
    pub fn duration_s(&self) -> f64 {
        match *self {
            Profile::Hold { duration_s } | Profile::Rocking { duration_s, .. } => duration_s,
            Profile::Slew {
                ramp_s, cruise_s, ..
            } => 2.0 * ramp_s + cruise_s,
        }
    }

    /// Angle at the end relative to the start (rad).
    pub fn end_angle_rad(&self) -> f64 {
        match *self {
            Profile::Hold { .. } => 0.0,
            Profile::Slew {
                peak_rate_rad_s,
                ramp_s,
                cruise_s,
            } => peak_rate_rad_s * (ramp_s + cruise_s),
            Profile::Rocking { .. } => self.eval(self.duration_s()).angle_rad,
        }
    }

    /// State at time `s` from the segment start; `s` is clamped to `[0, duration]`.
    #[inline]
    pub fn eval(&self, s: f64) -> AxisKin {
        let s = s.clamp(0.0, self.duration_s());
        match *self {
            Profile::Hold { .. } => AxisKin::default(),
            Profile::Slew {
                peak_rate_rad_s: w,
                ramp_s: tr,
                cruise_s: tc,
            } => {
                if s <= tr {
                    ramp_up(w, tr, s)
                } else if s <= tr + tc {
                    AxisKin {
                        angle_rad: 0.5 * w * tr + w * (s - tr),
                        rate_rad_s: w,
                        accel_rad_s2: 0.0,
                    }
                } else {
                    // Mirror image: angle(T - q) = total - angle_up(q).
                    let q = (2.0 * tr + tc - s).max(0.0);
                    let up = ramp_up(w, tr, q);
                    AxisKin {
                        angle_rad: w * (tr + tc) - up.angle_rad,
                        rate_rad_s: up.rate_rad_s,
                        accel_rad_s2: -up.accel_rad_s2,
                    }
                }
            }
            Profile::Rocking {
                amplitude_rad: a0,
                omega_rad_s: w,
                ramp_s: te,
                duration_s: d,
                phase_rad: phase,
            } => {
                let (e, de, dde) = if te <= 0.0 {
                    (1.0, 0.0, 0.0)
                } else if s < te {
                    envelope_up(te, s)
                } else if s > d - te {
                    let (e, de, dde) = envelope_up(te, d - s);
                    (e, -de, dde)
                } else {
                    (1.0, 0.0, 0.0)
                };
                // Phase 0 evaluates `w s` itself (the same bits as before phases).
                let (sn, cs) = if phase == 0.0 {
                    (w * s).sin_cos()
                } else {
                    (w * s + phase).sin_cos()
                };
                let (a, da, dda) = (a0 * e, a0 * de, a0 * dde);
                AxisKin {
                    angle_rad: a * sn,
                    rate_rad_s: da * sn + a * w * cs,
                    accel_rad_s2: dda * sn + 2.0 * da * w * cs - a * w * w * sn,
                }
            }
        }
    }

    /// Times in `(0, duration)` where a derivative of the motion jumps (phase changes).
    pub fn breakpoints_s(&self) -> Vec<f64> {
        let d = self.duration_s();
        let v = match *self {
            Profile::Hold { .. } => vec![],
            Profile::Slew {
                ramp_s, cruise_s, ..
            } => vec![ramp_s, ramp_s + cruise_s],
            Profile::Rocking { ramp_s, .. } => vec![ramp_s, d - ramp_s],
        };
        v.into_iter().filter(|&t| t > 0.0 && t < d).collect()
    }

    /// An upper bound of the angular frequencies in the motion around time `s` (rad/s),
    /// constant on each phase: the largest rate plus the frequencies of the profile's own
    /// shape there. Quadrature uses it as the time scale of the sensor signals, which are
    /// trigonometric functions of the angle and linear in its derivatives.
    pub fn content_rad_s(&self, s: f64) -> f64 {
        match *self {
            Profile::Hold { .. } => 0.0,
            Profile::Slew {
                peak_rate_rad_s,
                ramp_s,
                cruise_s,
            } => {
                let in_ramp = s < ramp_s || s > ramp_s + cruise_s;
                peak_rate_rad_s.abs() + if in_ramp { TAU / ramp_s } else { 0.0 }
            }
            Profile::Rocking {
                amplitude_rad,
                omega_rad_s,
                ramp_s,
                duration_s,
                ..
            } => {
                let in_ramp = ramp_s > 0.0 && (s < ramp_s || s > duration_s - ramp_s);
                let env = if in_ramp { TAU / ramp_s } else { 0.0 };
                // Carson's rule for sin(A sin wt): content up to (A + 1) w.
                (1.0 + amplitude_rad.abs()) * (omega_rad_s.abs() + env)
            }
        }
    }

    /// Extremes over the profile: (min angle, max angle, max |rate|, max |accel|).
    /// Exact for holds and slews; for rocking the steady part is exact and the envelope
    /// ramps are sampled densely (512 points per ramp and per period).
    pub fn extremes(&self) -> Extremes {
        match *self {
            Profile::Hold { .. } => Extremes::default(),
            Profile::Slew {
                peak_rate_rad_s: w,
                ramp_s,
                ..
            } => {
                let end = self.end_angle_rad();
                Extremes {
                    min_angle_rad: end.min(0.0),
                    max_angle_rad: end.max(0.0),
                    max_rate_rad_s: w.abs(),
                    max_accel_rad_s2: 2.0 * w.abs() / ramp_s,
                }
            }
            Profile::Rocking {
                amplitude_rad: a0,
                omega_rad_s: w,
                ramp_s,
                duration_s,
                ..
            } => {
                let mut ex = Extremes::default();
                let steady = duration_s - 2.0 * ramp_s.max(0.0);
                if steady >= TAU / w.abs() {
                    ex.min_angle_rad = -a0.abs();
                    ex.max_angle_rad = a0.abs();
                    ex.max_rate_rad_s = a0.abs() * w.abs();
                    ex.max_accel_rad_s2 = a0.abs() * w * w;
                }
                let n = (512.0 * (duration_s * w.abs() / TAU).ceil()).min(4e6) as usize;
                let sample = |ex: &mut Extremes, s: f64| ex.include(self.eval(s));
                if ramp_s > 0.0 && steady >= TAU / w.abs() {
                    let m = (512.0 * (ramp_s * w.abs() / TAU + 1.0).ceil()).min(4e6) as usize;
                    for i in 0..=m {
                        let s = ramp_s * i as f64 / m as f64;
                        sample(&mut ex, s);
                        sample(&mut ex, duration_s - s);
                    }
                } else {
                    for i in 0..=n.max(512) {
                        sample(&mut ex, duration_s * i as f64 / n.max(512) as f64);
                    }
                }
                ex
            }
        }
    }
}

/// Extremes of one axis over a profile.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Extremes {
    pub min_angle_rad: f64,
    pub max_angle_rad: f64,
    pub max_rate_rad_s: f64,
    pub max_accel_rad_s2: f64,
}

impl Extremes {
    fn include(&mut self, k: AxisKin) {
        self.min_angle_rad = self.min_angle_rad.min(k.angle_rad);
        self.max_angle_rad = self.max_angle_rad.max(k.angle_rad);
        self.max_rate_rad_s = self.max_rate_rad_s.max(k.rate_rad_s.abs());
        self.max_accel_rad_s2 = self.max_accel_rad_s2.max(k.accel_rad_s2.abs());
    }
}

/// Slew parameters for a rotation by `angle_rad` (signed) with peak rate `rate_rad_s`
/// and peak acceleration `accel_rad_s2` (both positive). Short moves that cannot reach
/// the rate become a pure ramp-up/ramp-down at a lower peak rate.
pub fn slew_for_angle(angle_rad: f64, rate_rad_s: f64, accel_rad_s2: f64) -> Profile {
    let mag = angle_rad.abs();
    let sign = if angle_rad < 0.0 { -1.0 } else { 1.0 };
    if mag == 0.0 {
        return Profile::Hold { duration_s: 0.0 };
    }
    // Ramp of a raised-cosine acceleration reaching `rate`: peak accel 2 rate / ramp.
    let mut rate = rate_rad_s;
    let mut ramp = 2.0 * rate / accel_rad_s2;
    if rate * ramp > mag {
        rate = (mag * accel_rad_s2 / 2.0).sqrt();
        ramp = 2.0 * rate / accel_rad_s2;
    }
    Profile::Slew {
        peak_rate_rad_s: sign * rate,
        ramp_s: ramp,
        cruise_s: (mag / rate - ramp).max(0.0),
    }
}

/// Slew that spins up to `rate_rad_s` (signed), holds it for `cruise_s` and stops.
pub fn slew_for_rate(rate_rad_s: f64, cruise_s: f64, accel_rad_s2: f64) -> Profile {
    Profile::Slew {
        peak_rate_rad_s: rate_rad_s,
        ramp_s: 2.0 * rate_rad_s.abs() / accel_rad_s2,
        cruise_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central difference, used only as a check of the analytic derivatives.
    fn fd(p: &Profile, s: f64, f: impl Fn(AxisKin) -> f64) -> f64 {
        let h = 1e-6;
        (f(p.eval(s + h)) - f(p.eval(s - h))) / (2.0 * h)
    }

    fn profiles() -> Vec<Profile> {
        vec![
            slew_for_angle(TAU, 0.5, 0.5),
            slew_for_angle(-0.3, 1.0, 2.0),
            slew_for_rate(-0.7, 3.0, 1.1),
            Profile::Rocking {
                amplitude_rad: 0.2,
                omega_rad_s: 2.0 * PI * 1.5,
                ramp_s: 1.0,
                duration_s: 6.0,
                phase_rad: 0.0,
            },
            Profile::Rocking {
                amplitude_rad: 0.1,
                omega_rad_s: 2.0 * PI * 2.0,
                ramp_s: 0.5,
                duration_s: 3.0,
                phase_rad: 1.1,
            },
        ]
    }

    #[test]
    fn derivatives_match_finite_differences() {
        // Central differences with h = 1e-6 s have truncation error h^2/6 * f''' (below
        // 1e-10 here) and rounding error eps*|f|/h (~1e-10): a 1e-7 tolerance (relative
        // to the peak value) separates a wrong formula from numerical noise.
        for p in profiles() {
            let ex = p.extremes();
            let d = p.duration_s();
            for i in 1..200 {
                let s = d * i as f64 / 200.0 + 1.234e-5;
                let k = p.eval(s);
                let dr = fd(&p, s, |k| k.angle_rad);
                let da = fd(&p, s, |k| k.rate_rad_s);
                assert!((dr - k.rate_rad_s).abs() < 1e-7 * ex.max_rate_rad_s.max(1.0));
                assert!((da - k.accel_rad_s2).abs() < 1e-7 * ex.max_accel_rad_s2.max(1.0));
            }
        }
    }

    #[test]
    fn motions_start_and_end_at_rest_with_continuous_acceleration() {
        for p in profiles() {
            let d = p.duration_s();
            for s in [0.0, d] {
                let k = p.eval(s);
                assert!(
                    k.rate_rad_s.abs() < 1e-15 && k.accel_rad_s2.abs() < 1e-15,
                    "{p:?}"
                );
            }
            // Continuity at each phase change: values 1e-12 s before and after differ by
            // at most (rate, accel, jerk) x 2e-12 s, below 1e-9 for these motions (jerk
            // < 1e3 rad/s^3), while a jump would be of the size of the quantity itself.
            for b in p.breakpoints_s() {
                let (l, r) = (p.eval(b - 1e-12), p.eval(b + 1e-12));
                assert!((l.angle_rad - r.angle_rad).abs() < 1e-9, "{p:?} at {b}");
                assert!((l.rate_rad_s - r.rate_rad_s).abs() < 1e-9, "{p:?} at {b}");
                assert!(
                    (l.accel_rad_s2 - r.accel_rad_s2).abs() < 1e-9,
                    "{p:?} at {b}"
                );
            }
        }
    }

    #[test]
    fn roll_of_two_pi_returns_to_rest_after_exactly_one_turn() {
        let p = slew_for_angle(TAU, 0.5, 0.25);
        let end = p.eval(p.duration_s());
        // The end angle is rate*(ramp+cruise) with cruise = 2pi/rate - ramp: exact to
        // rounding of a few ulps of 2 pi.
        assert!((end.angle_rad - TAU).abs() < 1e-14);
        assert_eq!(p.extremes().max_accel_rad_s2, 0.25);
        assert!((p.extremes().max_rate_rad_s - 0.5).abs() < 1e-15);
    }

    #[test]
    fn short_move_lowers_its_peak_rate() {
        let p = slew_for_angle(0.01, 1.0, 1.0);
        let ex = p.extremes();
        assert!(ex.max_rate_rad_s < 1.0);
        assert!((ex.max_accel_rad_s2 - 1.0).abs() < 1e-12);
        assert!((p.end_angle_rad() - 0.01).abs() < 1e-16);
    }
}
