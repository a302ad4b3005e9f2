//! The `unequal_delays` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// ------------------------------------------------------- 2. unequal accelerometer delays

pub(crate) async fn unequal_delays(ctx: &Ctx) -> Result<Outcome> {
    let g = site_gravity_mps2();
    // Roll about North = instrument axis 2; axis i = 3 (Up), axis j = 1 (East).
    let (tau_j, tau_i) = (0.5e-3, 2.0e-3);
    let hold = if ctx.reduced { 1.0 } else { 4.0 };
    let mut s = Scenario::north_roll_table(
        "stops every 45 deg during one turn, unequal accelerometer delays",
    )
    .hold(hold);
    for k in 1..=8 {
        s = s.move_to(1, 45.0 * f64::from(k)).hold(hold);
    }
    s.accel_delay_ns = [500_000, 1_000_000, 2_000_000];
    let runs = sweep(ctx, "unequal_delays", vec![spec("stops_45deg", &s)]).await?;
    let r = &runs[0].report;
    let mut o = Outcome {
        id: "unequal_delays",
        title: "2. Unequal accelerometer delays: stops during one turn".into(),
        runs: 1,
        ..Default::default()
    };
    let moves = indices_of(r, "move_to");
    let (mut cum, mut cum_lin) = (0.0, 0.0);
    let mut pts = Vec::new();
    for (k, &i) in moves.iter().enumerate() {
        let gamma = (45.0 * (k + 1) as f64).to_radians();
        cum += plain_step(r, i)[0];
        cum_lin += linear_dv(r, i).map_or(f64::NAN, |v| v[0]);
        let cf = unequal_delay_east_step(g, tau_i, tau_j, gamma);
        pts.push((gamma.to_degrees(), cum));
        o.rows.push(Row::new(
            format!("dV_E at γ = {:.0}°", gamma.to_degrees()),
            "m/s",
            Some(cf),
            Some(cum_lin),
            cum,
        ));
        o.checks.push(Check::relative(
            format!("dV_E at {:.0}°", gamma.to_degrees()),
            cum,
            cf,
            ROLL_TOL,
            ROLL_WHY,
        ));
    }
    // What the 45° stop shows: the difference from the mean law is g (tau_j - tau_i)/4.
    let mean_45 = g * (tau_i + tau_j) / 2.0 * PI / 4.0;
    let shown = pts[0].1 - mean_45;
    let want_diff = g * (tau_j - tau_i) / 4.0;
    o.checks.push(Check::relative("45° stop minus the mean law = g(τ_j−τ_i)/4", shown, want_diff, 1e-2,
        "docs/physics.md#unequal-delays sin 2γ law at γ = 45°. 1%: the difference is 1/10 of the value there, whose 0.1% error (ROLL_TOL) becomes 1% of it"));
    // Estimates from the stops: the full turn gives the mean, the 45° stop the difference.
    let mean_hat = pts[7].1 / (TAU * g);
    let diff_hat = 4.0 * shown / g; // tau_j - tau_i
    let (tj_hat, ti_hat) = (mean_hat + diff_hat / 2.0, mean_hat - diff_hat / 2.0);
    let comp_ns = [
        (tj_hat * 1e9).round() as i64,
        0,
        (ti_hat * 1e9).round() as i64,
    ];
    let mut sc = s.clone();
    sc.compensate_accel_delay_ns = Some(comp_ns);
    let rc = sweep(
        ctx,
        "unequal_delays_compensated",
        vec![spec("stops_45deg_compensated", &sc)],
    )
    .await?;
    o.runs += 1;
    let rcr = &rc[0].report;
    let worst = |rep: &sinsbench_nav::Report| {
        let mut c = 0.0_f64;
        let mut w = 0.0_f64;
        for &i in &indices_of(rep, "move_to") {
            c += plain_step(rep, i)[0];
            w = w.max(c.abs());
        }
        w
    };
    let (w0, w1) = (worst(r), worst(rcr));
    o.compensation.push(Compensation {
        quantity: "largest |dV_E| over the stops".into(),
        unit: "m/s",
        fed_back: format!(
            "tau_a = {comp_ns:?} ns (axis 2 lies along the roll axis and is not observed)"
        ),
        uncompensated: w0,
        compensated: w1,
    });
    o.checks.push(Check::absolute(
        "compensated stops",
        w1,
        0.0,
        w0 * 1e-2,
        "docs/physics.md#compensation; 1% is the factor-of-100 target (docs/benchmarks.md#targets) (docs/benchmarks.md#targets)",
    ));
    o.text = format!(
        "Same table, accelerometer delays τ = (0.5, 1.0, 2.0) ms on instrument axes (1, 2, 3); the roll is about \
         instrument axis 2 (North), so axis i = 3 starts Up and axis j = 1 East. The table stops every 45°. docs/physics.md#unequal-delays: \
         `dV_E(γ) = g[(τ_i+τ_j)/2·γ + (τ_j−τ_i)/4·sin 2γ]`. At multiples of 90° the sin 2γ term is zero — those stops \
         show only the mean (τ_i+τ_j)/2 and hide τ_i − τ_j; the 45° stops show it. From the 360° and 45° stops: \
         τ_j ≈ {:.1} µs, τ_i ≈ {:.1} µs (true 500, 2000).",
        tj_hat * 1e6,
        ti_hat * 1e6
    );
    let curve: Vec<(f64, f64)> = (0..=360)
        .map(|d| {
            (
                f64::from(d),
                unequal_delay_east_step(g, tau_i, tau_j, f64::from(d).to_radians()),
            )
        })
        .collect();
    let mean: Vec<(f64, f64)> = (0..=360)
        .map(|d| {
            (
                f64::from(d),
                g * (tau_i + tau_j) / 2.0 * f64::from(d).to_radians(),
            )
        })
        .collect();
    fig(
        ctx,
        &mut o,
        "unequal_delays_stops",
        "East velocity error at each stop against the roll angle",
        &Chart::new(
            "Unequal delays: dV_E at the stops",
            "roll angle gamma (deg)",
            "East velocity error (m/s)",
        )
        .curve(Curve::new("full SINS at the stops", pts, Style::Points))
        .curve(Curve::new(
            "closed form (sin 2gamma law)",
            curve,
            Style::Line,
        ))
        .curve(Curve::new("mean delay only", mean, Style::Dashed)),
    )?;
    let ve = series_xy(&runs[0], "vel_err_e_mps", 1.0)?;
    let vc = series_xy(&rc[0], "vel_err_e_mps", 1.0)?;
    fig(
        ctx,
        &mut o,
        "unequal_delays_time",
        "East velocity error through the stops, and compensated",
        &Chart::new(
            "Unequal delays: East velocity error",
            "time (s)",
            "East velocity error (m/s)",
        )
        .curve(Curve::new("full SINS", ve, Style::Line))
        .curve(Curve::new(
            "compensated (estimated delays)",
            vc,
            Style::Line,
        )),
    )?;
    Ok(o)
}
