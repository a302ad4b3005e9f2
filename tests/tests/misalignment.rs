//! The instruments' misalignments in the model fit (docs/physics.md#misalignment): an IMU
//! whose triads are not orthogonal to the body axes (the emulator's sensor matrix
//! `M = I + diag(k) + m`) navigates the three-roll plan; the fit estimates the
//! off-diagonal terms beside the delays and biases.

use sinsbench_nav::report::{FittedParameter, Identity, ModelFit};
use sinsbench_scenario::Scenario;
use sinsbench_tests::root;
use std::sync::Arc;

/// The misalignments of the emulated IMU (µrad, row = measuring axis, column = sensed
/// body axis), chosen away from any other test's values.
const ACCEL_URAD: [[f64; 3]; 3] = [
    [0.0, 310.0, -145.0],
    [-270.0, 0.0, 95.0],
    [60.0, -410.0, 0.0],
];
const GYRO_URAD: [[f64; 3]; 3] = [
    [0.0, -230.0, 175.0],
    [380.0, 0.0, -55.0],
    [-120.0, 240.0, 0.0],
];

/// The accelerometers' misalignments of an IMU whose accelerometer triad defines its
/// body axes (axis 1 along accelerometer 1, axis 2 in the plane of 1 and 2): the lower
/// terms of `ACCEL_URAD`.
const ACCEL_LOWER_URAD: [[f64; 3]; 3] = [[0.0, 0.0, 0.0], [-270.0, 0.0, 0.0], [60.0, -410.0, 0.0]];

/// The three-roll scenario with misaligned instruments and the fit's `estimate` lines.
fn misaligned_three_roll(
    accel_urad: [[f64; 3]; 3],
    gyro_urad: [[f64; 3]; 3],
    estimate: &str,
) -> Scenario {
    let text = std::fs::read_to_string(root().join("scenarios/model_fit_three_roll.toml")).unwrap();
    let m = |rows: [[f64; 3]; 3]| {
        let r: Vec<String> = rows.iter().map(|r| format!("{r:?}")).collect();
        format!("misalignment_urad = [{}]", r.join(", "))
    };
    let (head, tail) = text.split_once("\n[nav.estimate]\n").unwrap();
    let tail = tail
        .lines()
        .filter(|l| {
            !["scale_factors", "delays", "misalignments"]
                .iter()
                .any(|k| l.starts_with(k))
        })
        .collect::<Vec<_>>()
        .join("\n");
    let text = format!(
        "{head}\n[imu.accel_errors]\n{}\n[imu.gyro_errors]\n{}\n\n[nav.estimate]\n{estimate}\n{tail}\n",
        m(accel_urad),
        m(gyro_urad)
    );
    Scenario::parse("misaligned.toml", &text).unwrap()
}

fn fit(sc: &Scenario) -> ModelFit {
    let id = Identity {
        scenario: sc.path.clone(),
        run_id: "in-process".into(),
        algorithm: "sinsbench".into(),
    };
    let (r, _) = sinsbench_nav::run_in_process(
        Arc::new(sc.plan().unwrap()),
        sc.imu_params().unwrap(),
        sc.nav_options().unwrap(),
        sc.tail_s(),
        &id,
    );
    let fit = r.predicted.model_fit.expect("a model fit");
    assert!(fit.error.is_none(), "{fit:?}");
    fit
}

fn param<'a>(f: &'a ModelFit, name: &str) -> &'a FittedParameter {
    f.parameters
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("{name} not in {:?}", f.parameters))
}

/// The worst delay error (ns) against the scenario's delays.
fn worst_delay_error_ns(sc: &Scenario, f: &ModelFit) -> f64 {
    let d = &sc.imu_params().unwrap().delays;
    let truth = d.accel_delay_ns.iter().chain(&d.gyro_delay_ns);
    ["tau_a1", "tau_a2", "tau_a3", "tau_g1", "tau_g2", "tau_g3"]
        .iter()
        .zip(truth)
        .map(|(n, t)| (param(f, n).value.expect(n) - *t as f64).abs())
        .fold(0.0, f64::max)
}

#[test]
fn misaligned_instruments_are_fitted_with_the_delays() {
    // docs/physics.md#misalignment: a misalignment m_ij adds m_ij s_j(t - tau_j) to
    // axis i, so on the rolls (30 deg/s) the gyros' 100s of µrad look like a delay
    // of m_ij w_j / (dw_j/dt) and the accelerometers' like a tilt that turns with the
    // roll. Left out of the fit they bias the delays by far more than 1 µs.
    let without = misaligned_three_roll(ACCEL_URAD, GYRO_URAD, "delays = true");
    let f0 = fit(&without);
    let off = worst_delay_error_ns(&without, &f0);
    assert!(
        off > 1000.0,
        "the misalignments should show: worst {off} ns"
    );

    let sc = misaligned_three_roll(ACCEL_URAD, GYRO_URAD, "delays = true\nmisalignments = true");
    let f = fit(&sc);
    assert!(f.converged, "{f:?}");
    // All 12 delays and biases and all 12 misalignments: the three rolls turn every
    // body axis through gravity and about every axis (docs/physics.md#misalignment).
    assert_eq!(
        (f.rank, f.parameters.len()),
        (24, 24),
        "{:?}",
        f.unobservable
    );
    // 1 ns: the no-noise target of the fit (docs/physics.md#model-fit; the record
    // agrees with the linear model to ~1e-7 relative, 0.1 ns on these delays).
    let worst = worst_delay_error_ns(&sc, &f);
    assert!(
        worst < 1.0,
        "worst delay error {worst} ns (without: {off} ns)"
    );
    // 1e-3 µrad: what 1 ns is to the delays, a rate of 30 deg/s times 1 ns is 5e-4 µrad
    // of the gyros' misalignment; the accelerometers' are seen against g with the same
    // record floor (docs/physics.md#model-fit).
    for (t, rows) in [("a", ACCEL_URAD), ("g", GYRO_URAD)] {
        for (i, row) in rows.iter().enumerate() {
            for (j, truth) in row.iter().enumerate().filter(|(j, _)| *j != i) {
                let name = format!("m_{t}{}{}", i + 1, j + 1);
                let p = param(&f, &name);
                let err = p.value.unwrap() - truth;
                assert!(err.abs() < 1e-3, "{name}: {:?} for {truth} urad", p.value);
            }
        }
    }
}

#[test]
fn with_the_alignment_the_accelerometers_define_the_body_axes() {
    // docs/physics.md#misalignment: a mount rotation turns both triads alike, so with
    // the alignment fitted the accelerometers define the body axes and their upper
    // terms are not fitted. An IMU built that way (its accelerometers' upper terms
    // zero) is then described exactly: every fitted parameter is observed and comes
    // back, the mount and zeros at zero.
    let sc = misaligned_three_roll(
        ACCEL_LOWER_URAD,
        GYRO_URAD,
        "delays = true\nmisalignments = true\nalignment = true",
    );
    let f = fit(&sc);
    assert!(f.converged, "{f:?}");
    let names: Vec<&str> = f.parameters.iter().map(|p| p.name.as_str()).collect();
    for upper in ["m_a12", "m_a13", "m_a23"] {
        assert!(!names.contains(&upper), "{names:?}");
    }
    assert_eq!(f.rank, f.parameters.len(), "{:?}", f.unobservable);
    // The same 1 ns and 1e-3 µrad as without the alignment (the test above).
    let worst = worst_delay_error_ns(&sc, &f);
    assert!(worst < 1.0, "worst delay error {worst} ns");
    for (t, rows) in [("a", ACCEL_LOWER_URAD), ("g", GYRO_URAD)] {
        for (i, row) in rows.iter().enumerate() {
            for (j, truth) in row.iter().enumerate().filter(|(j, _)| *j != i) {
                let name = format!("m_{t}{}{}", i + 1, j + 1);
                if let Some(p) = f.parameters.iter().find(|p| p.name == name) {
                    let err = p.value.unwrap() - truth;
                    assert!(err.abs() < 1e-3, "{name}: {:?} for {truth} urad", p.value);
                }
            }
        }
    }
    // The mount and the horizontal middle axis's zero are exact: 1e-3 µrad as for the
    // misalignments. A vertical outer axis's zero is a heading seen only through the
    // Earth rate (docs/physics.md#alignment): the fit's floor weights (docs/physics.md#model-fit) give it
    // a 1σ of 0.2 µrad, and it is held to 3 of those.
    for name in ["mount_1", "mount_2", "mount_3", "zero_axis2"] {
        let v = param(&f, name).value.unwrap();
        assert!(v.abs() < 1e-3, "{name}: {v} urad");
    }
    let p = param(&f, "zero_axis1");
    let (v, sigma) = (p.value.unwrap(), p.sigma.unwrap());
    assert!(v.abs() < 3.0 * sigma, "zero_axis1: {v} ± {sigma} urad");
}
