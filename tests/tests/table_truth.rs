//! Truth of the rate table: rotations, rates, specific force, plan endings, limits.

use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use sins_core::rotation::orthonormality_error;
use sinsbench_motion::Plan;
use sinsbench_tests::{north_axis_plan, plan_error, plan_from};
use std::f64::consts::TAU;

/// A 3-axis table (outer vertical, middle horizontal East, inner along the middle
/// gimbal's Up) running every kind of segment, with a tilted mounting and lever arms.
fn three_axis_plan() -> Plan {
    plan_from(
        r#"
        [site]
        latitude_deg = 45.0
        longitude_deg = 10.0
        [table]
        lever_arm_body_m = [0.05, -0.02, 0.03]
        accel_axis_offset_body_m = [[0.01, 0.0, 0.0], [0.0, 0.012, 0.0], [0.0, 0.0, 0.008]]
        [[table.axis]]
        direction_enu = [0.0, 0.0, 1.0]
        max_rate_deg_s = 200.0
        max_accel_deg_s2 = 200.0
        [[table.axis]]
        direction_enu = [1.0, 0.0, 0.0]
        range_deg = [-90.0, 90.0]
        max_rate_deg_s = 100.0
        max_accel_deg_s2 = 100.0
        [[table.axis]]
        direction_enu = [0.0, 0.0, 1.0]
        max_rate_deg_s = 300.0
        max_accel_deg_s2 = 2000.0
        [table.mount]
        euler_zyx_deg = [30.0, 10.0, -5.0]
        [[plan.segment]]
        kind = "hold"
        duration_s = 1.0
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 90.0
        [[plan.segment]]
        kind = "move_to"
        axis = 2
        angle_deg = 30.0
        [[plan.segment]]
        kind = "precession"
        outer_rate_deg_s = 72.0
        preset = "one_to_two"
        cone_angle_deg = 30.0
        duration_s = 5.0
        [[plan.segment]]
        kind = "rocking"
        axis = 3
        amplitude_deg = 10.0
        frequency_hz = 2.0
        duration_s = 3.0
        [[plan.segment]]
        kind = "constant_rate"
        axis = 3
        rate_deg_s = -120.0
        duration_s = 2.0
        "#,
    )
}

/// Body rate relative to ENU from central differences of `nav_from_body`:
/// `C' = C [w x]` (check only; the truth is analytic).
fn fd_body_rate(plan: &Plan, t: f64, h: f64) -> Vector3<f64> {
    let c = plan.kinematics(t).nav_from_body;
    let dc =
        (plan.kinematics(t + h).nav_from_body - plan.kinematics(t - h).nav_from_body) / (2.0 * h);
    let w: Matrix3<f64> = c.transpose() * dc;
    Vector3::new(
        w[(2, 1)] - w[(1, 2)],
        w[(0, 2)] - w[(2, 0)],
        w[(1, 0)] - w[(0, 1)],
    ) * 0.5
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// `nav_from_body` is a proper rotation at every time, also before and after the plan.
    #[test]
    fn rotations_stay_orthonormal(t in -5.0f64..30.0) {
        let plan = three_axis_plan();
        let c = plan.kinematics(t).nav_from_body;
        // Products of three Rodrigues rotations and the mount: a few ulps per product.
        prop_assert!(orthonormality_error(&c) < 1e-14);
        prop_assert!((c.determinant() - 1.0).abs() < 1e-14);
    }

    /// The analytic rates are the derivative of the attitude, and the analytic angular
    /// acceleration the derivative of the absolute rate (finite differences as a check).
    #[test]
    fn rates_are_the_derivative_of_the_attitude(t in 0.01f64..20.0) {
        let plan = three_axis_plan();
        let truth = plan.truth(t);
        let u_body = truth.kin.nav_from_body.transpose() * plan.table.earth_rate_enu_rad_s;
        let w_rel = truth.omega_ib_body_rad_s - u_body;
        // h = 1e-5 s: truncation h^2/6 |w'''| < 1e-7 rad/s for these motions (|w'''| up to
        // ~5e3 rad/s^4 in the rocking), rounding eps/h ~ 2e-11; 1e-6 rad/s separates a
        // wrong rate (errors of order 1 rad/s) from the finite-difference noise.
        let h = 1e-5;
        let fd = fd_body_rate(&plan, t, h);
        prop_assert!((fd - w_rel).norm() < 1e-6, "t={t}: fd {fd} vs {w_rel}");
        let fd_dot = (plan.truth(t + h).omega_ib_body_rad_s - plan.truth(t - h).omega_ib_body_rad_s) / (2.0 * h);
        prop_assert!((fd_dot - truth.omega_ib_dot_body_rad_s2).norm() < 1e-4,
            "t={t}: fd {fd_dot} vs {}", truth.omega_ib_dot_body_rad_s2);
    }
}

#[test]
fn specific_force_at_rest_is_g_up_in_enu() {
    // docs/physics.md#frames: at rest f_x = [0, 0, +g], f_p = D_px f_x,
    // with g the normal gravity at the site (Somigliana + height term). Rotations and
    // one matrix product: 1e-14 m/s^2.
    let plan = north_axis_plan(
        r#"
        [[plan.segment]]
        kind = "rotate"
        axis = 1
        angle_deg = 37.0
        rate_deg_s = 10.0
        accel_deg_s2 = 10.0
        [[plan.segment]]
        kind = "hold"
        duration_s = 5.0
        "#,
    );
    let g = sins_core::earth::normal_gravity_mps2(sins_core::units::deg_to_rad(55.75), 150.0);
    for t in [
        -1.0,
        0.0,
        plan.segments[1].start_s + 1.0,
        plan.duration_s() + 3.0,
    ] {
        let truth = plan.truth(t);
        let f_enu = truth.kin.nav_from_body * truth.f_body_mps2;
        assert!(
            (f_enu - Vector3::new(0.0, 0.0, g)).norm() < 1e-14,
            "t={t}: {f_enu}"
        );
    }
    // And it is rotated: at the hold the body is turned by 37 deg about North.
    let f = plan.truth(plan.segments[1].start_s + 1.0).f_body_mps2;
    let a = sins_core::units::deg_to_rad(37.0);
    assert!((f - Vector3::new(-g * a.sin(), 0.0, g * a.cos())).norm() < 1e-13);
}

#[test]
fn lever_arm_adds_centripetal_and_tangential_acceleration() {
    // A point at r (body) on a body turning at w about a fixed axis: a = w' x r + w x (w x r)
    // relative to Earth. At constant rate about Up with r = [0.1, 0, 0] m, the
    // centripetal term is -w^2 r (0.1 m * (pi/2)^2 = 0.2467 m/s^2) pointing at the axis;
    // the Coriolis term 2 u x v adds at most 2 * 7.3e-5 * 0.157 = 2.3e-5 m/s^2, the
    // horizontal gravity tilt g r / R 1.5e-7 m/s^2: tolerance 3e-5 m/s^2.
    let plan = plan_from(
        r#"
        [site]
        latitude_deg = 0.0
        longitude_deg = 0.0
        [table]
        lever_arm_body_m = [0.1, 0.0, 0.0]
        [[table.axis]]
        direction_enu = [0.0, 0.0, 1.0]
        [[plan.segment]]
        kind = "constant_rate"
        axis = 1
        rate_deg_s = 90.0
        duration_s = 10.0
        accel_deg_s2 = 90.0
        "#,
    );
    let w = std::f64::consts::FRAC_PI_2;
    let t = plan.segments[0].profiles[0].breakpoints_s()[0] + 3.0;
    let f = plan.truth(t).f_body_mps2;
    assert!((f.x + w * w * 0.1).abs() < 3e-5, "{f}");
    assert!(f.y.abs() < 3e-5, "{f}");
}

#[test]
fn every_motion_ends_where_it_should() {
    // A 2pi roll returns the angle to its start (mod 2pi exactly: the slew's total
    // angle is rate*(ramp+cruise) = 2pi to rounding), with rate and acceleration at rest.
    let plan = north_axis_plan(
        r#"
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 3
        rate_deg_s = 30.0
        accel_deg_s2 = 20.0
        [[plan.segment]]
        kind = "rocking"
        axis = 1
        amplitude_deg = 5.0
        frequency_hz = 1.0
        duration_s = 10.0
        [[plan.segment]]
        kind = "move_to"
        axis = 1
        angle_deg = -90.0
        rate_deg_s = 30.0
        accel_deg_s2 = 20.0
        "#,
    );
    for (seg, want) in plan.segments.iter().zip([3.0 * TAU, 3.0 * TAU, -TAU / 4.0]) {
        let end = plan.axis_states(seg.end_s() - 1e-12)[0];
        let end_exact = plan.axis_states(seg.end_s())[0];
        // Angle to 1e-12 rad (rounding of 3 turns' worth of cruise); rate and
        // acceleration vanish at the end to the step times jerk (1e-12 s).
        assert!(
            (end_exact.angle_rad - want).abs() < 1e-12,
            "{}: {}",
            seg.label,
            end_exact.angle_rad
        );
        assert!(
            end.rate_rad_s.abs() < 1e-9 && end.accel_rad_s2.abs() < 1e-9,
            "{end:?}"
        );
    }
    assert!((plan.final_angles_rad()[0] + TAU / 4.0).abs() < 1e-12);
    // After the plan the table rests at its final pose.
    let after = plan.axis_states(plan.duration_s() + 100.0)[0];
    assert_eq!(after.rate_rad_s, 0.0);
    assert!((after.angle_rad + TAU / 4.0).abs() < 1e-12);
}

const LIMITED_TABLE: &str = r#"
    [site]
    latitude_deg = 55.75
    longitude_deg = 37.62
    [table]
    [[table.axis]]
    name = "roll"
    direction_enu = [0.0, 1.0, 0.0]
    max_rate_deg_s = 100.0
    max_accel_deg_s2 = 50.0
    [[table.axis]]
    name = "tilt"
    direction_enu = [1.0, 0.0, 0.0]
    max_rate_deg_s = 50.0
    max_accel_deg_s2 = 50.0
    range_deg = [-45.0, 45.0]
"#;

fn limited(segments: &str) -> String {
    format!("{LIMITED_TABLE}\n{segments}")
}

#[test]
fn limits_are_checked_when_the_plan_loads() {
    let e = plan_error(&limited(
        "[[plan.segment]]\nkind = \"hold\"\nduration_s = 1.0\n\
         [[plan.segment]]\nkind = \"roll\"\naxis = 1\nturns = 5\nrate_deg_s = 150.0",
    ));
    assert!(
        e.contains("plan segment 2 (roll)") && e.contains("max_rate_deg_s = 100"),
        "{e}"
    );
    assert!(e.contains("axis 1 (roll)"), "{e}");

    let e = plan_error(&limited(
        "[[plan.segment]]\nkind = \"roll\"\naxis = 1\nturns = 1\naccel_deg_s2 = 80.0",
    ));
    assert!(
        e.contains("plan segment 1 (roll)") && e.contains("max_accel_deg_s2 = 50"),
        "{e}"
    );

    let e = plan_error(&limited(
        "[[plan.segment]]\nkind = \"move_to\"\naxis = 2\nangle_deg = 60.0",
    ));
    assert!(
        e.contains("axis 2 (tilt)") && e.contains("range_deg = [-45"),
        "{e}"
    );

    let e = plan_error(&limited(
        "[[plan.segment]]\nkind = \"rocking\"\naxis = 2\namplitude_deg = 4.0\n\
         frequency_hz = 0.5\nduration_s = 10.0\n\
         [[plan.segment]]\nkind = \"rocking\"\naxis = 1\namplitude_deg = 1.0\n\
         frequency_hz = 10.0\nduration_s = 10.0",
    ));
    // 1 deg at 10 Hz: peak rate 62.8 deg/s (fine), peak accel 3948 deg/s^2 (not).
    assert!(
        e.contains("plan segment 2 (rocking)") && e.contains("max_accel_deg_s2"),
        "{e}"
    );

    let e = plan_error(&limited(
        "[[plan.segment]]\nkind = \"rocking\"\naxis = 2\namplitude_deg = 4.0\n\
         frequency_hz = 0.1\nduration_s = 30.0\nramp_s = 0.0",
    ));
    assert!(e.contains("jump") && e.contains("ramp"), "{e}");

    // Exactly at the limits is allowed.
    plan_from(&limited(
        "[[plan.segment]]\nkind = \"roll\"\naxis = 1\nturns = 2\nrate_deg_s = 100.0\n\
         accel_deg_s2 = 50.0\n[[plan.segment]]\nkind = \"move_to\"\naxis = 2\nangle_deg = 45.0",
    ));
}

#[test]
fn malformed_plans_are_rejected_with_the_field_named() {
    let cases: &[(&str, &str)] = &[
        (
            "[[plan.segment]]\nkind = \"roll\"\naxis = 3\nturns = 1",
            "axis = 3",
        ),
        (
            "[[plan.segment]]\nkind = \"roll\"\naxis = 1\nturns = 0",
            "turns must be non-zero",
        ),
        (
            "[[plan.segment]]\nkind = \"roll\"\naxis = 1\nturn = 1",
            "unknown field `turn`",
        ),
        (
            "[[plan.segment]]\nkind = \"spin\"\naxis = 1",
            "unknown variant `spin`",
        ),
        (
            "[[plan.segment]]\nkind = \"hold\"\nduration_s = -1.0",
            "duration_s",
        ),
        (
            "[[plan.segment]]\nkind = \"rocking\"\naxis = 1\namplitude_deg = 1.0\n\
             frequency_hz = 1.0\nduration_s = 10.0\nramp_s = 0.5",
            "at least one period",
        ),
        (
            "[[plan.segment]]\nkind = \"precession\"\nouter_rate_deg_s = 10.0\n\
             preset = \"one_to_two\"\ncone_angle_deg = 0.0\nduration_s = 10.0",
            "needs a 3-axis table",
        ),
    ];
    for (seg, want) in cases {
        let e = plan_error(&limited(seg));
        assert!(e.contains(want), "expected {want:?} in: {e}");
    }
    let e = plan_error(
        r#"
        [site]
        latitude_deg = 95.0
        longitude_deg = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [[plan.segment]]
        kind = "hold"
        duration_s = 1.0
        "#,
    );
    assert!(
        e.contains("site.latitude_deg") && e.contains("[-90, 90]"),
        "{e}"
    );
    let e = plan_error(
        r#"
        [site]
        latitude_deg = 5.0
        longitude_deg = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [table.mount]
        inner_from_body = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]
        [[plan.segment]]
        kind = "hold"
        duration_s = 1.0
        "#,
    );
    assert!(
        e.contains("table.mount.inner_from_body") && e.contains("proper rotation"),
        "{e}"
    );
    let e = plan_error(
        r#"
        [site]
        latitude_deg = 5.0
        longitude_deg = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        "#,
    );
    assert!(
        e.contains("rate_deg_s is required") && e.contains("no max_rate_deg_s"),
        "{e}"
    );
}

#[test]
fn precession_holds_the_rate_ratio_and_the_cone() {
    let plan = three_axis_plan();
    let seg = &plan.segments[3];
    for i in 1..50 {
        let t = seg.start_s + seg.duration_s * i as f64 / 50.0;
        let k = plan.axis_states(t);
        // Preset one_to_two: inner = -outer/2 at every instant (same ramp shape).
        assert!((k[2].rate_rad_s + 0.5 * k[0].rate_rad_s).abs() < 1e-12);
        assert!((k[1].angle_rad - sins_core::units::deg_to_rad(30.0)).abs() < 1e-15);
    }
}
