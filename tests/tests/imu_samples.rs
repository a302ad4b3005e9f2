//! IMU samples against closed forms: increments, rates, delays, quantization, noise.

use nalgebra::Vector3;
use sins_core::earth::EARTH_RATE_RAD_S;
use sins_core::units::deg_to_rad;
use sinsbench_imu::{ImuConfig, ImuParams, OutputForm, generator::Imu};
use sinsbench_motion::Plan;
use sinsbench_tests::{north_axis_plan, plan_from};
use std::f64::consts::TAU;
use std::sync::Arc;

/// Time-stamp rounding bound: window edges are f64 times `k/rate - tau`, each rounded
/// to half an ulp of t. An integrand of size `amp` over a window whose edges are off by
/// `eps t / 2` changes by `amp * eps t / 2` at each edge (the factor 2 * eps t below
/// gives 2x margin), plus the quadrature bound (`REL_TOL` relative to amplitude times
/// length, `sins_core::quadrature`) with 2x margin for the sum over pieces.
fn tol(amp: f64, t: f64, h: f64) -> f64 {
    amp * (2.0 * f64::EPSILON * t.abs().max(1.0) + 2.0 * sins_core::quadrature::REL_TOL * h)
}

fn imu(plan: &Plan, rate_hz: u32, form: OutputForm, gyro_ns: [i64; 3], accel_ns: [i64; 3]) -> Imu {
    let mut p = ImuParams::ideal(rate_hz, form);
    p.delays.gyro_delay_ns = gyro_ns;
    p.delays.accel_delay_ns = accel_ns;
    Imu::new(Arc::new(plan.clone()), p)
}

/// `cos a - cos b` and `sin b - sin a` without cancellation, from the midpoint and the
/// half-difference `(b - a)/2` computed directly.
fn cos_diff(mid: f64, half: f64) -> f64 {
    2.0 * mid.sin() * half.sin()
}
fn sin_diff(mid: f64, half: f64) -> f64 {
    2.0 * mid.cos() * half.sin()
}

#[test]
fn increments_over_constant_rate_equal_their_closed_form() {
    // Rotation about North (body axis 2) at rate w with angle theta(t): in body axes
    // omega_ib = [-U sin(lat) sin(theta), w + U cos(lat), U sin(lat) cos(theta)] and
    // f = [-g sin(theta), 0, g cos(theta)] (f_p = D_px [0,0,g], u_p = D_px u_x;
    // docs/physics.md#frames). Over a window [a, b] of the cruise,
    // int sin(theta) = (cos th_a - cos th_b)/w, int cos(theta) = (sin th_b - sin th_a)/w.
    // Every axis has its own delay, so each window is shifted by its own tau
    // (docs/physics.md#delay-model).
    let rate = deg_to_rad(20.0);
    let plan = north_axis_plan(
        r#"
        [[plan.segment]]
        kind = "constant_rate"
        axis = 1
        rate_deg_s = 20.0
        duration_s = 10.0
        accel_deg_s2 = 20.0
        "#,
    );
    let lat = deg_to_rad(55.75);
    let (su, cu) = (EARTH_RATE_RAD_S * lat.sin(), EARTH_RATE_RAD_S * lat.cos());
    let g = plan.table.gravity_mps2;
    let gyro_ns = [300_000, -200_000, 1_000_000];
    let accel_ns = [1_000_000, 0, 2_500];
    for rate_hz in [100, 1000, 20_000] {
        let imu = imu(&plan, rate_hz, OutputForm::Increments, gyro_ns, accel_ns);
        let h = 1.0 / f64::from(rate_hz);
        // Cruise runs from 2 s (ramp = 2 * rate / accel) to 12 s.
        let (first, last) = (
            (2.1 * f64::from(rate_hz)) as u64,
            (11.9 * f64::from(rate_hz)) as u64,
        );
        for k in (first..last).step_by((rate_hz / 50) as usize) {
            let x = imu.exact_increments(k);
            let window = |tau_ns: i64| {
                let tau = tau_ns as f64 * 1e-9;
                let (a, b) = (imu.nominal_time_s(k - 1) - tau, imu.nominal_time_s(k) - tau);
                let th = |t: f64| plan.axis_states(t)[0].angle_rad;
                let (mid, half) = (0.5 * (th(a) + th(b)), 0.5 * rate * (b - a));
                (
                    b - a,
                    cos_diff(mid, half) / rate,
                    sin_diff(mid, half) / rate,
                    b,
                )
            };
            let (_, int_sin, _, t) = window(gyro_ns[0]);
            let want = -su * int_sin;
            assert!(
                (x.dtheta_body_rad.x - want).abs() < tol(rate, t, h),
                "k={k} gyro 1"
            );
            let (dt, _, _, t) = window(gyro_ns[1]);
            let want = (rate + cu) * dt;
            assert!(
                (x.dtheta_body_rad.y - want).abs() < tol(rate, t, h),
                "k={k} gyro 2"
            );
            let (_, _, int_cos, t) = window(gyro_ns[2]);
            let want = su * int_cos;
            assert!(
                (x.dtheta_body_rad.z - want).abs() < tol(rate, t, h),
                "k={k} gyro 3"
            );
            let (_, int_sin, _, t) = window(accel_ns[0]);
            assert!(
                (x.dv_body_mps.x + g * int_sin).abs() < tol(g, t, h),
                "k={k} accel 1"
            );
            assert!(x.dv_body_mps.y.abs() < tol(g, 12.0, h), "k={k} accel 2");
            let (_, _, int_cos, t) = window(accel_ns[2]);
            assert!(
                (x.dv_body_mps.z - g * int_cos).abs() < tol(g, t, h),
                "k={k} accel 3"
            );
        }
    }
}

/// `int sin(k0 sin(w t)) dt` and `int cos(k0 sin(w t)) dt` over `[a, b]` by the
/// Jacobi–Anger expansions sin(k0 sin x) = 2 sum_{m odd} J_m(k0) sin(m x) and
/// cos(k0 sin x) = J_0(k0) + 2 sum_{m even >= 2} J_m(k0) cos(m x) (Abramowitz & Stegun
/// 9.1.42-43), integrated term by term; J_m(0.3) < 1e-30 beyond m = 25.
fn rocking_integrals(k0: f64, w: f64, a: f64, b: f64) -> (f64, f64) {
    let (mut s, mut c) = (0.0, libm::jn(0, k0) * (b - a));
    for m in 1..26 {
        let mf = f64::from(m);
        let jm = libm::jn(m, k0);
        let (mid, half) = (mf * w * 0.5 * (a + b), mf * w * 0.5 * (b - a));
        if m % 2 == 1 {
            s += 2.0 * jm * cos_diff(mid, half) / (mf * w);
        } else {
            c += 2.0 * jm * sin_diff(mid, half) / (mf * w);
        }
    }
    (s, c)
}

#[test]
fn increments_over_sinusoidal_rocking_equal_their_closed_form() {
    // Rocking theta = k0 sin(w t) about North on an ideal table (no ramp), at 45 deg:
    // omega_ib = [-U sin(lat) sin(theta), theta' + U cos(lat), U sin(lat) cos(theta)],
    // f = [-g sin(theta), 0, g cos(theta)], integrated in closed form above.
    let plan = plan_from(
        r#"
        [site]
        latitude_deg = 45.0
        longitude_deg = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [[plan.segment]]
        kind = "rocking"
        axis = 1
        amplitude_deg = 17.188733853924695
        frequency_hz = 2.0
        duration_s = 10.0
        ramp_s = 0.0
        "#,
    );
    let (k0, w) = (0.3, TAU * 2.0);
    let lat = deg_to_rad(45.0);
    let (su, cu) = (EARTH_RATE_RAD_S * lat.sin(), EARTH_RATE_RAD_S * lat.cos());
    let g = plan.table.gravity_mps2;
    for rate_hz in [100, 1000, 20_000] {
        let imu = imu(&plan, rate_hz, OutputForm::Increments, [0; 3], [0; 3]);
        let h = 1.0 / f64::from(rate_hz);
        let n = 10 * u64::from(rate_hz);
        for k in (1..n).step_by((rate_hz / 40) as usize) {
            let x = imu.exact_increments(k);
            let (a, b) = (imu.nominal_time_s(k - 1), imu.nominal_time_s(k));
            let (is, ic) = rocking_integrals(k0, w, a, b);
            let d_angle = k0 * sin_diff(0.5 * w * (a + b), 0.5 * w * (b - a));
            let want_g = Vector3::new(-su * is, d_angle + cu * (b - a), su * ic);
            let want_a = Vector3::new(-g * is, 0.0, g * ic);
            let amp_g = k0 * w;
            assert!(
                (x.dtheta_body_rad - want_g).amax() < tol(amp_g, b, h) + 1e-16 * h,
                "{rate_hz} Hz k={k}: {} vs {want_g}",
                x.dtheta_body_rad
            );
            assert!(
                (x.dv_body_mps - want_a).amax() < tol(g, b, h),
                "{rate_hz} Hz k={k}: {} vs {want_a}",
                x.dv_body_mps
            );
        }
    }
}

fn mixed_plan() -> Plan {
    north_axis_plan(
        r#"
        [[plan.segment]]
        kind = "hold"
        duration_s = 0.5
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 90.0
        accel_deg_s2 = 180.0
        [[plan.segment]]
        kind = "rocking"
        axis = 1
        amplitude_deg = 3.0
        frequency_hz = 5.0
        duration_s = 2.0
        "#,
    )
}

#[test]
fn a_delayed_rate_sample_is_the_truth_at_t_minus_tau() {
    // docs/physics.md#delay-model eq. (1): omega~_i(t) = omega_i(t - tau_g_i), f~_i(t) = f_i(t - tau_a_i).
    // Both sides are the same analytic evaluation: equal to rounding (1e-15 relative).
    let plan = mixed_plan();
    let gyro_ns = [1_000_000, -1_000_000, 7];
    let accel_ns = [2_000_000, 0, -333_333];
    let imu = imu(&plan, 2000, OutputForm::Rates, gyro_ns, accel_ns);
    for k in (1..12_000).step_by(37) {
        let r = imu.exact_rates(k);
        let t = imu.nominal_time_s(k);
        for i in 0..3 {
            let tg = plan.truth(t - gyro_ns[i] as f64 * 1e-9);
            let ta = plan.truth(t - accel_ns[i] as f64 * 1e-9);
            assert!((r.omega_body_rad_s[i] - tg.omega_ib_body_rad_s[i]).abs() < 1e-15 * 2.0);
            assert!((r.f_body_mps2[i] - ta.f_axis_mps2[i]).abs() < 1e-15 * 20.0);
        }
    }
}

#[test]
fn a_delayed_increment_is_the_undelayed_one_shifted_by_tau() {
    // With tau = m h the delayed window of sample k is the undelayed window of sample
    // k - m (docs/physics.md#delay-model); with a lead (tau = -m h), of k + m.
    // Windows cross the plan's phase changes. Tolerance: time-stamp rounding (tol()).
    let plan = mixed_plan();
    let rate_hz = 1000;
    let h = 1e-3;
    let gyro_ns = [3_000_000, -2_000_000, 0];
    let accel_ns = [0, 5_000_000, -1_000_000];
    let delayed = imu(&plan, rate_hz, OutputForm::Increments, gyro_ns, accel_ns);
    let undelayed = imu(&plan, rate_hz, OutputForm::Increments, [0; 3], [0; 3]);
    for k in 10..4400u64 {
        let x = delayed.exact_increments(k);
        let t = delayed.nominal_time_s(k);
        for i in 0..3 {
            let m = gyro_ns[i] / 1_000_000;
            let y = undelayed.exact_increments((k as i64 - m) as u64);
            assert!(
                (x.dtheta_body_rad[i] - y.dtheta_body_rad[i]).abs() < tol(2.0, t, h),
                "k={k} g{i}"
            );
            let m = accel_ns[i] / 1_000_000;
            let y = undelayed.exact_increments((k as i64 - m) as u64);
            assert!(
                (x.dv_body_mps[i] - y.dv_body_mps[i]).abs() < tol(10.0, t, h),
                "k={k} a{i}"
            );
        }
    }
}

#[test]
fn increments_integrate_the_rates_and_sum_to_the_angle() {
    // Sum of the gyro increments about the roll axis over the whole plan = the total
    // angle turned (2 pi, the rocking returns to its start) + the Earth-rate component
    // along North times the duration, U cos(lat) T (the axis stays North). Telescoping
    // windows make the sum exact up to 1e-15 per sample.
    let plan = mixed_plan();
    let mut imu = imu(&plan, 500, OutputForm::Increments, [0; 3], [0; 3]);
    let n = imu.last_index_at(plan.duration_s() + 1.0);
    let mut sum = 0.0;
    for _ in 0..n {
        sum += imu.next_sample().increments.unwrap().dtheta_body_rad.y;
    }
    let t_end = imu.nominal_time_s(n);
    let want = TAU + EARTH_RATE_RAD_S * deg_to_rad(55.75).cos() * t_end;
    assert!(
        (sum - want).abs() < 1e-15 * n as f64 * 2.0 + 1e-14,
        "{sum} vs {want}"
    );
}

fn imu_from(plan: &Plan, toml: &str) -> Imu {
    let p = ImuConfig::from_toml(toml).unwrap().to_params().unwrap();
    Imu::new(Arc::new(plan.clone()), p)
}

#[test]
fn quantization_preserves_the_running_sum() {
    // Quantization with the residual carried to the next sample: the running sum of the
    // outputs equals the running sum of the exact increments minus the current residual,
    // which is at most half a quantum (rounding of the sums: 1e-12 of a quantum).
    let plan = mixed_plan();
    let toml = r#"
        rate_hz = 1000
        gyro_delay_ns = [100, 200, 300]
        [gyro_errors]
        quantum_rad = [1e-6, 2e-6, 5e-7]
        [accel_errors]
        quantum_mps = [1e-4, 1e-4, 3e-4]
    "#;
    let mut q = imu_from(&plan, toml);
    let exact = q.clone();
    let (mut sq, mut se) = (Vector3::zeros(), Vector3::zeros());
    let (mut aq, mut ae) = (Vector3::zeros(), Vector3::zeros());
    let quanta = Vector3::new(1e-6, 2e-6, 5e-7);
    let quanta_a = Vector3::new(1e-4, 1e-4, 3e-4);
    for k in 1..4000 {
        let s = q.next_sample().increments.unwrap();
        let e = exact.exact_increments(k);
        sq += s.dtheta_body_rad;
        se += e.dtheta_body_rad;
        aq += s.dv_body_mps;
        ae += e.dv_body_mps;
        for i in 0..3 {
            // Each output is a whole number of quanta.
            let r = s.dtheta_body_rad[i] / quanta[i];
            assert!((r - r.round()).abs() < 1e-6);
            assert!((sq[i] - se[i]).abs() <= 0.5 * quanta[i] * (1.0 + 1e-9));
            assert!((aq[i] - ae[i]).abs() <= 0.5 * quanta_a[i] * (1.0 + 1e-9));
        }
    }
}

#[test]
fn bias_scale_factor_and_misalignment_are_applied() {
    // Increment model: out = (I + S + M) v + b h (sinsbench_imu::errors). With a 2pi roll the
    // exact increments are known from the ideal IMU; the error model is linear, so the
    // difference is (S + M) v + b h to rounding (1e-15 relative of |v|).
    let plan = mixed_plan();
    let toml = r#"
        rate_hz = 200
        [gyro_errors]
        bias_deg_h = [1.0, -2.0, 0.5]
        scale_factor_ppm = [100.0, -50.0, 0.0]
        misalignment_urad = [[0.0, 10.0, 0.0], [0.0, 0.0, -20.0], [5.0, 0.0, 0.0]]
        [accel_errors]
        bias_mps2 = [1e-3, 0.0, -2e-3]
        scale_factor_ppm = [0.0, 300.0, 0.0]
    "#;
    let mut imu = imu_from(&plan, toml);
    let ideal = imu.clone();
    let bias_g = Vector3::new(1.0, -2.0, 0.5).map(sins_core::units::deg_h_to_rad_s);
    let m = nalgebra::Matrix3::new(100e-6, 10e-6, 0.0, 0.0, -50e-6, -20e-6, 5e-6, 0.0, 0.0);
    for k in 1..800 {
        let s = imu.next_sample().increments.unwrap();
        let e = ideal.exact_increments(k);
        let want = e.dtheta_body_rad + m * e.dtheta_body_rad + bias_g * 0.005;
        assert!((s.dtheta_body_rad - want).amax() < 1e-17);
        let want_a = e.dv_body_mps
            + Vector3::new(0.0, 300e-6 * e.dv_body_mps.y, 0.0)
            + Vector3::new(1e-3, 0.0, -2e-3) * 0.005;
        assert!((s.dv_body_mps - want_a).amax() < 1e-15);
    }
}

#[test]
fn white_noise_has_the_configured_density_and_the_seed_reproduces_it() {
    // ARW N (rad/sqrt(s)) gives increments with standard deviation N sqrt(h). With
    // 20000 samples the sample standard deviation is within 1/sqrt(2*20000) = 0.5%
    // (one sigma) of the truth: 3% is six sigma. The VRW likewise.
    let plan = north_axis_plan("[[plan.segment]]\nkind = \"hold\"\nduration_s = 30.0");
    let toml = r#"
        rate_hz = 1000
        seed = 42
        [gyro_errors]
        arw_deg_sqrt_h = [0.1, 0.1, 0.1]
        [accel_errors]
        vrw_mps_sqrt_h = [0.06, 0.06, 0.06]
    "#;
    let mut a = imu_from(&plan, toml);
    let mut b = imu_from(&plan, toml);
    let ideal = a.clone();
    let n = 20_000;
    let (mut s2g, mut s2a) = (0.0, 0.0);
    for k in 1..=n {
        let sa = a.next_sample().increments.unwrap();
        let sb = b.next_sample().increments.unwrap();
        assert_eq!(sa, sb, "same seed, same stream");
        let e = ideal.exact_increments(k);
        s2g += (sa.dtheta_body_rad - e.dtheta_body_rad).x.powi(2);
        s2a += (sa.dv_body_mps - e.dv_body_mps).z.powi(2);
    }
    let sd_g = (s2g / n as f64).sqrt();
    let sd_a = (s2a / n as f64).sqrt();
    let want_g = deg_to_rad(0.1) / 60.0 * 1e-3f64.sqrt();
    let want_a = 0.06 / 60.0 * 1e-3f64.sqrt();
    assert!((sd_g / want_g - 1.0).abs() < 0.03, "{sd_g} vs {want_g}");
    assert!((sd_a / want_a - 1.0).abs() < 0.03, "{sd_a} vs {want_a}");
    let mut c = imu_from(&plan, &toml.replace("seed = 42", "seed = 43"));
    assert_ne!(c.next_sample(), imu_from(&plan, toml).next_sample());
}
