//! Behaviour is unchanged by construction: every shipped scenario, run in-process (the
//! whole table, IMU and navigator in this process, the same code path as
//! `nav-client --in-process`), gives the report and the series kept under
//! `tests/fixtures/in-process/<scenario>/`, produced by the code before the crates were
//! restructured. Every text and integer compares equal; every number within
//! [`REL`] relative or the floor of its unit ([`floor`]), below. Only the run id and the
//! wall-clock fields may differ; an in-process run has neither (run id "in-process", no
//! arrival rate), so nothing is masked.
//!
//! The floors. The emulated IMU's increments are exact to their quadrature bound
//! (1e-13 relative per sample, docs/physics.md#imu-exactness), not to the bit: a change
//! of method within that bound (the interpolant per block of samples) moves every
//! navigation number by what the navigator accumulates of it, as it accumulates its own
//! rounding. Measured when that method came in, the largest moves over the shipped
//! scenarios were 9.8e-11 m/s (the 1 h run's velocity error, 0.08 m/s), 7.4e-8 m (its
//! position error, 103 m), 1.8e-14 rad, 1.3e-10 deg/h (a heading drift of 0.008 deg/h),
//! 7e-6 ns (a delay difference), 1.8e-9 of chi²/dof (0.011), 2.5e-5 of its sigma for a
//! fitted parameter and 1e-15 of `sqrt(C_ii C_jj)` for a covariance entry. Each floor
//! is 40 to 150 times the largest move, and far below the smallest effect a scenario
//! shows (a 1 µs delay moves a roll step by ~5e-6 m/s, 500 times the velocity floor; a
//! fitted parameter is known to its sigma, 1000 times its floor): a change of
//! behaviour still fails, rounding does not.
//!
//! Six changes of behaviour were made on purpose since, and the fixtures' fields they
//! touch were updated then and nothing else: each segment's `heading_drift_deg_h` is
//! fitted over its steady part only (docs/physics.md#rocking-j1: the ramps bias it),
//! precession segments report `attitude_drift_enu_deg_h`, the model fit predicts the
//! position error with its second-order kinematics (docs/physics.md#model-fit;
//! `predicted.model_fit` of model_fit_three_roll), and its Jacobian takes the sensed
//! values' time derivative analytically instead of by a central difference (the same
//! object; its values moved by 1e-7 relative and less, where the iteration stopped).
//! Fifth, every sample's time is `SampleClock::t_s(k) = k / rate` everywhere (the
//! scorer, the linear model, the model fit and the compensation had `k * (1 / rate)`,
//! an ulp off on about 13 % of indices at 1 kHz), and the fixtures were regenerated:
//! the navigation errors at a given sample are bit for bit the same; 6 551 of the
//! 51 050 series rows moved by one sample (the decimation compares `t_k` with a
//! multiple of `series_every_s`, and `k * h` had rounded past it); what is fitted over
//! the series moved by at most 4.9e-15 m/s and 7.2e-15 deg/h; the linear model's
//! prediction by at most 2.6e-11 m/s and 1.7e-8 m (the 1 h run's final errors,
//! 0.04 m/s and 103 m), the model fit's delays by 2.1e-8 ns.
//!
//! Sixth, the model fit's prediction carries the second-order terms it lacked (the
//! sensor errors turned into the computed frame, the transport rate of the velocity
//! error, gravity through the exact rotation, every parameter's derivative of them) and
//! the attitude state is taken from the measured error by exact composition with the
//! position angle, in the record and in the linear model's reported attitude error
//! (docs/physics.md#model-fit); the position floor covers the navigator's own rounding
//! of latitude and longitude (3.5e-8 m over an epoch of 100 steps); the fit reports its
//! consistency gate and its covariance.
//! The fixtures were rewritten (`SINSBENCH_WRITE_FIXTURES=1`): model_fit_three_roll's
//! delays moved by at most 0.22 ns, each towards the emulated value (the worst error
//! from 0.23 to 0.03 ns), its biases by at most 0.7e-6 deg/h and 1.2e-9 m/s² (each now
//! within 0.05 of its floor 1σ), chi²/dof from 0.082 to 0.011; the linear model's
//! attitude errors by the second-order composition, 1.4e-13 rad at most, and its heading
//! drift by 2e-5 relative at most (model_fit_three_roll's, whose position errors are
//! the largest with attitude errors); nothing else. (When the fit's position angle and
//! transport rate came to share the linear model's function, ten of
//! model_fit_three_roll's numbers moved in their last digit, 1e-15 relative.)
//!
//! The linear model's prediction (`predicted.linear_model`, the series' `lin_*`
//! columns) reads the delayed motion from the samples around the delayed time
//! (docs/physics.md#linear-model, "Evaluating the forcing"), where the fixtures'
//! code evaluated the motion at the rounded time `t - tau`. The two agree to the
//! rounding of that time: an effective delay error of up to `ulp(t) / 2`, i.e. a
//! relative error of `ulp(t) / (2 tau)` (3.6e-9 for a 1 µs delay at 60 s), plus the
//! cancellation floor of `f(t - tau) - f(t)`. Those numbers must agree within
//! [`LINEAR_REL`] relative plus an absolute floor per unit ([`linear_floor`]).

use sinsbench_scenario::Scenario;
use std::path::Path;
use std::sync::Arc;

fn run(name: &str) -> (String, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let rel = format!("scenarios/{name}.toml");
    let mut sc = Scenario::load(&root.join(&rel)).unwrap_or_else(|e| panic!("{e}"));
    // Reports name the scenario as it was given on the command line.
    sc.path = rel;
    let plan = Arc::new(sc.plan().unwrap());
    let id = sinsbench_nav::report::Identity {
        scenario: sc.path.clone(),
        run_id: "in-process".into(),
        algorithm: "sinsbench".into(),
    };
    let (report, series) = sinsbench_nav::run_in_process(
        plan,
        sc.imu_params().unwrap(),
        sc.nav_options().unwrap(),
        sc.tail_s(),
        &id,
    );
    (
        serde_json::to_string_pretty(&report).unwrap(),
        sinsbench_nav::report::series_csv(&series),
    )
}

fn fixture(name: &str) -> (String, String) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/in-process")
        .join(name);
    let json = std::fs::read_to_string(dir.join("report.json")).unwrap();
    let csv = std::fs::read_to_string(dir.join("series.csv")).unwrap();
    (json, csv)
}

/// Relative agreement of the linear model's numbers with the fixtures: above the
/// largest time-rounding error of the fixtures' direct evaluation in the shipped
/// scenarios (1.6e-8 measured, precession's heading drift, 1 µs gyro delays).
const LINEAR_REL: f64 = 5e-8;

/// Absolute floor of the agreement by unit (the field name's suffix): far below the
/// smallest delay effect the scenarios show (a 1 µs delay moves a roll step by ~5e-6
/// m/s), and above the measured differences of results that cancel to ~1e-13 m/s
/// (equal delays) where a relative bound means nothing.
fn linear_floor(name: &str) -> f64 {
    if name.ends_with("_mps") {
        1e-12
    } else if name.ends_with("_m") {
        1e-11
    } else if name.ends_with("_rad") {
        1e-15
    } else if name.ends_with("_deg_h") {
        1e-11
    } else {
        0.0
    }
}

fn close(name: &str, a: f64, b: f64) -> bool {
    (a - b).abs() <= LINEAR_REL * a.abs().max(b.abs()) + linear_floor(name)
}

/// Relative agreement of every other number: 1e-12, above the rounding of a few
/// operations and exact for every integer the reports hold (sample counts below 1e12).
const REL: f64 = 1e-12;

/// The absolute floor of a number's agreement by its unit (the field name's suffix;
/// see the module docs for how each was set): `None` for a field without one, which
/// must agree within [`REL`] alone.
fn floor(name: &str) -> Option<f64> {
    if name.ends_with("_mps") {
        Some(1e-8)
    } else if name.ends_with("_m") {
        Some(1e-5)
    } else if name.ends_with("_rad") {
        Some(2e-12)
    } else if name.ends_with("_deg_h") {
        Some(1e-8)
    } else if name.ends_with("_ns") {
        Some(1e-3)
    } else if name == "chi2_per_dof" {
        // Dimensionless: its consistency gate is of order 1.
        Some(1e-7)
    } else {
        None
    }
}

/// A number of the report or the series against the fixture's.
fn within(name: &str, a: f64, b: f64, floor_of: Option<f64>) -> bool {
    let floor = floor_of.or(floor(name)).unwrap_or(0.0);
    a == b || (a - b).abs() <= REL * a.abs().max(b.abs()) + floor
}

/// Compares two reports: texts and integers exactly, the linear model's prediction
/// within its tolerance above, every other number [`within`] its floor. Returns the
/// differing paths.
fn report_diff(
    got: &serde_json::Value,
    want: &serde_json::Value,
    path: &str,
    field: &str,
    out: &mut Vec<String>,
) {
    use serde_json::Value;
    let linear = path.starts_with(".predicted.linear_model");
    match (got, want) {
        (Value::Object(a), Value::Object(b)) => {
            if a.len() != b.len() || a.keys().any(|k| !b.contains_key(k)) {
                out.push(format!("{path}: keys differ"));
                return;
            }
            // A fitted parameter's value is known to its sigma: within a thousandth of it.
            let sigma = b.get("sigma").and_then(Value::as_f64);
            for (k, v) in a {
                let p = format!("{path}.{k}");
                match (k.as_str(), v.as_f64(), b[k].as_f64(), sigma) {
                    ("value", Some(x), Some(y), Some(sd)) if !linear => {
                        if !within(k, x, y, Some(1e-3 * sd)) {
                            out.push(format!("{p}: {x:e} vs {y:e} (sigma {sd:e})"));
                        }
                    }
                    ("covariance", ..) if !linear => covariance_diff(v, &b[k], &p, out),
                    _ => report_diff(v, &b[k], &p, k, out),
                }
            }
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                report_diff(x, y, &format!("{path}[{i}]"), field, out);
            }
        }
        (Value::Number(a), Value::Number(b)) if linear => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            if !close(field, a, b) {
                out.push(format!("{path}: {a:e} vs {b:e}"));
            }
        }
        (Value::Number(x), Value::Number(y)) if x.is_f64() || y.is_f64() => {
            let (a, b) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if !within(field, a, b, None) {
                out.push(format!("{path}: {a:e} vs {b:e}"));
            }
        }
        _ if got != want => out.push(format!("{path}: {got} vs {want}")),
        _ => {}
    }
}

/// Compares two covariance matrices: entry `(i, j)` within 1e-13 of
/// `sqrt(C_ii C_jj)` of the fixture's (its correlation to 1e-13).
fn covariance_diff(
    got: &serde_json::Value,
    want: &serde_json::Value,
    path: &str,
    out: &mut Vec<String>,
) {
    let rows = |m: &serde_json::Value| -> Option<Vec<Vec<f64>>> {
        m.as_array()?
            .iter()
            .map(|r| r.as_array()?.iter().map(|x| x.as_f64()).collect())
            .collect()
    };
    let (Some(a), Some(b)) = (rows(got), rows(want)) else {
        out.push(format!("{path}: not a matrix"));
        return;
    };
    if a.len() != b.len()
        || a.iter()
            .zip(&b)
            .any(|(x, y)| x.len() != y.len() || x.len() != b.len())
    {
        out.push(format!("{path}: shapes differ"));
        return;
    }
    for i in 0..b.len() {
        for j in 0..b.len() {
            let scale = (b[i][i] * b[j][j]).abs().sqrt();
            if !within("covariance", a[i][j], b[i][j], Some(1e-13 * scale)) {
                out.push(format!("{path}[{i}][{j}]: {:e} vs {:e}", a[i][j], b[i][j]));
            }
        }
    }
}

/// Compares two series: every column [`within`] its floor, the linear model's within the
/// tolerance above, relative to the column's largest value: an error of the effective
/// delay scales the whole history of the prediction (the steps it accumulated), so a
/// value passing through zero keeps the error of the steps before it.
fn series_diff(got: &str, want: &str) -> Vec<String> {
    let mut out = Vec::new();
    let (g, w): (Vec<&str>, Vec<&str>) = (got.lines().collect(), want.lines().collect());
    if g.len() != w.len() || g.first() != w.first() {
        return vec![format!(
            "{} vs {} lines, or other columns",
            g.len(),
            w.len()
        )];
    }
    let header: Vec<&str> = g[0].split(',').collect();
    let num = |x: &str| x.parse::<f64>().unwrap_or(f64::NAN);
    let scale: Vec<f64> = (0..header.len())
        .map(|c| {
            w.iter()
                .skip(1)
                .filter_map(|l| l.split(',').nth(c))
                .map(|x| num(x).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    for (n, (a, b)) in g.iter().zip(&w).enumerate().skip(1) {
        for (c, ((name, x), y)) in header
            .iter()
            .zip(a.split(','))
            .zip(b.split(','))
            .enumerate()
        {
            let same = match name.starts_with("lin_") {
                true => (num(x) - num(y)).abs() <= LINEAR_REL * scale[c] + linear_floor(name),
                false => x == y || within(name, num(x), num(y), None),
            };
            if !same {
                out.push(format!("line {n}, {name}: {x} vs {y}"));
            }
        }
    }
    out
}

#[test]
fn every_shipped_scenario_gives_the_fixture_report_and_series() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "toml").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 10, "shipped scenarios: {names:?}");
    // After a change of behaviour made on purpose (and stated above), the fixtures are
    // rewritten with `SINSBENCH_WRITE_FIXTURES=1`; the test then prints what differed
    // and passes.
    let write = std::env::var_os("SINSBENCH_WRITE_FIXTURES").is_some();
    for name in &names {
        let (report, csv) = run(name);
        let (want_report, want_csv) = fixture(name);
        let mut diff = Vec::new();
        report_diff(
            &serde_json::from_str(&report).unwrap(),
            &serde_json::from_str(&want_report).unwrap(),
            "",
            "",
            &mut diff,
        );
        let series = series_diff(&csv, &want_csv);
        if write {
            println!(
                "{name}: {} report fields and {} series cells differ",
                diff.len(),
                series.len()
            );
            for d in diff.iter().chain(&series) {
                println!("  {d}");
            }
            let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("fixtures/in-process")
                .join(name);
            std::fs::write(dir.join("report.json"), &report).unwrap();
            std::fs::write(dir.join("series.csv"), &csv).unwrap();
            continue;
        }
        assert!(
            diff.is_empty(),
            "{name}: report.json differs from the fixture: {diff:#?}"
        );
        assert!(
            series.is_empty(),
            "{name}: series.csv differs from the fixture: {:#?}",
            &series[..series.len().min(10)]
        );
    }
}
