//! The full nonlinear SINS against the paper's predictions (docs/physics.md#linear-model), the linear
//! error model and the numerical floor of the mechanization.

use sins_core::units::{deg_to_rad, rad_s_to_deg_h};
use sinsbench_imu::{ImuParams, OutputForm};
use sinsbench_motion::Plan;
use sinsbench_nav::predictions::{
    heading_drift_from_nu_up, mean_gyro_forcing, rocking_mean_nu_up, rocking_mean_nu_up_small,
    three_roll_estimate,
};
use sinsbench_nav::report::{Identity, SeriesPoint};
use sinsbench_nav::{KnownDelays, NavOptions, Report};
use sinsbench_tests::{north_axis_plan, plan_from};
use std::f64::consts::TAU;
use std::sync::Arc;

const ROLL: &str = r#"
[[plan.segment]]
kind = "hold"
duration_s = 2.0
[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 30.0
accel_deg_s2 = 30.0
[[plan.segment]]
kind = "hold"
duration_s = 2.0
"#;

fn imu(rate_hz: u32, form: OutputForm, accel_ns: [i64; 3], gyro_ns: [i64; 3]) -> ImuParams {
    let mut p = ImuParams::ideal(rate_hz, form);
    p.delays.accel_delay_ns = accel_ns;
    p.delays.gyro_delay_ns = gyro_ns;
    p
}

fn run(plan: &Plan, p: ImuParams) -> Report {
    run_in_process(Arc::new(plan.clone()), p, NavOptions::default(), 0.0).0
}

/// An in-process run of `plan`: the report and the error series.
fn run_in_process(
    plan: Arc<Plan>,
    p: ImuParams,
    opts: NavOptions,
    tail_s: f64,
) -> (Report, Vec<SeriesPoint>) {
    sinsbench_nav::run_in_process(plan, p, opts, tail_s, &Identity::default())
}

/// Velocity change of the (only) roll segment, ENU.
fn roll_step(r: &Report) -> [f64; 3] {
    r.segments
        .iter()
        .find(|s| s.kind == "roll")
        .unwrap()
        .dv_enu_mps
}

#[test]
fn numerical_floor_of_ten_rolls() {
    // Ten 2pi rolls at 1 kHz without delays or instrument errors: every error is the
    // mechanization's own. Targets (docs/benchmarks.md#targets): velocity < 1e-7 m/s, attitude < 1e-9 rad.
    // (Measured: 7e-9 m/s and 1e-13 rad; the residual velocity is the third-order
    // rotation term w^3 h^3 g t / 24 of sinsbench_nav::strapdown.)
    let plan = north_axis_plan(&ROLL.replace("turns = 1", "turns = 10"));
    let r = run(&plan, imu(1000, OutputForm::Increments, [0; 3], [0; 3]));
    let v = nalgebra::Vector3::from(r.final_errors.vel_err_enu_mps).norm();
    let a = nalgebra::Vector3::from(r.final_errors.att_err_enu_rad).norm();
    assert!(v < 1e-7, "velocity error {v:e} m/s");
    assert!(a < 1e-9, "attitude error {a:e} rad");
}

fn rocking_plan(amplitude_deg: f64, frequency_hz: f64, psi0_deg: f64, duration_s: f64) -> Plan {
    // Instrument axis 2 at heading psi0 (clockwise) from the North rocking axis: the
    // mount turns the body counterclockwise by -psi0 about Up.
    plan_from(&format!(
        r#"
        [site]
        latitude_deg = 55.75
        longitude_deg = 37.62
        height_m = 150.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [table.mount]
        euler_zyx_deg = [{yaw}, 0.0, 0.0]
        [[plan.segment]]
        kind = "rocking"
        axis = 1
        amplitude_deg = {amplitude_deg}
        frequency_hz = {frequency_hz}
        duration_s = {duration_s}
        ramp_s = {ramp}
        "#,
        yaw = -psi0_deg,
        ramp = ramp_s(frequency_hz)
    ))
}

/// Amplitude ramps of the rocking runs: one second or one period, whichever is longer.
fn ramp_s(frequency_hz: f64) -> f64 {
    (1.0 / frequency_hz).max(1.0)
}

fn precession_plan(preset: &str) -> Plan {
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
        {preset}
        cone_angle_deg = 30.0
        duration_s = 60.0
        accel_deg_s2 = 36.0
        "#
    ))
}

#[test]
fn numerical_floor_of_rocking_and_precession() {
    // 60 s runs at 1 kHz, no delays: heading drift below 1e-4 deg/h (target: 100x
    // below the 0.01 deg/h that matters to a navigation-grade system).
    let opts = NavOptions::default();
    for (name, plan) in [
        ("rocking", rocking_plan(8.0, 2.0, 45.0, 60.0)),
        ("precession", precession_plan("preset = \"one_to_two\"")),
    ] {
        let (r, _) = run_in_process(
            Arc::new(plan),
            imu(1000, OutputForm::Increments, [0; 3], [0; 3]),
            opts.clone(),
            0.0,
        );
        let d = r.heading_drift_deg_h.unwrap();
        assert!(d.abs() < 1e-4, "{name}: heading drift {d:e} deg/h");
    }
}

#[test]
fn two_pi_roll_step_from_accelerometer_and_gyro_delays() {
    // docs/physics.md#roll-step (paper eqs. 12-17): East step
    // 2 pi g tau_a per turn, g the normal gravity at the site; eqs. 18-25: a gyro delay
    // gives the opposite sign; equal delays on all six channels give no step.
    // Tolerance 0.1%: the closed form neglects the Schuler loop and the
    // Coriolis coupling over the ~14 s roll, which are (w_s t)^2/2 ~ 1e-4 and
    // 2 U sin(lat) t ~ 1.7e-3 (the latter turns the step towards North; it changes the
    // East component by its square, ~1e-6).
    let plan = north_axis_plan(ROLL);
    let g = plan.table.gravity_mps2;
    let step = TAU * g * 1e-3;
    let r = run(
        &plan,
        imu(1000, OutputForm::Increments, [1_000_000; 3], [0; 3]),
    );
    let dv = roll_step(&r);
    println!(
        "roll step tau_a: {} vs {step} (rel {:+.2e})",
        dv[0],
        dv[0] / step - 1.0
    );
    assert!(
        (dv[0] / step - 1.0).abs() < 1e-3,
        "accel delay: {} vs {step}",
        dv[0]
    );
    let lin = r.linear_dv(2).unwrap();
    // The linear model agrees with the nonlinear SINS within 1%; both see the
    // Schuler and Coriolis terms, so they agree far better (measured: 1e-7).
    assert!((lin[0] / dv[0] - 1.0).abs() < 1e-2);

    let r = run(
        &plan,
        imu(1000, OutputForm::Increments, [0; 3], [1_000_000; 3]),
    );
    let dv_g = roll_step(&r);
    assert!(
        (dv_g[0] / -step - 1.0).abs() < 1e-3,
        "gyro delay: {} vs {}",
        dv_g[0],
        -step
    );
    let lin = r.linear_dv(2).unwrap();
    assert!((lin[0] / dv_g[0] - 1.0).abs() < 1e-2);

    let r = run(
        &plan,
        imu(1000, OutputForm::Increments, [1_000_000; 3], [1_000_000; 3]),
    );
    let dv_eq = roll_step(&r);
    println!("roll step tau_g: {}, equal delays: {:e}", dv_g[0], dv_eq[0]);
    assert!(dv_eq[0].abs() < 1e-5 * step, "equal delays: {:e}", dv_eq[0]);

    // Only the gyro along the roll axis (instrument axis 2, North) matters.
    let r = run(
        &plan,
        imu(
            1000,
            OutputForm::Increments,
            [0; 3],
            [1_000_000, 0, 1_000_000],
        ),
    );
    assert!(roll_step(&r)[0].abs() < 1e-5 * step);
}

#[test]
fn the_step_is_independent_of_the_rate_profile_and_three_rolls_give_three_steps() {
    // docs/physics.md#roll-step: the step is 2 pi g tau per turn whatever the rate profile; three roll
    // segments give three equal steps. 0.1% as above.
    let plan = north_axis_plan(
        r#"
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 10.0
        accel_deg_s2 = 5.0
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 90.0
        accel_deg_s2 = 200.0
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 45.0
        accel_deg_s2 = 45.0
        "#,
    );
    let step = TAU * plan.table.gravity_mps2 * 1e-3;
    let r = run(
        &plan,
        imu(1000, OutputForm::Increments, [1_000_000; 3], [0; 3]),
    );
    assert_eq!(r.segments.len(), 3);
    for s in &r.segments {
        assert!(
            (s.dv_enu_mps[0] / step - 1.0).abs() < 1e-3,
            "{}: {}",
            s.label,
            s.dv_enu_mps[0]
        );
        let cf = r.closed_form(s.index).unwrap().dv_enu_mps.unwrap();
        assert!((cf[0] / step - 1.0).abs() < 1e-12);
    }
}

#[test]
fn the_three_roll_plan_recovers_the_accelerometer_delays() {
    // docs/physics.md#three-roll: each instrument axis in turn along
    // the horizontal North roll axis (the IMU remounted between rolls, as on a
    // single-axis bench), s_k = dV_k / (2 pi g), tau_1 = s_2 + s_3 - s_1 etc. With a
    // common gyro delay of 0.25 ms the estimates are the accelerometer delays relative
    // to the gyros (only tau_g_k enters a roll about axis k). Within 1%.
    let tau_a = [500_000, 1_000_000, 2_000_000];
    let tau_g = 250_000;
    // Mounts that put instrument axis k along the roll axis (North).
    let mounts = ["[90.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]", "[0.0, 0.0, -90.0]"];
    let mut s = [0.0; 3];
    let mut s_lin = [0.0; 3];
    let mut g = 0.0;
    for (k, mount) in mounts.iter().enumerate() {
        let plan = plan_from(&format!(
            r#"
            [site]
            latitude_deg = 55.75
            longitude_deg = 37.62
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            [table.mount]
            euler_zyx_deg = {mount}
            {ROLL}
            "#
        ));
        let axis_body = plan.segments[0].profiles.len();
        assert_eq!(axis_body, 1);
        g = plan.table.gravity_mps2;
        let r = run(&plan, imu(1000, OutputForm::Increments, tau_a, [tau_g; 3]));
        s[k] = roll_step(&r)[0] / (TAU * g);
        s_lin[k] = r.linear_dv(2).unwrap()[0] / (TAU * g);
    }
    let est = three_roll_estimate(s);
    let est_lin = three_roll_estimate(s_lin);
    println!("three-roll: estimates {est:?} (linear model {est_lin:?})");
    for i in 0..3 {
        let want = (tau_a[i] - tau_g) as f64 * 1e-9;
        assert!(
            (est[i] / want - 1.0).abs() < 1e-2,
            "axis {}: {} vs {want}",
            i + 1,
            est[i]
        );
        assert!((est_lin[i] / est[i] - 1.0).abs() < 1e-2);
    }
    assert!(g > 9.8);
}

/// Heading drift over the steady part of a rocking run, measured and linear, and the
/// report's own closed form (J1 law from the plan's geometry).
fn rocking_drift(plan: Plan, frequency_hz: f64, dtau_ns: i64) -> (f64, f64, f64) {
    let ramp = ramp_s(frequency_hz);
    let opts = NavOptions {
        drift_window_s: Some((ramp, plan.duration_s() - ramp)),
        ..NavOptions::default()
    };
    let (r, _) = run_in_process(
        Arc::new(plan),
        imu(2000, OutputForm::Increments, [0; 3], [dtau_ns, 0, 0]),
        opts,
        0.0,
    );
    (
        r.heading_drift_deg_h.unwrap(),
        r.predicted
            .linear_model
            .as_ref()
            .unwrap()
            .heading_drift_deg_h
            .unwrap(),
        r.closed_form(1).unwrap().heading_drift_deg_h.unwrap_or(0.0),
    )
}

#[test]
fn rocking_gives_the_j1_heading_drift() {
    // docs/physics.md#rocking-j1 (paper eqs. 26-31):
    // mean nu_3 = kappa0 w^2 J1(kappa0) sin(2 psi0) dtau / 2, heading drift = -mean nu_3
    // (sinsbench_nav::predictions). dtau = 10 us keeps the drift (1.6 deg/h at 8 deg, 2 Hz)
    // 1e4 times above the numerical floor; the fit over 28 s of steady rocking sees the
    // oscillating part of the heading error (amplitude ~ dtau kappa0 w) at a relative
    // level below 1e-3. Tolerance 1%.
    let dtau = 10_000;
    for (amp_deg, f_hz) in [(8.0, 2.0), (30.0, 0.5)] {
        let (kappa0, w) = (deg_to_rad(amp_deg), TAU * f_hz);
        let want = rad_s_to_deg_h(heading_drift_from_nu_up(rocking_mean_nu_up(
            kappa0,
            w,
            deg_to_rad(45.0),
            dtau as f64 * 1e-9,
        )));
        let (got, lin, report) = rocking_drift(rocking_plan(amp_deg, f_hz, 45.0, 30.0), f_hz, dtau);
        // The report derives psi0 from the mount: the same law to rounding.
        assert!(
            (report / want - 1.0).abs() < 1e-12,
            "report {report} vs {want}"
        );
        println!(
            "rocking {amp_deg} deg {f_hz} Hz: SINS {got:.6} linear {lin:.6} J1 law {want:.6} deg/h"
        );
        assert!(
            (got / want - 1.0).abs() < 1e-2,
            "{amp_deg} deg at {f_hz} Hz: {got} vs {want} deg/h"
        );
        assert!((lin / got - 1.0).abs() < 1e-2, "linear {lin} vs SINS {got}");
        if amp_deg == 30.0 {
            // At 30 deg the small-amplitude form is off by kappa0^2/8 = 3.4%: the test
            // tells the exact law from the approximation.
            let small = rad_s_to_deg_h(heading_drift_from_nu_up(rocking_mean_nu_up_small(
                kappa0,
                w,
                deg_to_rad(45.0),
                dtau as f64 * 1e-9,
            )));
            assert!(
                (got / small - 1.0).abs() > 2e-2,
                "{got} vs small-amplitude {small}"
            );
        }
    }
    // psi0 = 0: sin(2 psi0) = 0, no drift (below 1% of the 45 deg value).
    let (got0, _, _) = rocking_drift(rocking_plan(8.0, 2.0, 0.0, 30.0), 2.0, dtau);
    let (got45, _, _) = rocking_drift(rocking_plan(8.0, 2.0, 45.0, 30.0), 2.0, dtau);
    println!("rocking psi0 = 0: {got0:e} deg/h (45 deg: {got45})");
    assert!(
        got0.abs() < 1e-2 * got45.abs(),
        "psi0 = 0: {got0} vs {got45} deg/h"
    );
}

#[test]
fn precession_drift_matches_the_mean_forcing() {
    // docs/physics.md#precession: the reference value is the time average of
    // D_xp nu_p over the motion, computed from the truth; the SINS attitude error grows
    // as psi' = -nu (linear_model). Over the 60 s cruise the horizontal tilt rate of the
    // SINS, fitted by least squares, must match -mean(nu) within 1%: Schuler coupling
    // over 60 s is (w_s t)^2/6 ~ 1e-3 and Earth rate u t ~ 4e-3 rotates it slightly.
    let plan = precession_plan("preset = \"one_to_two\"");
    let seg = plan.segments[0].clone();
    let ramp = (seg.duration_s - 60.0) / 2.0;
    let (t0, t1) = (seg.start_s + ramp, seg.start_s + ramp + 60.0);
    let dtau = [10_000, -10_000, 0];
    let mean = mean_gyro_forcing(&plan, t0, t1, 200_000, &dtau.map(|x| x as f64 * 1e-9));
    let opts = NavOptions {
        series_every_s: Some(0.05),
        ..NavOptions::default()
    };
    let (r, series) = run_in_process(
        Arc::new(plan),
        imu(1000, OutputForm::Increments, [0; 3], dtau),
        opts,
        0.0,
    );
    let reported = r
        .closed_form(1)
        .unwrap()
        .mean_gyro_forcing_enu_deg_h
        .unwrap();
    // The report's mean uses 64 points per period instead of 200000 in all: both are
    // exact for the trigonometric polynomial over whole periods, to 1e-6 here.
    assert!((rad_s_to_deg_h(mean.x) - reported[0]).abs() < 1e-6 * rad_s_to_deg_h(mean.norm()));
    let mut fits = [sinsbench_nav::errors::LineFit::default(); 2];
    for p in series.iter().filter(|p| p.t_s >= t0 && p.t_s <= t1) {
        fits[0].push(p.t_s, p.att_err_enu_rad[0]);
        fits[1].push(p.t_s, p.att_err_enu_rad[1]);
    }
    let rate = [fits[0].slope().unwrap(), fits[1].slope().unwrap()];
    let want = [-mean.x, -mean.y];
    let err = ((rate[0] - want[0]).powi(2) + (rate[1] - want[1]).powi(2)).sqrt();
    let mag = (want[0].powi(2) + want[1].powi(2)).sqrt();
    println!(
        "precession tilt rate {rate:?} vs -mean forcing {want:?} (rel {:.2e})",
        err / mag
    );
    assert!(
        err < 1e-2 * mag,
        "tilt rate {rate:?} vs -mean forcing {want:?}"
    );
    // The detuned ratio averages to (almost) nothing over whole beats (see
    // tests/precession_resonance.rs); here it is enough that the resonant drift is real:
    // at least 1e3 times the numerical floor of 1e-4 deg/h.
    assert!(rad_s_to_deg_h(mag) > 0.1);
}

#[test]
fn compensation_of_known_delays_removes_the_roll_step() {
    // docs/physics.md#compensation: with the true delays given, the velocity step of a 2pi
    // roll must shrink by at least 100x (docs/benchmarks.md#targets).
    let plan = north_axis_plan(ROLL);
    let accel = [1_000_000, 700_000, 1_300_000];
    let gyro = [200_000, -100_000, 300_000];
    let p = imu(1000, OutputForm::Increments, accel, gyro);
    let raw = roll_step(&run(&plan, p.clone()))[0];
    let opts = NavOptions {
        compensate: Some(KnownDelays {
            accel_delay_ns: accel,
            gyro_delay_ns: gyro,
        }),
        ..NavOptions::default()
    };
    let (r, _) = run_in_process(Arc::new(plan), p, opts, 0.0);
    let comp = roll_step(&r)[0];
    println!(
        "compensation: raw {raw:e}, compensated {comp:e}, ratio {:.0}",
        raw / comp
    );
    assert!(
        comp.abs() * 100.0 < raw.abs(),
        "compensated {comp:e} vs raw {raw:e}"
    );
}

#[test]
fn dependence_on_sample_form_and_rate() {
    // A user asks how much the results depend on increments vs rates and on 200 Hz vs
    // 2 kHz: measured here, on the 2pi roll with tau_a = 1 ms (step 0.0617 m/s) and on
    // the floor without delays. Measured (increments / rates), printed by this test:
    //   step / (2 pi g tau) - 1:  200 Hz  -4.61e-5 / -4.47e-5;  2 kHz  -4.74e-5 / -4.74e-5
    //   floor |dv| (m/s):         200 Hz   8.4e-8  /  1.7e-7;   2 kHz   7.5e-11 / 1.6e-10
    // The -4.7e-5 common to all is physics, not numerics (Schuler and Coriolis terms the
    // closed form neglects; the linear model reproduces it). The step depends on form
    // and rate by < 3e-6 of its size; the floor scales as h^3 (the third-order rotation
    // residual of the mechanization) and is twice as large from rates.
    let plan = north_axis_plan(ROLL);
    let step = TAU * plan.table.gravity_mps2 * 1e-3;
    let mut steps = vec![];
    for rate in [200, 2000] {
        for form in [OutputForm::Increments, OutputForm::Rates] {
            let dv = roll_step(&run(&plan, imu(rate, form, [1_000_000; 3], [0; 3])))[0];
            let floor = nalgebra::Vector3::from(
                run(&plan, imu(rate, form, [0; 3], [0; 3]))
                    .final_errors
                    .vel_err_enu_mps,
            )
            .norm();
            println!(
                "{rate:>5} Hz {form:?}: step/2pi g tau - 1 = {:+.3e}, floor {floor:.2e} m/s",
                dv / step - 1.0
            );
            assert!((dv / step - 1.0).abs() < 1e-3);
            assert!(floor < 1e-6);
            steps.push(dv);
        }
    }
    let spread = steps.iter().cloned().fold(f64::MIN, f64::max)
        - steps.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread < 1e-5 * step, "spread {spread:e}");
}
