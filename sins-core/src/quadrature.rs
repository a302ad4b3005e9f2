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

/// Target relative error bound of [`integrate`] (relative to amplitude × length).
pub const REL_TOL: f64 = 1e-15;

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
            let ln_c = 4.0 * ln_factorial(i + 1)
                - (2.0 * n + 1.0).ln()
                - 3.0 * ln_factorial(2 * (i + 1));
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
            assert!((even - 2.0 / (d as f64 + 1.0)).abs() < 1e-14, "n={n}: {even}");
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
    fn plan_uses_few_nodes_for_slow_content() {
        // A 1 rad/s integrand over 1 ms: w L = 1e-3 needs two nodes for 1e-15.
        assert_eq!(plan(1.0, 1e-3), (2, 1));
        assert!(plan(1e4, 1.0).1 > 1);
    }
}
