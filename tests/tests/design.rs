//! Experiment design (docs/physics.md#experiment-design): the covariance a plan will
//! give, predicted from a record without errors, is the covariance the model fit
//! reports for a real (emulated) run of it; and `nav-log design` proposes a plan within
//! its budget that the table can run and that beats its skeleton.

use sinsbench_nav::estimator;
use sinsbench_nav::session::Scorer;
use sinsbench_scenario::{Scenario, design};
use sinsbench_tests::{bin_dir, root, temp_dir};
use std::sync::Arc;

/// The three-roll scenario with its commented navigation-grade errors switched on.
fn noisy_three_roll() -> String {
    let text = std::fs::read_to_string(root().join("scenarios/model_fit_three_roll.toml")).unwrap();
    let noisy = text
        .replace("# seed = 1\n", "seed = 1\n")
        .replace("# [imu.", "[imu.")
        .replace("# bias_mps2", "bias_mps2")
        // Only the [imu] line: the [nav.estimate] one below it stays a comment, so the
        // weights are the IMU's own noise, gyros included.
        .replacen("# vrw_mps_sqrt_h = [0.003", "vrw_mps_sqrt_h = [0.003", 1)
        .replace("# bias_deg_h", "bias_deg_h")
        .replace(
            "# arw_deg_sqrt_h = [0.002, 0.002, 0.002]\n\n",
            "arw_deg_sqrt_h = [0.002, 0.002, 0.002]\n\n",
        );
    assert!(noisy.contains("\nseed = 1\n") && noisy.contains("\narw_deg_sqrt_h"));
    assert_eq!(noisy.matches("\nvrw_mps_sqrt_h").count(), 1, "{noisy}");
    noisy
}

/// The model fit's 1σ per parameter of an in-process run of `sc`.
fn fitted_sigmas(sc: &Scenario) -> Vec<(String, Option<f64>)> {
    let id = sinsbench_nav::report::Identity {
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
    assert!(fit.converged, "{fit:?}");
    fit.parameters
        .into_iter()
        .map(|p| (p.name, p.sigma))
        .collect()
}

#[test]
fn the_predicted_sigma_is_the_sigma_the_fit_of_a_run_reports() {
    // docs/physics.md#experiment-design: N does not depend on the record's values, and
    // the Jacobians depend on the delays only through tau w (1e-4 relative here: 1.4 ms
    // at 30 deg/s). So the prediction must match the run's reported 1σ to well within
    // 1 % (the bound checked) for every parameter.
    let sc = Scenario::parse("noisy.toml", &noisy_three_roll()).unwrap();
    let plan = sc.plan().unwrap();
    let imu = sc.imu_params().unwrap();
    let opts = sc.nav_options().unwrap().estimate.unwrap();
    let last = imu.clock().last_index_at(plan.duration_s() + sc.tail_s());
    let e = estimator::predict(&plan, &imu, Scorer::start_index_of(&imu), last, &opts).unwrap();
    let run = fitted_sigmas(&sc);
    assert_eq!(e.rank, 12);
    for (p, (name, sigma)) in e.params.iter().zip(&run) {
        assert_eq!(&p.param.name(), name);
        let predicted = p.param.in_unit(p.sigma.unwrap());
        let reported = sigma.unwrap();
        assert!(
            (predicted / reported - 1.0).abs() < 0.01,
            "{name}: predicted {predicted:e}, reported {reported:e}"
        );
    }
}

#[test]
fn design_proposes_a_runnable_plan_within_its_budget_that_beats_its_skeleton() {
    let dir = temp_dir("design");
    let input = dir.join("noisy.toml");
    std::fs::write(&input, noisy_three_roll()).unwrap();
    let out = dir.join("proposed.toml");
    let budget_s = 160.0;
    let o = std::process::Command::new(bin_dir().join("nav-log"))
        .args([
            "design",
            input.to_str().unwrap(),
            "--budget-s",
            "160",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("Predicted 1σ of the best variant"),
        "{stdout}"
    );
    // The proposal loads, fits the budget and the table (Plan::new checked its limits).
    let proposed = Scenario::load(&out).unwrap();
    let plan = proposed.plan().unwrap();
    assert!(plan.duration_s() <= budget_s, "{} s", plan.duration_s());
    // Every variant considered fits the budget (repeats start where the last ended).
    let sc0 = Scenario::parse("noisy.toml", &noisy_three_roll()).unwrap();
    let all = design::variants(&sc0.bench, budget_s);
    assert!(all.len() >= 10, "{} variants", all.len());
    for v in &all {
        assert!(v.duration_s <= budget_s, "{v:?}");
    }
    // It beats the skeleton as given (its predicted largest delay 1σ is smaller).
    let sc = Scenario::parse("noisy.toml", &noisy_three_roll()).unwrap();
    let imu = sc.imu_params().unwrap();
    let opts = sc.nav_options().unwrap().estimate.unwrap();
    let skeleton = design::Variant {
        turns_times: 1,
        rate_fraction: 0.5,
        hold_s: 2.0,
        repeats: 1,
        segments: sc.bench.plan.segment.clone(),
        duration_s: sc.plan().unwrap().duration_s(),
    };
    let base = design::assess(&sc.bench, &skeleton, &imu, sc.tail_s(), &opts).unwrap();
    let proposed_variant = design::Variant {
        turns_times: 1,
        rate_fraction: 1.0,
        hold_s: 0.0,
        repeats: 1,
        segments: proposed.bench.plan.segment.clone(),
        duration_s: plan.duration_s(),
    };
    let p = design::assess(
        &proposed.bench,
        &proposed_variant,
        &imu,
        proposed.tail_s(),
        &opts,
    )
    .unwrap();
    assert_eq!(p.observed_delays, 6);
    assert!(
        p.worst_delay_sigma_s < base.worst_delay_sigma_s,
        "proposed {:e} s, skeleton {:e} s",
        p.worst_delay_sigma_s,
        base.worst_delay_sigma_s
    );
}

#[test]
fn a_skeleton_invented_for_the_table_alone_observes_every_delay() {
    // docs/physics.md#experiment-design: `nav-log design --from-table` ignores the
    // scenario's plan and builds a skeleton of rolls about each axis from orientations
    // of the others. On the three-roll scenario's 3-axis table it must observe all six
    // delays, and tuned within a budget it must give a plan the table runs.
    let dir = temp_dir("design-from-table");
    let input = dir.join("noisy.toml");
    // The same table and IMU with a plan that observes nothing: a single hold.
    let text = noisy_three_roll();
    let hold_only = design::with_segments(
        &text,
        &[sinsbench_motion::config::SegmentConfig::Hold {
            label: None,
            duration_s: 10.0,
        }],
    );
    std::fs::write(&input, &hold_only).unwrap();
    let out = dir.join("proposed.toml");
    let o = std::process::Command::new(bin_dir().join("nav-log"))
        .args(["design", "--from-table", input.to_str().unwrap()])
        .args(["--budget-s", "160", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let proposed = Scenario::load(&out).unwrap();
    let plan = proposed.plan().unwrap();
    assert!(plan.duration_s() <= 160.0, "{} s", plan.duration_s());
    let imu = proposed.imu_params().unwrap();
    let opts = design::options_of(&proposed).unwrap();
    let last = imu
        .clock()
        .last_index_at(plan.duration_s() + proposed.tail_s());
    let e = estimator::predict(&plan, &imu, Scorer::start_index_of(&imu), last, &opts).unwrap();
    let delays: Vec<_> = e
        .params
        .iter()
        .filter(|p| p.param.kind == estimator::ParamKind::Delay)
        .collect();
    assert_eq!(delays.len(), 6);
    assert!(
        delays.iter().all(|p| p.sigma.is_some()),
        "not all delays observed: {stdout}"
    );
    // The greedy choice of blocks (docs/physics.md#experiment-design) against the
    // hand-made three-roll skeleton tuned in the same budget: measured 1510 ns against
    // 1184 ns for the largest delay 1σ (1.28×). The bound, 1.5×, is how far an invented
    // skeleton may fall behind a designed one before the invention is not worth
    // offering; it fails if the greedy choice degrades (e.g. drops the blocks about an
    // axis).
    let hand = design::search(&Scenario::parse("noisy.toml", &text).unwrap(), 160.0, 2).unwrap();
    let worst = delays
        .iter()
        .filter_map(|p| p.sigma)
        .fold(0.0_f64, f64::max);
    assert!(
        worst <= 1.5 * hand[0].worst_delay_sigma_s,
        "invented skeleton: largest delay 1σ {:.0} ns; hand-made three-roll: {:.0} ns",
        worst * 1e9,
        hand[0].worst_delay_sigma_s * 1e9
    );
}
