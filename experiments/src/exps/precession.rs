//! The `precession` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// ------------------------------------------------------------------ 6. precession

pub(crate) fn precession_scenario(
    detuning: f64,
    duration_s: f64,
    comp: Option<[i64; 3]>,
) -> Scenario {
    let mut outer = Axis::new("outer", [0.0, 0.0, 1.0], 200.0, 100.0);
    outer.max_accel_deg_s2 = Some(100.0);
    let mut middle = Axis::new("middle", [1.0, 0.0, 0.0], 50.0, 50.0);
    middle.range_deg = Some([-90.0, 90.0]);
    let inner = Axis::new("inner", [0.0, 0.0, 1.0], 200.0, 100.0);
    let preset = if detuning == 0.0 {
        "preset = \"one_to_two\"".to_string()
    } else {
        format!("preset = \"detuned\"\ndetuning = {detuning:?}")
    };
    let mut s = Scenario::new(format!("1:2 precession, detuning {detuning}"), vec![outer, middle, inner])
        .move_to(2, 30.0)
        .segment(format!("kind = \"precession\"\nouter_rate_deg_s = 36.0\n{preset}\ncone_angle_deg = 30.0\nduration_s = {duration_s:?}\naccel_deg_s2 = 36.0"));
    s.gyro_delay_ns = [1000, -1000, 0];
    s.compensate_gyro_delay_ns = comp;
    s.series_every_s = 0.05;
    s
}

/// Mean horizontal tilt rate (deg/h, E and N) over `[t0, t1]`: the change of the
/// attitude error between the two times (series interpolated linearly) over `t1 - t0`,
/// the same time average the reference takes of the forcing.
pub(crate) fn tilt_rate_deg_h(r: &RunOutput, t0: f64, t1: f64) -> Result<[f64; 2]> {
    let s = r.series()?;
    let t = s.column("t_s")?;
    let at = |y: &[f64], x: f64| -> Result<f64> {
        let k = t.partition_point(|&ti| ti <= x);
        anyhow::ensure!(
            k > 0 && k < t.len(),
            "run {}: {x} s is outside the series",
            r.name
        );
        let (ta, tb) = (t[k - 1], t[k]);
        Ok(y[k - 1] + (y[k] - y[k - 1]) * (x - ta) / (tb - ta))
    };
    let mut out = [0.0; 2];
    for (k, col) in ["att_err_e_rad", "att_err_n_rad"].iter().enumerate() {
        let y = s.column(col)?;
        out[k] = ((at(&y, t1)? - at(&y, t0)?) / (t1 - t0)).to_degrees() * 3600.0;
    }
    Ok(out)
}

pub(crate) async fn precession(ctx: &Ctx) -> Result<Outcome> {
    let dets: Vec<f64> = if ctx.reduced {
        vec![-0.3, 0.0, 0.3]
    } else {
        vec![
            -0.6, -0.4, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.6,
        ]
    };
    let dur = if ctx.reduced { 30.0 } else { 60.0 };
    let specs: Vec<RunSpec> = dets
        .iter()
        .map(|&d| {
            spec(
                &format!("detuning_{d:+.2}"),
                &precession_scenario(d, dur, None),
            )
        })
        .collect();
    let runs = sweep(ctx, "precession", specs).await?;
    let mut o = Outcome {
        id: "precession",
        title: "7. 1:2 precession: the resonance and its detuning".into(),
        runs: runs.len(),
        ..Default::default()
    };
    let (mut sins_pts, mut ref_pts) = (Vec::new(), Vec::new());
    let mut at_zero = None;
    for (&d, r) in dets.iter().zip(&runs) {
        let i = indices_of(&r.report, "precession")[0];
        let (a, b) = segment_span(&r.report, i);
        // The cruise at full rate, as the reference's average: raised-cosine ramps of
        // 2 x rate / peak acceleration = 2 s excluded.
        let drift = tilt_rate_deg_h(r, a + 2.0, b - 2.0)?;
        let forcing = closed_form(&r.report, i)
            .and_then(|c| c.mean_gyro_forcing_enu_deg_h)
            .with_context(|| format!("detuning {d}: no mean forcing"))?;
        // The attitude error drifts at minus the mean forcing.
        let mag = |v: [f64; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
        let (m, f) = (mag(drift), mag([forcing[0], forcing[1]]));
        sins_pts.push((d, m));
        ref_pts.push((d, f));
        if d == 0.0 {
            at_zero = Some((drift, forcing, m));
            o.rows.push(Row::new(
                "horizontal tilt drift at the 1:2 ratio",
                "deg/h",
                Some(f),
                None,
                m,
            ));
        }
    }
    let (drift0, forcing0, m0) = at_zero.context("no run at detuning 0")?;
    // The report's own drift: line fits over the segment's steady part.
    let r0 = dets
        .iter()
        .position(|&d| d == 0.0)
        .map(|k| &runs[k])
        .context("no run at detuning 0")?;
    let i0 = indices_of(&r0.report, "precession")[0];
    let reported = r0.report.segments[i0 - 1]
        .attitude_drift_enu_deg_h
        .context("detuning 0: no attitude drift in the report")?;
    for k in 0..2 {
        o.checks.push(Check::absolute(
            format!("report's attitude drift {} at 1:2 = − mean forcing", ["E", "N"][k]),
            reported[k],
            -forcing0[k],
            1e-2 * m0,
            "docs/physics.md#precession: segments[].attitude_drift_enu_deg_h, line fits over the cruise; 1% \
             of the drift, as for the endpoint difference (the ripple at 2σ±Ω averages out of a fit as well)",
        ));
    }
    for k in 0..2 {
        o.checks.push(Check::absolute(format!("tilt drift component {} at 1:2 = − mean forcing", ["E", "N"][k]), drift0[k], -forcing0[k], 1e-2 * m0,
            "docs/physics.md#precession: the reference is the time average of D_xp(−T_g ω̇_p) over the cruise; 1% of the drift: the attitude ripple of the other forcing terms (frequencies 2σ±Ω, weight (1−cosθ)/2) leaves ~(1−cosθ)/((1+cosθ)·2ΩT) = 2e-3 at T = 30 s in the endpoint difference"));
    }
    let omega = 36f64.to_radians();
    let theta = 30f64.to_radians();
    let closed = 2e-6 * omega * omega * theta.sin() * (1.0 + theta.cos()) / 8.0;
    o.checks.push(Check::relative(
        "resonant drift = dτ Ω² sinθ (1+cosθ)/8",
        m0.to_radians() / 3600.0,
        closed,
        1e-2,
        "docs/physics.md#precession (our derivation of where the constant term lies); 1% as above",
    ));
    for ((&d, &(_, m)), &(_, f)) in dets.iter().zip(&sins_pts).zip(&ref_pts) {
        o.checks.push(Check::absolute(format!("detuning {d:+}: SINS mean tilt rate vs the time average of the forcing"), m, f, 1e-2 * m0,
            "docs/physics.md#precession reference at every ratio; 1% of the resonant drift, as above"));
        if d.abs() >= 0.3 {
            o.checks.push(Check::absolute(format!("detuning {d:+}: the constant part is gone (drift / resonant drift)"), m / m0, 0.0, 0.5,
                "docs/physics.md#precession: detuning turns the constant part into a beat at εΩ (2σ+Ω = −εΩ) of zero mean; over the cruise T its mean falls as |sinc(εΩT/2)| = 0.11 at ε = 0.3, T = 26 s; 0.5 leaves room for the other terms"));
        }
    }
    // Compensation at the resonance: dtau estimated from the drift (linear in dtau).
    let k0 = runs
        .iter()
        .zip(&dets)
        .position(|(_, &d)| d == 0.0)
        .expect("found above");
    let scale = m0 / ref_pts[k0].1; // measured / predicted for the true 1 µs split
    let est = (1000.0 * scale).round() as i64;
    let rc = sweep(
        ctx,
        "precession_compensated",
        vec![spec(
            "detuning_0_compensated",
            &precession_scenario(0.0, dur, Some([est, -est, 0])),
        )],
    )
    .await?;
    o.runs += 1;
    let i = indices_of(&rc[0].report, "precession")[0];
    let (a, b) = segment_span(&rc[0].report, i);
    let dc = tilt_rate_deg_h(&rc[0], a + 2.0, b - 2.0)?;
    let mc = (dc[0] * dc[0] + dc[1] * dc[1]).sqrt();
    o.compensation.push(Compensation {
        quantity: "horizontal tilt drift at 1:2".into(),
        unit: "deg/h",
        fed_back: format!(
            "tau_g = [{est}, {}, 0] ns (from the drift: it is linear in dτ; true ±1000)",
            -est
        ),
        uncompensated: m0,
        compensated: mc,
    });
    o.checks.push(Check::absolute(
        "compensated precession drift",
        mc,
        0.0,
        m0 * 1e-2,
        "docs/physics.md#compensation; 1% is the factor-of-100 target (docs/benchmarks.md#targets)",
    ));
    o.text = "A 3-axis table: outer axis vertical at Ω = 36 deg/s, the middle gimbal at a cone angle θ = 30°, the inner \
              axis spinning at σ = −(Ω/2)(1 + ε) relative to the middle gimbal; the gyros of axes 1 and 2 differ by \
              dτ = 2 µs. At ε = 0 (our derivation in ARCHITECTURE.md: the 1:2 ratio counted relative to the middle gimbal) \
              the forcing has a constant horizontal part; detuning turns it into a slow beat whose mean over the run \
              shrinks. The drift is fitted over the cruise and set against the time average of the forcing.".into();
    fig(
        ctx,
        &mut o,
        "precession_detuning",
        "Horizontal tilt drift against the detuning of the 1:2 ratio",
        &Chart::new(
            "1:2 precession: tilt drift vs detuning",
            "detuning epsilon",
            "horizontal tilt drift (deg/h)",
        )
        .curve(Curve::new(
            "full SINS (mean over the cruise)",
            sins_pts,
            Style::Points,
        ))
        .curve(Curve::new(
            "|time average of the forcing|",
            ref_pts,
            Style::Line,
        )),
    )?;
    Ok(o)
}
