//! Behaviour is unchanged by construction: every shipped scenario, run in-process (the
//! whole table, IMU and navigator in this process, the same code path as
//! `nav-client --in-process`), gives the report and the series kept under
//! `tests/fixtures/in-process/<scenario>/`, produced by the code before the crates were
//! restructured. Identical means identical: every number outside the linear model's
//! prediction compares equal as text (the JSON is written with the shortest
//! representation that reads back to the same f64, so equal text is equal bits). Only
//! the run id and the wall-clock fields may differ; an in-process run has neither (run
//! id "in-process", no arrival rate), so nothing is masked.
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

/// Compares two reports: exactly, except under `predicted.linear_model` (within the
/// tolerance above). Returns the differing paths.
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
            for (k, v) in a {
                report_diff(v, &b[k], &format!("{path}.{k}"), k, out);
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
        _ if got != want => out.push(format!("{path}: {got} vs {want}")),
        _ => {}
    }
}

/// Compares two series: every column exactly as text, the linear model's within the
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
                false => x == y,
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
