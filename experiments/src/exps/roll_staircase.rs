//! The `roll_staircase` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

pub(crate) async fn roll_staircase(ctx: &Ctx) -> Result<Outcome> {
    let g = site_gravity_mps2();
    let tau = MS;
    let (h0, h1, hn) = if ctx.reduced {
        (2.0, 3.0, 1.0)
    } else {
        (10.0, 77.0, 8.0)
    };
    let mut fig2 = Scenario::north_roll_table("Fig. 2: a 2π roll about North, tau_a = 1 ms")
        .hold(h0)
        .roll(1, 1, "2π roll")
        .hold(h1);
    fig2.accel_delay_ns = [tau; 3];
    fig2.series_every_s = 0.05;
    let mut three = Scenario::north_roll_table("three 2π rolls about North, tau_a = 1 ms").hold(hn);
    for k in 1..=3 {
        three = three.roll(1, 1, &format!("roll {k}")).hold(hn);
    }
    three.accel_delay_ns = [tau; 3];
    let runs = sweep(
        ctx,
        "roll_staircase",
        vec![spec("fig2", &fig2), spec("three_rolls", &three)],
    )
    .await?;
    let (r, r3) = (&runs[0].report, &runs[1].report);
    let want = TAU * g * tau as f64 * 1e-9;
    let roll = indices_of(r, "roll")[0];
    let dv = plain_step(r, roll)[0];
    let mut o = Outcome {
        id: "roll_staircase",
        title: "1. The 2π roll staircase (paper Fig. 2)".into(),
        runs: runs.len(),
        ..Default::default()
    };
    o.rows.push(Row::new(
        "East velocity step of one 2π roll",
        "m/s",
        closed_form_dv_e(r, roll),
        linear_dv(r, roll).map(|v| v[0]),
        dv,
    ));
    o.checks.push(Check::relative(
        "Fig. 2 step vs 2π g tau_a",
        dv,
        want,
        ROLL_TOL,
        ROLL_WHY,
    ));
    let rolls3 = indices_of(r3, "roll");
    for (k, &i) in rolls3.iter().enumerate() {
        o.rows.push(Row::new(
            format!("three rolls: step {} (end − start)", k + 1),
            "m/s",
            closed_form_dv_e(r3, i),
            linear_dv(r3, i).map(|v| v[0]),
            plain_step(r3, i)[0],
        ));
        // Later rolls also carry the Coriolis/Schuler drift of the earlier steps (the
        // linear model shows it: 1.5e-3 by the third roll); the step less that drift is
        // what eq. 17 describes.
        let d = step(r3, i)[0];
        o.checks.push(Check::relative(
            format!("three rolls: step {} (drift-corrected)", k + 1),
            d,
            want,
            ROLL_TOL,
            ROLL_WHY,
        ));
    }
    // Compensation: the delay estimated from the step, fed back.
    let tau_hat_ns = (dv / (TAU * g) * 1e9).round() as i64;
    let mut comp = fig2.clone();
    comp.compensate_accel_delay_ns = Some([tau_hat_ns; 3]);
    let rc = sweep(
        ctx,
        "roll_staircase_compensated",
        vec![spec("fig2_compensated", &comp)],
    )
    .await?;
    o.runs += 1;
    let dv_c = plain_step(&rc[0].report, roll)[0];
    o.compensation.push(Compensation {
        quantity: "Fig. 2 East step".into(),
        unit: "m/s",
        fed_back: format!("tau_a = {tau_hat_ns} ns on all axes (from the step: dV / 2πg)"),
        uncompensated: dv,
        compensated: dv_c,
    });
    o.checks.push(Check::absolute(
        "compensated Fig. 2 step",
        dv_c.abs(),
        0.0,
        want.abs() * 1e-2,
        "docs/physics.md#compensation: advancing the accelerometer signal by the estimated delay removes the step; 1% of the step is the factor-of-100 target of docs/benchmarks.md#targets (1.3e5 measured in tests/tests/navigation.rs)",
    ));
    o.text = format!(
        "A single-axis table with its axis horizontal along North rolls the IMU by 2π \
         (30 deg/s, raised-cosine ramps) with an accelerometer delay of 1 ms on every axis. \
         docs/physics.md#roll-step eq. 17: the East velocity error steps by `2πgτ_a` = {want:.7} m/s (g = {g:.6} m/s² at the site) \
         and stays — a staircase, one step per turn, not an oscillation. The step is the change \
         of the velocity error over the roll; with several rolls, each is also taken less the drift that the earlier errors cause during it (report field `drift_corrected_dv_enu_mps`)."
    );
    let ang = series_xy(&runs[0], "angle1_rad", 180.0 / PI)?;
    fig(
        ctx,
        &mut o,
        "fig2_roll_angle",
        "Roll angle of the Fig. 2 run",
        &Chart::new(
            "Fig. 2 run: table roll angle",
            "time (s)",
            "roll angle (deg)",
        )
        .curve(Curve::new("roll angle", ang.clone(), Style::Line)),
    )?;
    let closed: Vec<(f64, f64)> = ang
        .iter()
        .map(|&(t, a)| (t, g * tau as f64 * 1e-9 * a.to_radians()))
        .collect();
    let ve = series_xy(&runs[0], "vel_err_e_mps", 1.0)?;
    let vc = series_xy(&rc[0], "vel_err_e_mps", 1.0)?;
    fig(
        ctx,
        &mut o,
        "fig2_east_velocity",
        "East velocity error of the Fig. 2 run: SINS, closed form g·τ_a·γ(t), and with the estimated delay compensated",
        &Chart::new(
            "Fig. 2: East velocity error, tau_a = 1 ms",
            "time (s)",
            "East velocity error (m/s)",
        )
        .curve(Curve::new("full SINS", ve, Style::Line))
        .curve(Curve::new(
            "closed form g·tau_a·gamma(t)",
            closed,
            Style::Dashed,
        ))
        .curve(Curve::new("compensated (estimated tau_a)", vc, Style::Line)),
    )?;
    let ve3 = series_xy(&runs[1], "vel_err_e_mps", 1.0)?;
    let lin3 = series_xy(&runs[1], "lin_vel_err_e_mps", 1.0)?;
    fig(
        ctx,
        &mut o,
        "three_rolls_east_velocity",
        "Three rolls, three steps",
        &Chart::new(
            "Three 2π rolls: East velocity error",
            "time (s)",
            "East velocity error (m/s)",
        )
        .curve(Curve::new("full SINS", ve3, Style::Line))
        .curve(Curve::new("linear error model", lin3, Style::Dashed)),
    )?;
    Ok(o)
}
