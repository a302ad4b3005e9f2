//! The table's motion as its encoders logged it: per gimbal axis, a least-squares cubic
//! spline through the logged angles, kept as the residual from the plan the table ran
//! (docs/physics.md#encoder-truth). A plan carrying a track ([`crate::Plan::with_track`])
//! adds the residual's angle, rate and acceleration to the analytic axis states, so the
//! truth, the sensed signals and the model fit all follow the table as it moved.
//!
//! A uniform cubic B-spline with knot spacing `knot_s` is fitted to the samples of each
//! axis by least squares (banded normal equations, Cholesky). The spline is twice
//! continuously differentiable, so the rate and the acceleration it gives are
//! continuous; an encoder's quantisation (uniform, `lsb / sqrt(12)` rms) is averaged
//! over the samples of neighbouring knot intervals. Outside the logged span the residual
//! stays at its end value with zero rate.

use crate::profile::AxisKin;
use crate::truth::MAX_AXES;

/// At most this many encoder samples per axis (a day at 1 kHz; memory is 8 B each while
/// fitting).
pub const MAX_TRACK_SAMPLES: usize = 100_000_000;
/// At most this many spline coefficients per axis (memory for the banded system).
pub const MAX_TRACK_KNOTS: usize = 10_000_000;

/// Why a track cannot be built from a log.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TrackError {
    #[error("{0}")]
    Input(String),
}

/// The residual motion of every axis: cubic B-spline coefficients on uniform knots.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Plan time of the first knot (s).
    t0_s: f64,
    /// Knot spacing (s).
    knot_s: f64,
    /// Number of knot intervals.
    intervals: usize,
    /// Per axis, `intervals + 3` coefficients (rad).
    coef_rad: Vec<Vec<f64>>,
    /// Bound of the residual's rate (rad/s), over every axis.
    max_rate_rad_s: f64,
    /// Root-mean-square of the samples' residuals from the spline, per axis (rad).
    pub fit_rms_rad: Vec<f64>,
}

/// Uniform cubic B-spline basis at `u` in `[0, 1]`, and its first two derivatives in u.
#[inline]
fn basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let (u2, u3) = (u * u, u * u * u);
    let v = 1.0 - u;
    (
        [
            v * v * v / 6.0,
            (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
            (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
            u3 / 6.0,
        ],
        [
            -0.5 * v * v,
            1.5 * u2 - 2.0 * u,
            -1.5 * u2 + u + 0.5,
            0.5 * u2,
        ],
        [v, 3.0 * u - 2.0, -3.0 * u + 1.0, u],
    )
}

impl Track {
    /// Fits the residuals `residual_rad[j][i]` of axis `j` at plan times `t_s[i]`
    /// (strictly increasing, finite) with knots every `knot_s`. Every knot interval
    /// must hold at least one sample, so `knot_s` must be at least the largest gap
    /// between samples.
    pub fn fit(t_s: &[f64], residual_rad: &[Vec<f64>], knot_s: f64) -> Result<Self, TrackError> {
        let bad = |m: String| Err(TrackError::Input(m));
        let n = t_s.len();
        if n < 4 {
            return bad(format!("{n} encoder samples: at least 4"));
        }
        if n > MAX_TRACK_SAMPLES {
            return bad(format!("{n} encoder samples: at most {MAX_TRACK_SAMPLES}"));
        }
        if residual_rad.is_empty() || residual_rad.len() > MAX_AXES {
            return bad(format!(
                "{} axes: between 1 and {MAX_AXES}",
                residual_rad.len()
            ));
        }
        if residual_rad.iter().any(|r| r.len() != n) {
            return bad("every axis needs one angle per time stamp".into());
        }
        if !(knot_s.is_finite() && knot_s > 0.0) {
            return bad(format!("knot spacing {knot_s} s: must be positive"));
        }
        for (i, w) in t_s.windows(2).enumerate() {
            // Also refuses NaN and infinities (no finite order).
            if !(w[0].is_finite() && w[1].is_finite()) || w[1] <= w[0] {
                return bad(format!(
                    "encoder time stamps must increase: sample {} at {} s follows {} s",
                    i + 2,
                    w[1],
                    w[0]
                ));
            }
            if w[1] - w[0] > knot_s {
                return bad(format!(
                    "a gap of {:.6} s in the encoder log after {} s is longer than the \
                     knot spacing {knot_s} s",
                    w[1] - w[0],
                    w[0]
                ));
            }
        }
        if let Some((j, i)) = residual_rad.iter().enumerate().find_map(|(j, r)| {
            r.iter()
                .position(|a| !a.is_finite() || a.abs() > 1e9)
                .map(|i| (j, i))
        }) {
            return bad(format!(
                "axis {} angle at sample {} is not a finite angle within 1e9 rad",
                j + 1,
                i + 1
            ));
        }
        let (t0, t1) = (t_s[0], t_s[n - 1]);
        let span = t1 - t0;
        let intervals = ((span / knot_s).ceil() as usize).max(1);
        if intervals + 3 > MAX_TRACK_KNOTS {
            return bad(format!(
                "{} knots: at most {MAX_TRACK_KNOTS} (a longer knot spacing)",
                intervals + 3
            ));
        }
        // Knots spread evenly over the span (the spacing is at most `knot_s`).
        let h = span / intervals as f64;
        let m = intervals + 3;
        let locate = |t: f64| -> (usize, f64) {
            let x = ((t - t0) / h).clamp(0.0, intervals as f64);
            let i = (x.floor() as usize).min(intervals - 1);
            (i, x - i as f64)
        };
        let mut coef_rad = Vec::with_capacity(residual_rad.len());
        let mut fit_rms_rad = Vec::with_capacity(residual_rad.len());
        // The normal matrix is the same for every axis: banded, 4 diagonals (lower).
        let mut band = vec![[0.0f64; 4]; m];
        for &t in t_s {
            let (i, u) = locate(t);
            let (b, _, _) = basis(u);
            for p in 0..4 {
                for q in 0..=p {
                    band[i + p][p - q] += b[p] * b[q];
                }
            }
        }
        // A relative ridge of 1e-15 keeps the factorisation safe where an interval
        // holds few samples; it moves the fit by ~1e-13 of the angle, far less than
        // an encoder count.
        let scale = band.iter().map(|r| r[0]).fold(0.0, f64::max);
        for r in band.iter_mut() {
            r[0] += 1e-15 * scale;
        }
        let chol = cholesky_band(band).map_err(TrackError::Input)?;
        for r in residual_rad {
            let mut rhs = vec![0.0; m];
            for (&t, &a) in t_s.iter().zip(r) {
                let (i, u) = locate(t);
                let (b, _, _) = basis(u);
                for p in 0..4 {
                    rhs[i + p] += b[p] * a;
                }
            }
            let c = solve_band(&chol, rhs);
            let mut ss = 0.0;
            for (&t, &a) in t_s.iter().zip(r) {
                let (i, u) = locate(t);
                let (b, _, _) = basis(u);
                let v: f64 = (0..4).map(|p| b[p] * c[i + p]).sum();
                ss += (a - v) * (a - v);
            }
            fit_rms_rad.push((ss / n as f64).sqrt());
            coef_rad.push(c);
        }
        let mut track = Track {
            t0_s: t0,
            knot_s: h,
            intervals,
            coef_rad,
            max_rate_rad_s: 0.0,
            fit_rms_rad,
        };
        // The rate of a cubic spline is a quadratic per interval: bounded by its
        // control differences (convex hull of the derivative's B-spline).
        track.max_rate_rad_s = track
            .coef_rad
            .iter()
            .flat_map(|c| c.windows(2).map(|w| ((w[1] - w[0]) / h).abs()))
            .fold(0.0, f64::max);
        Ok(track)
    }

    /// The residual of axis `j` at plan time `t_s`: angle, rate, acceleration.
    #[inline]
    pub fn eval(&self, j: usize, t_s: f64) -> AxisKin {
        let c = &self.coef_rad[j];
        let x = (t_s - self.t0_s) / self.knot_s;
        let inside = (0.0..=self.intervals as f64).contains(&x);
        let x = x.clamp(0.0, self.intervals as f64);
        let i = (x.floor() as usize).min(self.intervals - 1);
        let (b, db, ddb) = basis(x - i as f64);
        let (mut a, mut r, mut acc) = (0.0, 0.0, 0.0);
        for p in 0..4 {
            a += b[p] * c[i + p];
            r += db[p] * c[i + p];
            acc += ddb[p] * c[i + p];
        }
        if !inside {
            return AxisKin {
                angle_rad: a,
                ..Default::default()
            };
        }
        AxisKin {
            angle_rad: a,
            rate_rad_s: r / self.knot_s,
            accel_rad_s2: acc / (self.knot_s * self.knot_s),
        }
    }

    /// Number of axes.
    pub fn axes(&self) -> usize {
        self.coef_rad.len()
    }

    /// The knot spacing used (s): at most the one asked for.
    pub fn knot_s(&self) -> f64 {
        self.knot_s
    }

    /// The logged span `[first, last]` (plan time, s).
    pub fn span_s(&self) -> (f64, f64) {
        (self.t0_s, self.t0_s + self.knot_s * self.intervals as f64)
    }

    /// A bound of the frequency content the residual adds to the sensor signals
    /// (rad/s): its largest rate and the knots' own frequency.
    pub fn content_rad_s(&self) -> f64 {
        self.max_rate_rad_s + std::f64::consts::TAU / self.knot_s
    }
}

/// Cholesky factor of a symmetric positive definite band matrix with 3 sub-diagonals
/// (`band[i][d]` = A[i][i-d]); the factor in the same layout.
fn cholesky_band(mut band: Vec<[f64; 4]>) -> Result<Vec<[f64; 4]>, String> {
    let m = band.len();
    for i in 0..m {
        for d in (1..4).rev() {
            if d > i {
                continue;
            }
            let k = i - d;
            // L[i][k] = (A[i][k] - sum_{l<k} L[i][l] L[k][l]) / L[k][k]
            let mut s = band[i][d];
            for e in (d + 1)..4 {
                if e > i {
                    break;
                }
                // L[i][l] L[k][l] with l = i - e, so k - l = e - d.
                s -= band[i][e] * band[k][e - d];
            }
            band[i][d] = s / band[k][0];
        }
        let s = band[i][0] - band[i][1..=i.min(3)].iter().map(|l| l * l).sum::<f64>();
        if s.is_nan() || s <= 0.0 {
            return Err(format!(
                "the encoder fit is singular at knot {} (too few samples near it)",
                i + 1
            ));
        }
        band[i][0] = s.sqrt();
    }
    Ok(band)
}

/// Solves `L L^T x = b` with the band factor of [`cholesky_band`].
fn solve_band(l: &[[f64; 4]], mut b: Vec<f64>) -> Vec<f64> {
    let m = l.len();
    for i in 0..m {
        let mut s = b[i];
        for d in 1..4 {
            if d > i {
                break;
            }
            s -= l[i][d] * b[i - d];
        }
        b[i] = s / l[i][0];
    }
    for i in (0..m).rev() {
        let mut s = b[i];
        for d in 1..4 {
            if i + d >= m {
                break;
            }
            s -= l[i + d][d] * b[i + d];
        }
        b[i] = s / l[i][0];
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cubic_is_reproduced_with_its_rate_and_acceleration() {
        // A cubic spline space holds every cubic polynomial: the least-squares fit of
        // exact samples is the polynomial itself, up to the fit's 1e-15 ridge and
        // rounding (1e-12 rad here; the rate and acceleration lose a factor of the
        // knot spacing each).
        let f = |t: f64| 0.3 + 0.2 * t - 0.05 * t * t + 0.01 * t * t * t;
        let ts: Vec<f64> = (0..=1000).map(|i| i as f64 * 0.002).collect();
        let r = vec![ts.iter().map(|&t| f(t)).collect::<Vec<_>>()];
        let tr = Track::fit(&ts, &r, 0.02).unwrap();
        for &t in &[0.0, 0.0131, 0.5, 1.234, 2.0] {
            let k = tr.eval(0, t);
            assert!(
                (k.angle_rad - f(t)).abs() < 1e-12,
                "{t}: {:e}",
                k.angle_rad - f(t)
            );
            assert!((k.rate_rad_s - (0.2 - 0.1 * t + 0.03 * t * t)).abs() < 1e-9);
            assert!((k.accel_rad_s2 - (-0.1 + 0.06 * t)).abs() < 1e-6);
        }
        assert!(tr.fit_rms_rad[0] < 1e-12);
    }

    #[test]
    fn quantisation_is_averaged_down() {
        // A ramp sampled at 500 Hz by an encoder of 1e-4 deg counts, advancing 572.618
        // counts per sample: the fraction (the golden ratio's) makes the rounding
        // errors of consecutive samples spread evenly over a count, uniform with
        // lsb/sqrt(12) rms. (A fraction near a simple ratio makes them a slow sawtooth
        // instead, which any spline follows: docs/physics.md#encoder-truth.) The
        // spline with 20 ms knots averages ~10 samples per interval, so its rms angle
        // error stays below half of a single sample's and its largest below half a
        // count; its rate error below one count per knot interval.
        let lsb = 1e-4f64.to_radians();
        let rate = 572.618_033_988_75 * lsb * 500.0;
        let ts: Vec<f64> = (0..5000).map(|i| i as f64 / 500.0).collect();
        let q: Vec<f64> = ts.iter().map(|&t| (rate * t / lsb).round() * lsb).collect();
        let tr = Track::fit(&ts, &[q], 0.02).unwrap();
        let (mut worst_a, mut worst_r, mut ss) = (0.0f64, 0.0f64, 0.0);
        let n = 2000;
        for i in 0..n {
            let t = 0.5 + i as f64 * 0.004;
            let k = tr.eval(0, t);
            let e = k.angle_rad - rate * t;
            ss += e * e;
            worst_a = worst_a.max(e.abs());
            worst_r = worst_r.max((k.rate_rad_s - rate).abs());
        }
        let rms = (ss / n as f64).sqrt();
        assert!(rms < 0.5 * lsb / 12f64.sqrt(), "{rms}");
        assert!(worst_a < lsb / 2.0, "{worst_a}");
        assert!(worst_r < lsb / 0.02, "{worst_r}");
        // The fit's own residual is the quantisation: lsb/sqrt(12) within 10 %.
        assert!((tr.fit_rms_rad[0] / (lsb / 12f64.sqrt()) - 1.0).abs() < 0.1);
    }

    #[test]
    fn bad_logs_are_refused_with_the_sample_named() {
        let ts = [0.0, 0.1, 0.1, 0.3, 0.4];
        let r = vec![vec![0.0; 5]];
        let e = Track::fit(&ts, &r, 0.2).unwrap_err().to_string();
        assert!(e.contains("sample 3"), "{e}");
        let ts = [0.0, 0.1, 0.2, 0.9, 1.0];
        let e = Track::fit(&ts, &r, 0.2).unwrap_err().to_string();
        assert!(e.contains("gap of 0.7"), "{e}");
        let ts = [0.0, 0.1, 0.2, 0.3, 0.4];
        let e = Track::fit(&ts, &[vec![0.0, 0.0, f64::NAN, 0.0, 0.0]], 0.2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("axis 1 angle at sample 3"), "{e}");
    }
}
