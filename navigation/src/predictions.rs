//! Closed-form predictions of docs/physics.md for short manoeuvres on a bench at rest, and
//! the three-roll delay estimator.

use nalgebra::{Matrix3, Vector3};
use sins_core::rotation::skew;
use sinsbench_motion::plan::{Plan, SegmentKind};

/// Velocity change (ENU, m/s) over a rotation by `angle_rad` about the fixed ENU axis
/// `axis_enu` starting from attitude `nav_from_body0`, caused by accelerometer delays
/// `tau_a_s` and gyro delays `tau_g_s` (per instrument axis), with the measurement
/// centre at the axes' intersection and Schuler/Earth-rate terms neglected
/// (docs/physics.md#roll-step, paper eqs. 12–17, and "Gyro delay
/// relative to accelerometers", eqs. 18–25).
///
/// Accelerometers: `Delta f_p = -T_a d/dt f_p = T_a (omega_p x f_p)` integrates to
/// `dV = C0 [int_0^G R T_a R^T dgamma] (a_p x f_p0)`, where `R(gamma)` turns about the
/// body axis `a_p = C0^T a` and `R T R^T` is a trigonometric polynomial of degree 2 in
/// gamma (integrated exactly below); equal delays give `tau_a G (a x f)`, and the
/// unequal-delay case gives the `sin(2 gamma)` term of docs/physics.md#unequal-delays.
/// Gyros: the attitude lags by `T_g omega`, which with `-psi x f` gives
/// `-(a_p^T T_g a_p) G (a x f)`; exact when the axis is an instrument axis (only
/// `tau_g_k` enters), otherwise its along-axis part.
pub fn rotation_velocity_change(
    nav_from_body0: &Matrix3<f64>,
    axis_enu: &Vector3<f64>,
    angle_rad: f64,
    gravity_mps2: f64,
    tau_a_s: &[f64; 3],
    tau_g_s: &[f64; 3],
) -> Vector3<f64> {
    let a_n = axis_enu.normalize();
    let f_n = Vector3::new(0.0, 0.0, gravity_mps2);
    let a = nav_from_body0.transpose() * a_n;
    let f0 = nav_from_body0.transpose() * f_n;
    let t = Matrix3::from_diagonal(&Vector3::from(*tau_a_s));
    let p = a * a.transpose();
    let q = Matrix3::identity() - p;
    let k = skew(&a);
    let g = angle_rad;
    let (sg, cg) = g.sin_cos();
    let (i1, ic, is) = (g, sg, 1.0 - cg);
    let (icc, iss, ics) = (
        g / 2.0 + (2.0 * g).sin() / 4.0,
        g / 2.0 - (2.0 * g).sin() / 4.0,
        sg * sg / 2.0,
    );
    // R T R^T with R = P + cos Q + sin K, R^T = P + cos Q - sin K.
    let m = p * t * p * i1
        + (p * t * q + q * t * p) * ic
        + (k * t * p - p * t * k) * is
        + q * t * q * icc
        - k * t * k * iss
        + (k * t * q - q * t * k) * ics;
    let dv_accel = nav_from_body0 * (m * a.cross(&f0));
    let tau_g_axis = a.dot(&(Matrix3::from_diagonal(&Vector3::from(*tau_g_s)) * a));
    let dv_gyro = -tau_g_axis * angle_rad * a_n.cross(&f_n);
    dv_accel + dv_gyro
}

/// The closed-form velocity change of segment `index` of `plan`, when it rotates one axis
/// (roll, rotate, move_to, constant_rate); `None` for other kinds.
pub fn segment_velocity_change(
    plan: &Plan,
    index: usize,
    tau_a_s: &[f64; 3],
    tau_g_s: &[f64; 3],
) -> Option<Vector3<f64>> {
    let seg = plan.segments.get(index)?;
    if !matches!(
        seg.kind,
        SegmentKind::Roll | SegmentKind::Rotate | SegmentKind::MoveTo | SegmentKind::ConstantRate
    ) {
        return None;
    }
    let moving: Vec<usize> = (0..seg.profiles.len())
        .filter(|&j| seg.profiles[j].end_angle_rad() != 0.0)
        .collect();
    let [j] = moving[..] else { return None };
    let kin = plan.kinematics(seg.start_s);
    // The axis' ENU direction: the outer gimbals' rotation applied to its direction in
    // the parent frame (fixed while the outer gimbals hold).
    let mut nav_from_parent = Matrix3::identity();
    for (a, k) in plan.table.axes.iter().zip(kin.axis.iter()).take(j) {
        nav_from_parent *= sins_core::rotation::about_axis(&a.direction_parent, k.angle_rad);
    }
    let axis = nav_from_parent * plan.table.axes[j].direction_parent;
    Some(rotation_velocity_change(
        &kin.nav_from_body,
        &axis,
        seg.profiles[j].end_angle_rad(),
        plan.table.gravity_mps2,
        tau_a_s,
        tau_g_s,
    ))
}

/// docs/physics.md#unequal-delays unequal-delay law for a rotation about instrument axis k (horizontal
/// North), axis i initially Up and j initially East:
/// `dV_E = g [ (tau_i + tau_j)/2 gamma + (tau_j - tau_i)/4 sin(2 gamma) ]`.
pub fn unequal_delay_east_step(g: f64, tau_i_s: f64, tau_j_s: f64, gamma_rad: f64) -> f64 {
    g * ((tau_i_s + tau_j_s) / 2.0 * gamma_rad
        + (tau_j_s - tau_i_s) / 4.0 * (2.0 * gamma_rad).sin())
}

/// Mean vertical gyro-delay forcing under rocking `kappa0 sin(w t)` about a horizontal
/// axis with instrument axes 1, 2 horizontal, axis 2 at heading `psi0` (clockwise) from
/// the rocking axis, and `dtau = tau_g1 - tau_g2` (docs/physics.md#rocking-j1 eqs. 26–31):
/// `mean nu_3 = kappa0 w^2 J1(kappa0) sin(2 psi0) dtau / 2` (exact in kappa0).
pub fn rocking_mean_nu_up(kappa0_rad: f64, omega_rad_s: f64, psi0_rad: f64, dtau_s: f64) -> f64 {
    kappa0_rad * omega_rad_s * omega_rad_s * libm::j1(kappa0_rad) * (2.0 * psi0_rad).sin() * dtau_s
        / 2.0
}

/// Small-amplitude form: `kappa0^2 w^2 sin(2 psi0) dtau / 4`.
pub fn rocking_mean_nu_up_small(
    kappa0_rad: f64,
    omega_rad_s: f64,
    psi0_rad: f64,
    dtau_s: f64,
) -> f64 {
    kappa0_rad * kappa0_rad * omega_rad_s * omega_rad_s * (2.0 * psi0_rad).sin() * dtau_s / 4.0
}

/// Heading drift (rad/s) from a mean vertical gyro error `nu_up`: the attitude error
/// obeys `psi' = -nu` (module `linear_model`), and the heading error is `+psi_up`
/// (module `errors`), so the heading drifts at `-nu_up`.
pub fn heading_drift_from_nu_up(nu_up_rad_s: f64) -> f64 {
    -nu_up_rad_s
}

/// The rocking prediction for segment `index` of `plan`: the heading drift (rad/s) by
/// the exact `J1` law and by the small-amplitude form, with `psi0` taken from the
/// geometry (heading, clockwise, of instrument axis 2 from the rocking axis) and
/// `dtau = tau_g1 - tau_g2`. `None` unless the segment rocks one horizontal axis with
/// instrument axis 3 vertical (the law's assumptions).
pub fn rocking_heading_drift(plan: &Plan, index: usize, tau_g_s: &[f64; 3]) -> Option<(f64, f64)> {
    let seg = plan.segments.get(index)?;
    if seg.kind != SegmentKind::Rocking {
        return None;
    }
    let (j, (kappa0, omega)) = seg
        .profiles
        .iter()
        .enumerate()
        .find_map(|(j, p)| match *p {
            sinsbench_motion::profile::Profile::Rocking {
                amplitude_rad,
                omega_rad_s,
                ..
            } => Some((j, (amplitude_rad, omega_rad_s))),
            _ => None,
        })?;
    let kin = plan.kinematics(seg.start_s);
    let mut nav_from_parent = Matrix3::identity();
    for (a, k) in plan.table.axes.iter().zip(kin.axis.iter()).take(j) {
        nav_from_parent *= sins_core::rotation::about_axis(&a.direction_parent, k.angle_rad);
    }
    let a = nav_from_parent * plan.table.axes[j].direction_parent;
    let c = kin.nav_from_body;
    let up = Vector3::z();
    let e2 = c * Vector3::y();
    let e3 = c * Vector3::z();
    if a.z.abs() > 1e-9 || (e3 - up).norm() > 1e-9 {
        return None;
    }
    // Counterclockwise angle from the rocking axis to axis 2, negated: a heading.
    let psi0 = -(a.cross(&e2).dot(&up)).atan2(a.dot(&e2));
    let dtau = tau_g_s[0] - tau_g_s[1];
    Some((
        heading_drift_from_nu_up(rocking_mean_nu_up(kappa0, omega, psi0, dtau)),
        heading_drift_from_nu_up(rocking_mean_nu_up_small(kappa0, omega, psi0, dtau)),
    ))
}

/// Mean of the gyro-delay forcing `D_xp nu_p` over `[t0, t1]` (ENU, rad/s), by the
/// midpoint rule with `n` points (exact for trigonometric polynomials over whole periods):
/// the reference value for the 1:2 precession (docs/physics.md#precession).
pub fn mean_gyro_forcing(
    plan: &Plan,
    t0: f64,
    t1: f64,
    n: usize,
    tau_g_s: &[f64; 3],
) -> Vector3<f64> {
    let mut sum = Vector3::zeros();
    for i in 0..n {
        let t = t0 + (t1 - t0) * (i as f64 + 0.5) / n as f64;
        sum += crate::linear_model::delay_forcing(plan, t, &[0.0; 3], tau_g_s).1;
    }
    sum / n as f64
}

/// Three-roll estimator (docs/physics.md#three-roll): from the steps `s_k = dV_k / (2 pi g)` of rolls
/// about instrument axes 1, 2, 3, the accelerometer delays relative to the gyros:
/// `tau_1 = s_2 + s_3 - s_1`, `tau_2 = s_1 + s_3 - s_2`, `tau_3 = s_1 + s_2 - s_3`.
pub fn three_roll_estimate(s: [f64; 3]) -> [f64; 3] {
    [s[1] + s[2] - s[0], s[0] + s[2] - s[1], s[0] + s[1] - s[2]]
}

/// Three-roll estimate from a run: for every `roll` segment about an instrument axis
/// (its rotation axis horizontal), `s_k = dV . (a x Up) / (g G |a x Up|^2)` with `G`
/// the roll angle; when all three instrument axes have a roll, the accelerometer delays
/// relative to the gyros (s) by [`three_roll_estimate`]. `dv_enu_mps[i]` is the
/// measured velocity change of segment `i`.
pub fn estimate_delays_from_rolls(plan: &Plan, dv_enu_mps: &[[f64; 3]]) -> Option<[f64; 3]> {
    let mut s: [Option<f64>; 3] = [None; 3];
    for (i, seg) in plan.segments.iter().enumerate() {
        if seg.kind != SegmentKind::Roll {
            continue;
        }
        let moving: Vec<usize> = (0..seg.profiles.len())
            .filter(|&j| seg.profiles[j].end_angle_rad() != 0.0)
            .collect();
        let [j] = moving[..] else { continue };
        let kin = plan.kinematics(seg.start_s);
        let mut nav_from_parent = Matrix3::identity();
        for (a, k) in plan.table.axes.iter().zip(kin.axis.iter()).take(j) {
            nav_from_parent *= sins_core::rotation::about_axis(&a.direction_parent, k.angle_rad);
        }
        let a_n = nav_from_parent * plan.table.axes[j].direction_parent;
        let d = a_n.cross(&Vector3::z());
        if d.norm() < 0.5 {
            continue;
        }
        let a_b = kin.nav_from_body.transpose() * a_n;
        let Some(k) = (0..3).find(|&k| a_b[k].abs() > 1.0 - 1e-9) else {
            continue;
        };
        let gamma = seg.profiles[j].end_angle_rad();
        let dv = Vector3::from(*dv_enu_mps.get(i)?);
        if s[k].is_none() {
            s[k] = Some(dv.dot(&d) / (plan.table.gravity_mps2 * gamma * d.norm_squared()));
        }
    }
    Some(three_roll_estimate([s[0]?, s[1]?, s[2]?]))
}

/// How the roll steps of a three-roll estimate were taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepMethod {
    /// Velocity error at the end minus at the start of each roll.
    EndMinusStart,
    /// Less the drift the errors carried into each roll cause during it
    /// ([`crate::report::SegmentOut::drift_corrected_dv_enu_mps`]).
    DriftCorrected,
    /// Between line fits over the holds around each roll
    /// ([`crate::report::SegmentOut::bridged_dv_enu_mps`]).
    Bridged,
}

/// A three-roll estimate and how its steps were taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RollEstimate {
    /// Accelerometer delay minus the roll axis' gyro delay, per instrument axis (s).
    pub accel_minus_gyro_delay_s: [f64; 3],
    pub steps: StepMethod,
}

impl RollEstimate {
    pub fn method(&self) -> &'static str {
        match self.steps {
            StepMethod::EndMinusStart => "three-roll, end-minus-start steps",
            StepMethod::DriftCorrected => {
                "three-roll, steps less the drift of the errors carried in"
            }
            StepMethod::Bridged => "three-roll, steps bridged between hold line fits",
        }
    }
}

/// [`estimate_delays_from_rolls`] from a run's segment reports, with the steps taken by
/// `steps` (`Bridged` falls back to `EndMinusStart` unless every roll has holds around
/// it).
pub fn estimate_delays_from_segments(
    plan: &Plan,
    segments: &[crate::report::SegmentOut],
    steps: StepMethod,
) -> Option<RollEstimate> {
    let all_bridged = plan
        .segments
        .iter()
        .zip(segments)
        .filter(|(p, _)| p.kind == SegmentKind::Roll)
        .all(|(_, s)| s.bridged_dv_enu_mps.is_some());
    let steps = match steps {
        StepMethod::Bridged if !all_bridged => StepMethod::EndMinusStart,
        m => m,
    };
    let dvs: Vec<[f64; 3]> = segments
        .iter()
        .map(|s| match steps {
            StepMethod::EndMinusStart => s.dv_enu_mps,
            StepMethod::DriftCorrected => s.drift_corrected_dv_enu_mps,
            StepMethod::Bridged => s.bridged_dv_enu_mps.unwrap_or(s.dv_enu_mps),
        })
        .collect();
    estimate_delays_from_rolls(plan, &dvs).map(|e| RollEstimate {
        accel_minus_gyro_delay_s: e,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, TAU};

    #[test]
    fn general_rotation_formula_reduces_to_the_papers_laws() {
        // Roll about North with body = ENU at the start: instrument axis 2 along North,
        // axis 3 (i) Up, axis 1 (j) East.
        let g = 9.81;
        let c0 = Matrix3::identity();
        let north = Vector3::y();
        // Equal delays: a full turn gives 2 pi g tau East (eq. 17); rounding only.
        let dv = rotation_velocity_change(&c0, &north, TAU, g, &[1e-3; 3], &[0.0; 3]);
        assert!((dv - Vector3::new(TAU * g * 1e-3, 0.0, 0.0)).norm() < 1e-15);
        // Gyro delay: the opposite sign (eqs. 18-25).
        let dv = rotation_velocity_change(&c0, &north, TAU, g, &[0.0; 3], &[0.0, 1e-3, 0.0]);
        assert!((dv.x + TAU * g * 1e-3).abs() < 1e-15);
        // Unequal delays at any gamma: the sin(2 gamma) law.
        let (tj, ti) = (0.7e-3, 2.1e-3);
        for gamma in [0.3, FRAC_PI_2, 2.0, 3.0 * FRAC_PI_2, 5.5, TAU] {
            let dv = rotation_velocity_change(&c0, &north, gamma, g, &[tj, 5e-3, ti], &[0.0; 3]);
            let want = unequal_delay_east_step(g, ti, tj, gamma);
            assert!(
                (dv.x - want).abs() < 1e-15,
                "gamma={gamma}: {} vs {want}",
                dv.x
            );
        }
    }

    #[test]
    fn three_roll_estimator_inverts_the_mean_delay_law() {
        let tau = [0.5e-3, 1.0e-3, 2.0e-3];
        let s = [
            (tau[1] + tau[2]) / 2.0,
            (tau[0] + tau[2]) / 2.0,
            (tau[0] + tau[1]) / 2.0,
        ];
        let est = three_roll_estimate(s);
        for i in 0..3 {
            assert!((est[i] - tau[i]).abs() < 1e-18);
        }
    }

    #[test]
    fn rocking_small_amplitude_form_is_the_limit_of_the_exact_one() {
        // J1(k) = k/2 - k^3/16 + ...: relative difference k^2/8 (1.25e-5 at k = 0.01).
        let (k, w) = (0.01, 10.0);
        let a = rocking_mean_nu_up(k, w, 0.7, 1e-6);
        let b = rocking_mean_nu_up_small(k, w, 0.7, 1e-6);
        assert!((a / b - 1.0 + k * k / 8.0).abs() < 1e-8);
    }
}
