//! The `gyro_vs_accel` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// --------------------------------------------------- 3. gyro vs accelerometer delays

pub(crate) async fn gyro_vs_accel(ctx: &Ctx) -> Result<Outcome> {
    let g = site_gravity_mps2();
    let hold = if ctx.reduced { 2.0 } else { 5.0 };
    let base = Scenario::north_roll_table("2π roll about North")
        .hold(hold)
        .roll(1, 1, "2π roll")
        .hold(hold);
    let mut a = base.clone();
    a.accel_delay_ns = [MS; 3];
    let mut gy = base.clone();
    gy.gyro_delay_ns = [MS; 3];
    let mut both = base.clone();
    both.accel_delay_ns = [MS; 3];
    both.gyro_delay_ns = [MS; 3];
    let runs = sweep(
        ctx,
        "gyro_vs_accel",
        vec![
            spec("accel_1ms", &a),
            spec("gyro_1ms", &gy),
            spec("all_six_1ms", &both),
        ],
    )
    .await?;
    let want = TAU * g * 1e-3;
    let roll = indices_of(&runs[0].report, "roll")[0];
    let steps: Vec<f64> = runs
        .iter()
        .map(|r| plain_step(&r.report, roll)[0])
        .collect();
    let mut o = Outcome {
        id: "gyro_vs_accel",
        title: "3. Gyro delay against accelerometer delay".into(),
        runs: 3,
        ..Default::default()
    };
    for (r, (name, d)) in runs.iter().zip([
        ("τ_a = 1 ms", steps[0]),
        ("τ_g = 1 ms", steps[1]),
        ("all six 1 ms", steps[2]),
    ]) {
        o.rows.push(Row::new(
            format!("East step, {name}"),
            "m/s",
            closed_form_dv_e(&r.report, roll),
            linear_dv(&r.report, roll).map(|v| v[0]),
            d,
        ));
    }
    o.checks.push(Check::relative(
        "accelerometer delay step",
        steps[0],
        want,
        ROLL_TOL,
        ROLL_WHY,
    ));
    o.checks.push(Check::relative(
        "gyro delay step (opposite sign)",
        steps[1],
        -want,
        ROLL_TOL,
        "docs/physics.md#gyro-accel-symmetry eqs. 18–25: tau_a -> -tau_g; tolerance as for the accelerometer step",
    ));
    o.checks.push(Check::absolute("equal delays on all six channels", steps[2], 0.0, 1e-6,
        "docs/physics.md#gyro-accel-symmetry: only tau_a - tau_g matters. 1e-6 m/s = 1.6e-5 of a step: 6.7e-10 m/s measured in tests/tests/navigation.rs; the bound leaves room for the 7e-9 m/s floor per turn and the hold fits"));
    // Compensation: the relative delay estimated from each step, fed back.
    let est = |d: f64| (d / (TAU * g) * 1e9).round() as i64;
    let mut ac = a.clone();
    ac.compensate_accel_delay_ns = Some([est(steps[0]); 3]);
    let mut gc = gy.clone();
    gc.compensate_gyro_delay_ns = Some([-est(steps[1]); 3]);
    let rc = sweep(
        ctx,
        "gyro_vs_accel_compensated",
        vec![
            spec("accel_1ms_compensated", &ac),
            spec("gyro_1ms_compensated", &gc),
        ],
    )
    .await?;
    o.runs += 2;
    for ((name, fb, d0), r) in [
        (
            "τ_a = 1 ms",
            format!("tau_a = {} ns", est(steps[0])),
            steps[0],
        ),
        (
            "τ_g = 1 ms",
            format!("tau_g = {} ns", -est(steps[1])),
            steps[1],
        ),
    ]
    .into_iter()
    .zip(&rc)
    {
        let d1 = plain_step(&r.report, roll)[0];
        o.compensation.push(Compensation {
            quantity: format!("East step, {name}"),
            unit: "m/s",
            fed_back: fb,
            uncompensated: d0,
            compensated: d1,
        });
        o.checks.push(Check::absolute(
            format!("compensated step, {name}"),
            d1.abs(),
            0.0,
            want * 1e-2,
            "docs/physics.md#compensation; 1% is the factor-of-100 target (docs/benchmarks.md#targets) (docs/benchmarks.md#targets)",
        ));
    }
    o.text = "The Fig. 2 roll with a 1 ms delay on the accelerometers, on the gyros, and on all six channels. \
              docs/physics.md#gyro-accel-symmetry eqs. 18–25: the gyro delay gives the same step with the opposite sign, and equal delays \
              cancel — only the relative delay τ_a − τ_g is seen.".into();
    let mut chart = Chart::new(
        "Gyro vs accelerometer delay: East velocity error",
        "time (s)",
        "East velocity error (m/s)",
    );
    for (r, name) in runs
        .iter()
        .zip(["tau_a = 1 ms", "tau_g = 1 ms", "all six channels 1 ms"])
    {
        chart = chart.curve(Curve::new(
            name,
            series_xy(r, "vel_err_e_mps", 1.0)?,
            Style::Line,
        ));
    }
    fig(
        ctx,
        &mut o,
        "gyro_vs_accel",
        "Opposite steps, and none when all six delays are equal",
        &chart,
    )?;
    Ok(o)
}
