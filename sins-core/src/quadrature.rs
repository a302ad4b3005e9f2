//! Gauss–Legendre quadrature for smooth integrands with a known time scale.
//!
//! The n-point rule on an interval of length `L` has the error
//! `L^(2n+1) (n!)^4 / ((2n+1) ((2n)!)^3) * f^(2n)(xi)` (Abramowitz & Stegun 25.4.30).
//! For an integrand whose content is bounded by the angular frequency `w` (so that
//! `|f^(2n)| <= A w^(2n)` for amplitude `A`), the error relative to `A L` is
//! `c_n (w L)^(2n)`. [`integrate`] picks the fewest nodes (and, for long pieces, the
//! fewest equal sub-pieces) that keep this bound below [`REL_TOL`].
//!
//! The integrand must be smooth on the interval: split at any point where a derivative
//! of the integrand jumps (for example at a motion phase boundary) before calling.

use std::ops::{Add, Mul};
use std::sync::OnceLock;

/// Target relative error bound of [`integrate`] (relative to amplitude × length):
/// ten times below the 1e-12 that the IMU emulator promises, and close to the rounding
/// floor of f64 time stamps (an ulp of t = 100 s is 1.4e-14 s).
pub const REL_TOL: f64 = 1e-13;

/// Largest node count kept in the table.
pub const MAX_NODES: usize = 12;

struct Tables {
    /// `rules[n-1]` holds the n (node, weight) pairs on [-1, 1].
    rules: Vec<Vec<(f64, f64)>>,
    /// `max_wl[n-1]`: the largest `w L` for which n nodes meet [`REL_TOL`].
    max_wl: [f64; MAX_NODES],
}

fn tables() -> &'static Tables {
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(|| {
        let rules = (1..=MAX_NODES).map(legendre_rule).collect();
        let mut max_wl = [0.0; MAX_NODES];
        for (i, m) in max_wl.iter_mut().enumerate() {
            let n = (i + 1) as f64;
            // ln c_n = 4 ln n! - ln(2n+1) - 3 ln (2n)!
            let ln_c =
                4.0 * ln_factorial(i + 1) - (2.0 * n + 1.0).ln() - 3.0 * ln_factorial(2 * (i + 1));
            *m = ((REL_TOL.ln() - ln_c) / (2.0 * n)).exp();
        }
        Tables { rules, max_wl }
    })
}

fn ln_factorial(n: usize) -> f64 {
    (2..=n).map(|k| (k as f64).ln()).sum()
}

/// The n-point Gauss–Legendre rule on [-1, 1], by Newton's iteration on P_n from the
/// Chebyshev-like first guess; nodes and weights to full double precision.
fn legendre_rule(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre_and_derivative(n, x);
            dp = d;
            let dx = p / d;
            x -= dx;
            if dx.abs() < 1e-17 {
                break;
            }
        }
        let (_, d) = legendre_and_derivative(n, x);
        dp = if d.is_finite() { d } else { dp };
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    for k in 2..=n {
        let k = k as f64;
        let p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
        p0 = p1;
        p1 = p2;
    }
    if n == 0 {
        return (1.0, 0.0);
    }
    let n = n as f64;
    (p1, n * (x * p1 - p0) / (x * x - 1.0))
}

/// The n-point rule on [-1, 1] (1 <= n <= [`MAX_NODES`]).
pub fn rule(n: usize) -> &'static [(f64, f64)] {
    &tables().rules[n.clamp(1, MAX_NODES) - 1]
}

/// Node count and number of equal sub-pieces that [`integrate`] uses for a piece of
/// length `len_s` whose integrand has content up to `w_rad_s`.
pub fn plan(w_rad_s: f64, len_s: f64) -> (usize, usize) {
    let wl = (w_rad_s * len_s).abs();
    let t = tables();
    match t.max_wl.iter().position(|&m| wl <= m) {
        Some(i) => (i + 1, 1),
        None => {
            let per = t.max_wl[MAX_NODES - 1];
            (MAX_NODES, (wl / per).ceil() as usize)
        }
    }
}

/// Integral of `f` over `[a, b]`, for an integrand smooth on the interval with
/// frequency content up to `w_rad_s` (see the module docs for the error bound).
pub fn integrate<V, F>(mut f: F, a: f64, b: f64, w_rad_s: f64) -> V
where
    V: Add<Output = V> + Mul<f64, Output = V> + Copy + Default,
    F: FnMut(f64) -> V,
{
    let (n, pieces) = plan(w_rad_s, b - a);
    let nodes = rule(n);
    let h = (b - a) / pieces as f64;
    let mut acc = V::default();
    for p in 0..pieces {
        let lo = a + h * p as f64;
        let (mid, half) = (lo + 0.5 * h, 0.5 * h);
        let mut s = V::default();
        for &(x, w) in nodes {
            s = s + f(mid + half * x) * w;
        }
        acc = acc + s * half;
    }
    acc
}

/// Chebyshev interpolation on an interval, integrated exactly over sub-intervals.
///
/// When several integrals over nearby, overlapping windows are needed (an IMU whose six
/// channels have different delays), one interpolant of the integrand on the union of the
/// windows serves them all. Interpolating at the m Chebyshev points of an interval of
/// length `L` has the error bound `|f - p| <= 2 (L/4)^m max|f^(m)| / m!`; for content up
/// to `w` that is `2 (w L / 4)^m / m!` relative to the amplitude, and the same bound holds
/// for the integral over any sub-window relative to amplitude × window length.
pub mod chebyshev {
    use super::{MAX_NODES, REL_TOL, ln_factorial};
    use std::f64::consts::PI;
    use std::sync::OnceLock;

    /// Nodes and the values-to-coefficients matrix for m points.
    pub struct Rule {
        pub m: usize,
        /// Nodes on [-1, 1]: `cos(pi (j + 1/2) / m)`.
        pub nodes: Vec<f64>,
        /// `coef[n * m + j]`: weight of value j in coefficient n.
        coef: Vec<f64>,
    }

    struct Tables {
        rules: Vec<Rule>,
        max_wl: [f64; MAX_NODES],
    }

    fn tables() -> &'static Tables {
        static T: OnceLock<Tables> = OnceLock::new();
        T.get_or_init(|| {
            let rules = (1..=MAX_NODES)
                .map(|m| {
                    let nodes: Vec<f64> = (0..m)
                        .map(|j| (PI * (j as f64 + 0.5) / m as f64).cos())
                        .collect();
                    let mut coef = vec![0.0; m * m];
                    for n in 0..m {
                        for j in 0..m {
                            let tn = (n as f64 * PI * (j as f64 + 0.5) / m as f64).cos();
                            let scale = if n == 0 { 1.0 } else { 2.0 };
                            coef[n * m + j] = scale * tn / m as f64;
                        }
                    }
                    Rule { m, nodes, coef }
                })
                .collect();
            let mut max_wl = [0.0; MAX_NODES];
            for (i, x) in max_wl.iter_mut().enumerate() {
                let m = (i + 1) as f64;
                // 2 (wL/4)^m / m! <= REL_TOL  <=>  wL <= 4 (REL_TOL m! / 2)^(1/m)
                *x = 4.0 * (((REL_TOL / 2.0).ln() + ln_factorial(i + 1)) / m).exp();
            }
            Tables { rules, max_wl }
        })
    }

    /// The m-point rule (1 <= m <= [`MAX_NODES`]).
    pub fn rule(m: usize) -> &'static Rule {
        &tables().rules[m.clamp(1, MAX_NODES) - 1]
    }

    /// Fewest points that meet [`REL_TOL`] on an interval of length `len_s` with content
    /// up to `w_rad_s`, or `None` if more than [`MAX_NODES`] would be needed.
    pub fn points_for(w_rad_s: f64, len_s: f64) -> Option<usize> {
        let wl = (w_rad_s * len_s).abs();
        tables().max_wl.iter().position(|&m| wl <= m).map(|i| i + 1)
    }

    /// Chebyshev coefficients of the interpolant of `N`-vector values at the rule's nodes,
    /// written to `out[..m]`.
    pub fn coefficients_into<const N: usize>(
        rule: &Rule,
        values: &[[f64; N]],
        out: &mut [[f64; N]],
    ) {
        let m = rule.m;
        for (n, c) in out.iter_mut().enumerate().take(m) {
            *c = [0.0; N];
            for (j, v) in values.iter().enumerate().take(m) {
                let w = rule.coef[n * m + j];
                for (ci, vi) in c.iter_mut().zip(v) {
                    *ci += w * vi;
                }
            }
        }
    }

    /// [`coefficients_into`] returning a vector.
    pub fn coefficients<const N: usize>(rule: &Rule, values: &[[f64; N]]) -> Vec<[f64; N]> {
        let mut out = vec![[0.0; N]; rule.m];
        coefficients_into(rule, values, &mut out);
        out
    }

    /// `RECIP[k] = 1/k` (k >= 1), for the antiderivative weights.
    const RECIP: [f64; MAX_NODES + 2] = {
        let mut r = [0.0; MAX_NODES + 2];
        let mut k = 1;
        while k < MAX_NODES + 2 {
            r[k] = 1.0 / k as f64;
            k += 1;
        }
        r
    };

    /// Weights `d_n = A_n(beta) - A_n(alpha)` with `A_n` an antiderivative of `T_n`
    /// (`A_0 = x`, `A_1 = x^2/2`, `A_n = (T_{n+1}/(n+1) - T_{n-1}/(n-1))/2`), so that
    /// the integral over `[alpha, beta]` of `sum c_n T_n` is `sum c_n d_n`. Written to
    /// `out[..m]`.
    #[inline]
    pub fn window_weights(m: usize, alpha: f64, beta: f64, out: &mut [f64]) {
        out[0] = beta - alpha;
        if m == 1 {
            return;
        }
        out[1] = 0.5 * (beta * beta - alpha * alpha);
        // D[k] = T_k(beta) - T_k(alpha) for k = 0..=m, by the three-term recurrence.
        let mut d = [0.0; MAX_NODES + 2];
        let (mut a0, mut a1, mut b0, mut b1) = (1.0, alpha, 1.0, beta);
        d[1] = beta - alpha;
        for dk in d.iter_mut().take(m + 1).skip(2) {
            let (a2, b2) = (2.0 * alpha * a1 - a0, 2.0 * beta * b1 - b0);
            *dk = b2 - a2;
            (a0, a1, b0, b1) = (a1, a2, b1, b2);
        }
        for n in 2..m {
            out[n] = 0.5 * (d[n + 1] * RECIP[n + 1] - d[n - 1] * RECIP[n - 1]);
        }
    }

    /// Integral over `[alpha, beta]` (in the rule's coordinate on [-1, 1]) of the
    /// interpolant with coefficients `coef`, in that coordinate (multiply by L/2).
    pub fn integral<const N: usize>(coef: &[[f64; N]], alpha: f64, beta: f64) -> [f64; N] {
        let m = coef.len();
        let mut d = [0.0; MAX_NODES];
        window_weights(m, alpha, beta, &mut d);
        let mut out = [0.0; N];
        for (c, dn) in coef.iter().zip(&d) {
            for (o, ci) in out.iter_mut().zip(c) {
                *o += ci * dn;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_integrate_polynomials_exactly() {
        // An n-point Gauss rule is exact for degree 2n-1: check x^(2n-2) and x^(2n-1)
        // on [-1, 1] (exact integrals 2/(2n-1) and 0) to rounding (1e-14).
        for n in 1..=MAX_NODES {
            let d = 2 * n - 2;
            let even: f64 = rule(n).iter().map(|&(x, w)| w * x.powi(d as i32)).sum();
            let odd: f64 = rule(n).iter().map(|&(x, w)| w * x.powi(d as i32 + 1)).sum();
            assert!(
                (even - 2.0 / (d as f64 + 1.0)).abs() < 1e-14,
                "n={n}: {even}"
            );
            assert!(odd.abs() < 1e-14, "n={n}: {odd}");
        }
    }

    #[test]
    fn sinusoid_to_full_precision_at_any_length() {
        // int_a^b cos(w t) dt = 2 cos(w (a+b)/2) sin(w (b-a)/2) / w exactly (written so
        // that the reference has no cancellation). Both sides evaluate cos at arguments
        // w t rounded to eps * w * t, which bounds any f64 evaluation of this integrand;
        // the tolerance is that rounding plus 10 * REL_TOL, relative to the amplitude
        // times the length.
        let w = 2.0 * std::f64::consts::PI * 100.0;
        let a = 0.3;
        for &len in &[1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0] {
            let b = a + len;
            // The interval actually integrated (a + len rounds).
            let len = b - a;
            let got: f64 = integrate(|t: f64| (w * t).cos(), a, b, w);
            let exact = 2.0 * (w * (a + 0.5 * len)).cos() * (0.5 * w * len).sin() / w;
            let tol = (10.0 * REL_TOL + 4.0 * f64::EPSILON * w * b) * len;
            assert!((got - exact).abs() < tol, "L={len}: {got} vs {exact}");
        }
    }

    #[test]
    fn chebyshev_interpolant_integrates_sub_windows() {
        // f = cos(w t) on [a, a + L]; integrals over three sub-windows against the exact
        // 2 cos(w mid) sin(w half)/w. The bound 2 (wL/4)^m/m! <= REL_TOL is relative to
        // amplitude x window length; rounding adds ~1e-16. Tolerance: 2 REL_TOL x window.
        let w = 40.0;
        let (a, len) = (1.7, 2.5e-3);
        let m = chebyshev::points_for(w, len).unwrap();
        let rule = chebyshev::rule(m);
        let vals: Vec<[f64; 1]> = rule
            .nodes
            .iter()
            .map(|x| [(w * (a + 0.5 * len * (1.0 + x))).cos()])
            .collect();
        let coef = chebyshev::coefficients(rule, &vals);
        for (lo, hi) in [
            (a, a + 1e-3),
            (a + 0.4e-3, a + 1.4e-3),
            (a + 1.5e-3, a + len),
        ] {
            let to_x = |t: f64| 2.0 * (t - a) / len - 1.0;
            let got = chebyshev::integral(&coef, to_x(lo), to_x(hi))[0] * 0.5 * len;
            let exact = 2.0 * (w * 0.5 * (lo + hi)).cos() * (0.5 * w * (hi - lo)).sin() / w;
            let tol = 2.0 * REL_TOL * (hi - lo) + 1e-18;
            assert!((got - exact).abs() < tol, "m={m}: {got} vs {exact}");
        }
        // Too few points must fail the same check (the test can fail): with m - 2
        // points the sub-window integral is off by more than the tolerance.
        let rule = chebyshev::rule(m - 2);
        let vals: Vec<[f64; 1]> = rule
            .nodes
            .iter()
            .map(|x| [(w * (a + 0.5 * len * (1.0 + x))).cos()])
            .collect();
        let coef = chebyshev::coefficients(rule, &vals);
        let (lo, hi) = (a, a + 1e-3);
        let to_x = |t: f64| 2.0 * (t - a) / len - 1.0;
        let got = chebyshev::integral(&coef, to_x(lo), to_x(hi))[0] * 0.5 * len;
        let exact = 2.0 * (w * 0.5 * (lo + hi)).cos() * (0.5 * w * (hi - lo)).sin() / w;
        assert!((got - exact).abs() > 2.0 * REL_TOL * (hi - lo));
    }

    #[test]
    fn plan_uses_few_nodes_for_slow_content() {
        // A 1 rad/s integrand over 1 ms: w L = 1e-3 needs two nodes for 1e-15.
        assert_eq!(plan(1.0, 1e-3), (2, 1));
        assert!(plan(1e4, 1.0).1 > 1);
    }
}
