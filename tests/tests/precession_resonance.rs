//! Where the 1:2 precession resonance lies (docs/physics.md#precession): the time
//! average of the gyro-delay forcing `D_xp (-T_g d/dt omega_p)` over the motion,
//! computed from the table's truth, is non-zero only at the ratio the preset uses.
//!
//! Derivation (ARCHITECTURE.md, "The 1:2 precession"): with the outer axis vertical at
//! Omega, the middle gimbal at cone angle theta and the inner axis at sigma relative to
//! it, the transverse body rates are Omega sin(theta) (sin sigma t, cos sigma t). A
//! differential delay dtau = tau_g1 - tau_g2 makes a forcing that counter-rotates at
//! 2 sigma in the middle-gimbal frame; seen from ENU it has the frequencies 2 sigma +
//! Omega (weight (1 + cos theta)/2) and 2 sigma - Omega (weight (1 - cos theta)/2).
//! The constant term appears at sigma = -Omega/2, with horizontal magnitude
//! dtau Omega^2 sin(theta) (1 + cos(theta)) / 8, and (weaker) at sigma = +Omega/2.

use nalgebra::{Matrix3, Vector3};
use sinsbench_tests::plan_from;
use std::f64::consts::TAU;

fn precession(inner: &str) -> sinsbench_motion::Plan {
    plan_from(&format!(
        r#"
        [site]
        latitude_deg = 55.75
        longitude_deg = 37.62
        [table]
        [[table.axis]]
        direction_enu = [0.0, 0.0, 1.0]
        [[table.axis]]
        direction_enu = [1.0, 0.0, 0.0]
        initial_angle_deg = 30.0
        [[table.axis]]
        direction_enu = [0.0, 0.0, 1.0]
        [[plan.segment]]
        kind = "precession"
        outer_rate_deg_s = 36.0
        {inner}
        cone_angle_deg = 30.0
        duration_s = 200.0
        accel_deg_s2 = 360.0
        "#
    ))
}

/// Mean of `D_xp (-T_g omega_ib_dot_p)` over `[t0, t0 + span]` (midpoint rule with
/// `n` points: exact to rounding for trigonometric polynomials of degree < n over whole
/// periods), per unit `dtau`, with `T_g = diag(1/2, -1/2, 0)`.
fn mean_forcing(plan: &sinsbench_motion::Plan, t0: f64, span: f64, n: usize) -> Vector3<f64> {
    let t_g = Matrix3::from_diagonal(&Vector3::new(0.5, -0.5, 0.0));
    let mut sum = Vector3::zeros();
    for i in 0..n {
        let t = t0 + span * (i as f64 + 0.5) / n as f64;
        let tr = plan.truth(t);
        sum += tr.kin.nav_from_body * (-(t_g * tr.omega_ib_dot_body_rad_s2));
    }
    sum / n as f64
}

#[test]
fn the_constant_drift_appears_at_inner_equal_minus_half_outer() {
    let omega = 36f64.to_radians();
    let theta = 30f64.to_radians();
    // One common period of Omega and Omega/2 is 4 pi / Omega = 20 s; average over five.
    let span = 2.0 * TAU / omega * 5.0;
    let plan = precession("preset = \"one_to_two\"");
    let t0 = plan.segments[0].start_s + 2.0; // past the 0.2 s ramp
    let m = mean_forcing(&plan, t0, span, 20_000);
    let want = omega * omega * theta.sin() * (1.0 + theta.cos()) / 8.0;
    let horizontal = (m.x * m.x + m.y * m.y).sqrt();
    // Earth rate (7.3e-5 rad/s against Omega = 0.63 rad/s) perturbs this at ~1e-4; the
    // derivation is otherwise exact: 1% tolerance.
    assert!(
        (horizontal / want - 1.0).abs() < 0.01,
        "{horizontal} vs {want}"
    );
    assert!(m.z.abs() < 1e-3 * want, "vertical mean {}", m.z);

    // The mirror ratio +Omega/2 has the weaker term, weight (1 - cos theta)/2.
    let plan = precession("inner_rate_deg_s = 18.0");
    let m = mean_forcing(&plan, t0, span, 20_000);
    let weak = omega * omega * theta.sin() * (1.0 - theta.cos()) / 8.0;
    let horizontal = (m.x * m.x + m.y * m.y).sqrt();
    assert!(
        (horizontal / weak - 1.0).abs() < 0.01,
        "{horizontal} vs {weak}"
    );
}

#[test]
fn detuning_turns_the_constant_part_into_a_beat_with_zero_mean() {
    // Detuned by 5%: the term at 2 sigma + Omega = -0.05 Omega beats with period
    // 2 pi / (0.05 Omega) = 200 s; over whole beat periods its mean vanishes (to the
    // midpoint rule's rounding), far below 1% of the resonant value.
    let omega = 36f64.to_radians();
    let theta = 30f64.to_radians();
    let plan = precession("preset = \"detuned\"\ndetuning = 0.05");
    let seg = &plan.segments[0];
    // sigma = -0.525 Omega: the motion repeats after the beat period 200 s = 20 turns of
    // the outer axis and 10.5 of the inner; the segment's cruise (200 s) covers one.
    let ramp = 2.0 * omega / 360f64.to_radians();
    let m = mean_forcing(&plan, seg.start_s + ramp, 200.0, 400_000);
    let resonant = omega * omega * theta.sin() * (1.0 + theta.cos()) / 8.0;
    let horizontal = (m.x * m.x + m.y * m.y).sqrt();
    assert!(
        horizontal < 0.01 * resonant,
        "{horizontal} vs resonant {resonant}"
    );
}
