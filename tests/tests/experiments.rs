//! The experiments of docs/experiments.md at reduced size, through the real services (three processes
//! per run over Zenoh on localhost, several runs at once on their own key prefixes).
//! Each experiment computes its headline numbers and checks them against the closed forms of docs/physics.md;
//! every check names its formula and justifies its tolerance (`Check::why`, printed
//! here and written to docs/experiments.md). A test fails when any check fails, when a
//! run fails (lost samples, bad status) or when a figure cannot be drawn.

use sinsbench_experiments::exps::{Ctx, run};
use sinsbench_experiments::sweep::SweepOptions;
use sinsbench_tests::{bin_dir, temp_dir};

fn experiment(id: &str) -> sinsbench_experiments::report::Outcome {
    let dir = temp_dir(&format!("experiments-{id}"));
    let mut sweep = SweepOptions::new(bin_dir(), dir.join("runs"));
    sweep.progress = false;
    sweep.prefix = format!("sinsbench-test-{id}");
    let ctx = Ctx {
        sweep,
        fig_dir: dir.join("figures"),
        reduced: true,
    };
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    let o = rt
        .block_on(run(&ctx, id))
        .unwrap_or_else(|e| panic!("{id}: {e:#}"));
    for c in &o.checks {
        println!(
            "{id}: {} {}: measured {:+.6e}, reference {:+.6e}, tolerance {:.2e} ({})",
            if c.pass() { "pass" } else { "FAIL" },
            c.what,
            c.measured,
            c.reference,
            c.tolerance,
            c.why
        );
    }
    for (stem, _) in &o.figures {
        for ext in ["svg", "png"] {
            let f = ctx.fig_dir.join(format!("{stem}.{ext}"));
            let len = std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
            assert!(len > 1000, "{}: {len} bytes", f.display());
        }
    }
    let failed: Vec<_> = o.failed_checks().iter().map(|c| c.what.clone()).collect();
    assert!(failed.is_empty(), "{id}: failed checks {failed:?}");
    assert!(!o.checks.is_empty() && !o.figures.is_empty());
    o
}

#[test]
fn roll_staircase_steps_by_2_pi_g_tau_per_turn() {
    let o = experiment("roll_staircase");
    // One step per turn (eq. 17) for the Fig. 2 run and each of three rolls, and the
    // compensated step.
    assert_eq!(o.checks.len(), 5);
}

#[test]
fn unequal_delays_follow_the_sin_2_gamma_law_at_every_stop() {
    let o = experiment("unequal_delays");
    assert_eq!(o.rows.len(), 8, "one row per 45 deg stop");
}

#[test]
fn gyro_delay_has_the_opposite_sign_and_equal_delays_cancel() {
    experiment("gyro_vs_accel");
}

#[test]
fn the_three_roll_plan_recovers_the_delays_within_one_percent_without_noise() {
    let o = experiment("three_roll");
    // Sets A, B (leading delays) and D (noise): 3 axes each, plus 2 compensation checks.
    assert_eq!(o.checks.len(), 11);
}

#[test]
fn the_model_fit_recovers_every_delay_to_the_nanosecond_and_its_noise() {
    let o = experiment("model_fit");
    // Sets E and F: six delays each within 1 ns and the full rank; four noisy seeds:
    // twelve parameters within 5σ and chi2/dof each; one compensated seed; rocking
    // without noise and two seeds with ARW.
    assert_eq!(o.checks.len(), 2 * (6 + 1) + 4 * 12 + 4 + 1 + 1 + 2);
}

#[test]
fn rocking_drift_follows_the_j1_law_and_fig4_amplitudes_are_found_by_runs() {
    experiment("rocking");
}

#[test]
fn the_precession_drift_is_constant_only_at_the_1_to_2_ratio() {
    experiment("precession");
}

#[test]
fn bench_logs_give_the_delays_back_through_the_csv_files() {
    let o = experiment("bench_log");
    // Exact encoders: six delays within 1 ns; a noisy IMU behind 1e-4 deg encoders, and
    // the same on a real table (servo error, mount off, alignment fitted): six delays
    // within 3 total 1σ each; and the exact encoders' fit consistent
    // (docs/physics.md#model-fit, the gate).
    assert_eq!(o.checks.len(), 6 + 1 + 6 + 6);
}

#[test]
fn a_designed_plan_gives_the_predicted_sigma_and_its_delays_compensate() {
    let o = experiment("designed_plan");
    // Two seeds on the 80 s design: twelve 1σ as predicted, and per seed the step the
    // compensation leaves within 5σ of the fit's error.
    assert_eq!(o.checks.len(), 12 + 2);
}

#[test]
fn run_names_become_valid_key_chunks() {
    assert_eq!(
        sinsbench_experiments::sweep::key_chunk("psi0=45 deg/a*b"),
        "psi0_45_deg_a_b"
    );
}

#[test]
fn a_built_scenario_parses_and_validates_as_the_services_read_it() {
    use sinsbench_experiments::scenario::{Scenario, site_gravity_mps2};
    let text = Scenario::north_roll_table("test")
        .hold(1.0)
        .roll(1, 1, "roll")
        .move_to(1, 90.0)
        .toml();
    let sc = sinsbench_scenario::Scenario::parse("test.toml", &text).expect("parses");
    let plan = sc.plan().expect("within the table's limits");
    assert_eq!(plan.segments.len(), 3);
    // Gravity at the site as the table computes it (the same formula, so to the
    // rounding of one evaluation: 1e-12 m/s²).
    assert!((plan.table.gravity_mps2 - site_gravity_mps2()).abs() < 1e-12);
}
