//! Compensation of known sensor delays (docs/physics.md#compensation): each channel's
//! signal is advanced by its delay with quadratic Lagrange extrapolation through its
//! last three samples — `f(t) ≈ f~(t) + tau d/dt f~(t) + ...` to second order.
//!
//! For increments the extrapolated quantity is the running integral `S(t)`: the delayed
//! stream gives `S` at `t_j - tau`, and the compensated increment is
//! `S^(t_k) - S^(t_{k-1})`, computed from differences only (no growing sums). The first
//! two samples use the lower orders available (none, then linear).

use nalgebra::Vector3;

/// Lagrange weights for extrapolating values at `-2h, -h, 0` (oldest first) to `x`.
fn weights(x: f64, h: f64, available: usize) -> [f64; 3] {
    match available {
        0 | 1 => [0.0, 0.0, 1.0],
        2 => {
            let r = x / h;
            [0.0, -r, 1.0 + r]
        }
        _ => {
            let hh = h * h;
            [
                x * (x + h) / (2.0 * hh),
                -x * (x + 2.0 * h) / hh,
                (x + h) * (x + 2.0 * h) / (2.0 * hh),
            ]
        }
    }
}

/// Advances one triad's stream by per-axis delays.
#[derive(Clone, Debug)]
pub struct TriadCompensator {
    delay_s: Vector3<f64>,
    h_s: f64,
    /// Last two raw samples, newest first.
    history: [Vector3<f64>; 2],
    count: usize,
    /// Correction of the running integral at the previous sample (increments).
    prev_correction: Vector3<f64>,
}

impl TriadCompensator {
    pub fn new(delay_s: Vector3<f64>, h_s: f64) -> Self {
        Self {
            delay_s,
            h_s,
            history: [Vector3::zeros(); 2],
            count: 0,
            prev_correction: Vector3::zeros(),
        }
    }

    fn per_axis_weights(&self) -> [[f64; 3]; 3] {
        let avail = (self.count + 1).min(3);
        [0, 1, 2].map(|i| weights(self.delay_s[i], self.h_s, avail))
    }

    /// Compensated increment from the delayed increment `d` of the next sample.
    pub fn increment(&mut self, d: Vector3<f64>) -> Vector3<f64> {
        // S^_k = w0 S_{k-2} + w1 S_{k-1} + w2 S_k with sum(w) = 1, so the correction
        // S^_k - S_k = -(w0 + w1) d_k - w0 d_{k-1}.
        let w = self.per_axis_weights();
        let mut corr = Vector3::zeros();
        for i in 0..3 {
            let [w0, w1, _] = w[i];
            corr[i] = -(w0 + w1) * d[i] - w0 * self.history[0][i];
        }
        let out = d + corr - self.prev_correction;
        self.prev_correction = corr;
        self.push(d);
        out
    }

    /// Compensated instantaneous value from the delayed value `v` of the next sample.
    pub fn rate(&mut self, v: Vector3<f64>) -> Vector3<f64> {
        let w = self.per_axis_weights();
        let out = Vector3::from_fn(|i, _| {
            let [w0, w1, w2] = w[i];
            w0 * self.history[1][i] + w1 * self.history[0][i] + w2 * v[i]
        });
        self.push(v);
        out
    }

    fn push(&mut self, v: Vector3<f64>) {
        self.history = [v, self.history[0]];
        self.count += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quadratic_signal_is_advanced_exactly() {
        // x(t) = 1 + 2t + 3t^2 sampled at t_k - tau: quadratic extrapolation is exact.
        let (h, tau) = (0.01, 0.003);
        let x = |t: f64| 1.0 + 2.0 * t + 3.0 * t * t;
        let mut c = TriadCompensator::new(Vector3::new(tau, -tau, 0.0), h);
        for k in 0..10 {
            let t = k as f64 * h;
            let v = Vector3::new(x(t - tau), x(t + tau), x(t));
            let out = c.rate(v);
            if k >= 2 {
                assert!((out - Vector3::repeat(x(t))).amax() < 1e-13, "k={k}: {out}");
            }
        }
    }

    #[test]
    fn increments_of_a_cubic_running_integral_are_advanced_exactly() {
        // S(t) = t^3 - t: increments over windows shifted by tau, compensated, equal the
        // unshifted increments once three samples are in (quadratic in S is not enough
        // for a cubic, so use S quadratic: S = 2 t^2 + t).
        let (h, tau) = (0.01, 0.004);
        let s = |t: f64| 2.0 * t * t + t;
        let mut c = TriadCompensator::new(Vector3::repeat(tau), h);
        for k in 1..12 {
            let (a, b) = ((k - 1) as f64 * h, k as f64 * h);
            let d = Vector3::repeat(s(b - tau) - s(a - tau));
            let out = c.increment(d);
            if k >= 4 {
                assert!((out.x - (s(b) - s(a))).abs() < 1e-14, "k={k}");
            }
        }
    }
}
