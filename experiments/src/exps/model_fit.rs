//! The `model_fit` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// ---------------------------------------------------------------- 4b. the model fit

/// `[nav.estimate]` of the model-fit runs (delays and biases, 0.1 s epochs).
pub(crate) const FIT_TABLES: &str = "\n[nav.estimate]\nepoch_s = 0.1\n";
/// Set E's delays (ns): accelerometers, gyros; away from every test's.
pub(crate) const SET_E_ACCEL_NS: [i64; 3] = [730_000, -260_000, 1_410_000];
pub(crate) const SET_E_GYRO_NS: [i64; 3] = [-120_000, 340_000, 55_000];
/// Set D's biases (NAV_GRADE_ERRORS), as the fit reports them (m/s², deg/h).
pub(crate) const D_ACCEL_BIAS_MPS2: [f64; 3] = [1e-4, -1e-4, 5e-5];
pub(crate) const D_GYRO_BIAS_DEG_H: [f64; 3] = [0.01, -0.01, 0.005];

/// The run's model fit, which must exist and have converged.
pub(crate) fn fit_of(r: &RunOutput) -> Result<&sinsbench_nav::report::ModelFit> {
    let f = r
        .report
        .predicted
        .model_fit
        .as_ref()
        .with_context(|| format!("run {}: no model fit in the report", r.name))?;
    if let Some(e) = &f.error {
        anyhow::bail!("run {}: the model fit failed: {e}", r.name);
    }
    anyhow::ensure!(
        f.converged,
        "run {}: the model fit did not converge in {} iterations",
        r.name,
        f.iterations
    );
    Ok(f)
}

/// A fit's six delays (ns, rounded) as a scenario's compensation: (accelerometers,
/// gyros).
pub(crate) fn fitted_delays_ns(
    f: &sinsbench_nav::report::ModelFit,
) -> Result<([i64; 3], [i64; 3])> {
    let get = |name: String| {
        f.parameters
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.value)
            .map(|v| v.round() as i64)
            .with_context(|| format!("{name} not fitted"))
    };
    let mut out = ([0; 3], [0; 3]);
    for i in 0..3 {
        out.0[i] = get(format!("tau_a{}", i + 1))?;
        out.1[i] = get(format!("tau_g{}", i + 1))?;
    }
    Ok(out)
}

/// The root sum of squares of a fit's delay 1σ (s): what the delays' errors together
/// leave of a roll step, `2 pi g` times it (docs/physics.md#roll-step).
pub(crate) fn delays_rss_s(f: &sinsbench_nav::report::ModelFit) -> f64 {
    f.parameters
        .iter()
        .filter(|p| p.name.starts_with("tau"))
        .map(|p| (p.sigma.unwrap_or(f64::INFINITY) * 1e-9).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The true value of fitted parameter `name` in its report unit.
pub(crate) fn fit_truth(name: &str, a: &[i64; 3], g: &[i64; 3], biased: bool) -> Result<f64> {
    let axis = |c: char| c.to_digit(10).map(|d| d as usize - 1).filter(|&d| d < 3);
    let (kind, rest) = name.split_once('_').context("parameter name")?;
    let mut ch = rest.chars();
    let (triad, i) = (ch.next(), ch.next().and_then(axis));
    let i = i.with_context(|| format!("parameter {name}"))?;
    Ok(match (kind, triad) {
        ("tau", Some('a')) => a[i] as f64,
        ("tau", Some('g')) => g[i] as f64,
        ("b", Some('a')) if biased => D_ACCEL_BIAS_MPS2[i],
        ("b", Some('g')) if biased => D_GYRO_BIAS_DEG_H[i],
        ("b", _) => 0.0,
        _ => anyhow::bail!("parameter {name} has no truth here"),
    })
}

/// Largest horizontal roll step, as a vector difference from `reference` when given
/// (the same noise without delays).
pub(crate) fn largest_roll_step(
    rep: &sinsbench_nav::Report,
    reference: Option<&sinsbench_nav::Report>,
) -> f64 {
    indices_of(rep, "roll")
        .iter()
        .map(|&i| {
            let v = step(rep, i);
            let r = reference.map_or([0.0; 3], |r| step(r, i));
            (v[0] - r[0]).hypot(v[1] - r[1])
        })
        .fold(0.0_f64, f64::max)
}

pub(crate) async fn model_fit(ctx: &Ctx) -> Result<Outcome> {
    // Delay sets chosen away from every test's and from the other experiments'.
    let clean: [(&str, [i64; 3], [i64; 3]); 2] = [
        ("E", SET_E_ACCEL_NS, SET_E_GYRO_NS),
        (
            "F",
            [-415_000, 1_180_000, 260_000],
            [90_000, -35_000, 610_000],
        ),
    ];
    let (da, dg) = (clean[0].1, clean[0].2);
    let seeds: u64 = if ctx.reduced { 4 } else { 200 };
    let compensated_seeds: u64 = if ctx.reduced { 1 } else { 50 };
    let mut specs = Vec::new();
    for (name, a, g) in &clean {
        let mut s = three_roll_plan(&format!("model fit, set {name}, no noise"));
        s.accel_delay_ns = *a;
        s.gyro_delay_ns = *g;
        s.nav_tables = FIT_TABLES.into();
        specs.push(spec(name, &s));
    }
    for seed in 1..=seeds {
        let mut s = three_roll_plan(&format!(
            "model fit, set E delays with set D noise, seed {seed}"
        ));
        s.accel_delay_ns = da;
        s.gyro_delay_ns = dg;
        s.imu_errors = format!("seed = {seed}\n{NAV_GRADE_ERRORS}");
        s.nav_tables = FIT_TABLES.into();
        specs.push(spec(&format!("D_seed{seed:03}"), &s));
    }
    let runs = sweep(ctx, "model_fit", specs).await?;
    let mut o = Outcome {
        id: "model_fit",
        title: "5. The model fit: every delay and bias with its uncertainty".into(),
        runs: runs.len(),
        ..Default::default()
    };
    // No noise: every delay to the nanosecond.
    let mut table = String::from(
        "| set | parameter | truth | fitted | error | 1σ (floor) |\n|---|---|---|---|---|---|\n",
    );
    for ((name, a, g), r) in clean.iter().zip(&runs) {
        let f = fit_of(r)?;
        for p in &f.parameters {
            let (Some(v), Some(sd)) = (p.value, p.sigma) else {
                anyhow::bail!("set {name}: {} is not observed", p.name);
            };
            let truth = fit_truth(&p.name, a, g, false)?;
            table.push_str(&format!(
                "| {name} | {} ({}) | {truth:.6e} | {v:.6e} | {:+.3e} | {sd:.1e} |\n",
                p.name,
                p.unit,
                v - truth
            ));
            if p.name.starts_with("tau") {
                o.checks.push(Check::absolute(
                    format!("set {name}, no noise: {}", p.name),
                    v,
                    truth,
                    1.0,
                    "docs/physics.md#model-fit; 1 ns is the target. The fit's own floor is the linear model's \
                     agreement with the full SINS: its second-order terms are in the prediction, the third-order \
                     ones are below 1e-10 relative for attitude errors of 2e-4 rad",
                ));
            }
        }
        let rank = f.rank;
        o.checks.push(Check::absolute(
            format!("set {name}: rank of the information matrix"),
            rank as f64,
            f.parameters.len() as f64,
            0.0,
            "docs/physics.md#model-fit: the three rolls and the moves between them excite every delay and bias",
        ));
    }
    o.tables.push(table);
    // Set D: the Monte Carlo.
    let noisy = &runs[clean.len()..];
    let fits: Vec<_> = noisy.iter().map(fit_of).collect::<Result<_>>()?;
    let names: Vec<(String, String)> = fits[0]
        .parameters
        .iter()
        .map(|p| (p.name.clone(), p.unit.clone()))
        .collect();
    let n = fits.len() as f64;
    let mut mc = format!(
        "| parameter | truth | mean of {} | standard error | (mean − truth) / s.e. | spread (s.d.) | predicted 1σ | spread / 1σ |\n|---|---|---|---|---|---|---|---|\n",
        fits.len()
    );
    let mut spread_pts = Vec::new();
    let mut within_one = 0;
    for (k, (name, unit)) in names.iter().enumerate() {
        let vals: Vec<(f64, f64)> = fits
            .iter()
            .map(|f| {
                let p = &f.parameters[k];
                p.value
                    .zip(p.sigma)
                    .with_context(|| format!("{name} not observed"))
            })
            .collect::<Result<_>>()?;
        let truth = fit_truth(name, &da, &dg, true)?;
        let values: Vec<f64> = vals.iter().map(|v| v.0).collect();
        let (mean, sd) = mean_sd(&values);
        let sigma = vals.iter().map(|v| v.1).sum::<f64>() / n;
        let se = sd / n.sqrt();
        let z = (mean - truth) / se;
        if z.abs() <= 1.0 {
            within_one += 1;
        }
        mc.push_str(&format!(
            "| {name} ({unit}) | {truth:.6e} | {mean:.6e} | {se:.2e} | {z:+.2} | {sd:.3e} | {sigma:.3e} | {:.3} |\n",
            sd / sigma
        ));
        if name.starts_with("tau") {
            spread_pts.push((sigma * 1e-3, sd * 1e-3));
        }
        if ctx.reduced {
            for (i, (v, s)) in vals.iter().enumerate() {
                o.checks.push(Check::absolute(
                    format!("set D seed {}: {name} within 5σ", i + 1),
                    *v,
                    truth,
                    5.0 * s,
                    "docs/physics.md#model-fit; 5σ of the fit's own covariance: a sanity bound for few seeds",
                ));
            }
        } else {
            o.checks.push(Check::absolute(
                format!("set D: mean of {name} within 3 standard errors of the truth"),
                mean,
                truth,
                3.0 * se,
                "docs/physics.md#model-fit: an unbiased estimate. 3 s.e. because twelve parameters are \
                 checked at once (within 1 s.e. is expected of 68% of them: the count is in the text)",
            ));
            o.checks.push(Check::relative(
                format!("set D: spread of {name} against its predicted 1σ"),
                sd / sigma,
                1.0,
                0.2,
                "docs/physics.md#model-fit: the covariance from the noise model. 20% is the target; the \
                 spread of 200 seeds is itself uncertain by 1/sqrt(2 x 199) = 5%",
            ));
        }
    }
    o.tables.push(mc);
    let chi2: Vec<f64> = fits.iter().map(|f| f.chi2_per_dof).collect();
    for (i, c) in chi2.iter().enumerate() {
        o.checks.push(Check::absolute(
            format!("set D seed {}: chi²/dof", i + 1),
            *c,
            1.0,
            0.1,
            "docs/physics.md#model-fit: ~5400 degrees of freedom, so chi²/dof = 1 ± 0.019 when the noise \
             model is right; 0.1 is 5 of those",
        ));
    }
    // Compensation: the fitted delays fed back, same noise; the reference is the same
    // seed without delays (its steps are the noise's own).
    let mut comp_specs = Vec::new();
    for seed in 1..=compensated_seeds {
        let f = fits[seed as usize - 1];
        let mut s = three_roll_plan(&format!("set D seed {seed}, fitted delays compensated"));
        s.accel_delay_ns = da;
        s.gyro_delay_ns = dg;
        s.imu_errors = format!("seed = {seed}\n{NAV_GRADE_ERRORS}");
        let (a, g) = fitted_delays_ns(f)?;
        s.compensate_accel_delay_ns = Some(a);
        s.compensate_gyro_delay_ns = Some(g);
        comp_specs.push(spec(&format!("D_seed{seed:03}_compensated"), &s));
        let mut r = three_roll_plan(&format!(
            "set D seed {seed}, no delays (the noise's own steps)"
        ));
        r.imu_errors = format!("seed = {seed}\n{NAV_GRADE_ERRORS}");
        comp_specs.push(spec(&format!("D_seed{seed:03}_no_delay"), &r));
    }
    let rc = sweep(ctx, "model_fit_compensated", comp_specs).await?;
    o.runs += rc.len();
    // Per roll: the delays' step (uncompensated less the noise's own) and what the
    // compensation leaves of it, per seed (vectors, E and N).
    let rolls = indices_of(&noisy[0].report, "roll");
    let mut before = vec![[0.0; 2]; rolls.len()];
    let mut after = vec![[0.0; 2]; rolls.len()];
    let mut worst: f64 = 0.0;
    for (i, pair) in rc.chunks(2).enumerate() {
        let (c, r0) = (&pair[0].report, &pair[1].report);
        let u = &noisy[i].report;
        let (du, dc) = (
            largest_roll_step(u, Some(r0)),
            largest_roll_step(c, Some(r0)),
        );
        worst = worst.max(dc / du);
        if i < 3 {
            o.compensation.push(Compensation {
                quantity: format!(
                    "set D seed {}: largest roll step less the noise's own",
                    i + 1
                ),
                unit: "m/s",
                fed_back: "the six fitted delays".into(),
                uncompensated: du,
                compensated: dc,
            });
            o.compensation.push(Compensation {
                quantity: format!("set D seed {}: largest roll step as measured", i + 1),
                unit: "m/s",
                fed_back: "the six fitted delays".into(),
                uncompensated: largest_roll_step(u, None),
                compensated: largest_roll_step(c, None),
            });
        }
        for (k, &j) in rolls.iter().enumerate() {
            let (su, sc, sr) = (step(u, j), step(c, j), step(r0, j));
            // Means over the seeds (two runs per seed).
            let n = (rc.len() / 2) as f64;
            for m in 0..2 {
                before[k][m] += (su[m] - sr[m]) / n;
                after[k][m] += (sc[m] - sr[m]) / n;
            }
        }
    }
    let mag = |v: &[f64; 2]| v[0].hypot(v[1]);
    let mean_before = before.iter().map(mag).fold(0.0_f64, f64::max);
    let mean_after = after.iter().map(mag).fold(0.0_f64, f64::max);
    o.compensation.push(Compensation {
        quantity: format!(
            "set D, mean over {} seeds: largest roll step less the noise's own",
            rc.len() / 2
        ),
        unit: "m/s",
        fed_back: "the six fitted delays".into(),
        uncompensated: mean_before,
        compensated: mean_after,
    });
    if ctx.reduced {
        // One seed: its residual is its own fit error (the mean needs many seeds).
        let g = site_gravity_mps2();
        let sigma_s = delays_rss_s(fits[0]);
        o.checks.push(Check::absolute(
            "set D seed 1: the delays' roll step left by the compensation",
            mean_after,
            0.0,
            5.0 * TAU * g * sigma_s,
            "docs/physics.md#roll-step and #model-fit: a delay error d leaves a step 2 pi g d; 5σ of the \
             fitted delays together (root sum of squares of their 1σ) bounds it",
        ));
    }
    if !ctx.reduced {
        o.checks.push(Check::absolute(
        format!(
            "set D: the delays' roll step compensated 1000×, mean over {} seeds",
            rc.len() / 2
        ),
        mean_after,
        0.0,
        mean_before * 1e-3,
        "docs/physics.md#compensation with the fitted delays; 1000× is the target. Taken against the same \
         seed's run without delays (whose steps are the noise's and the biases' own: 1.9e-4 m/s of VRW \
         over a roll), and averaged over the seeds: one seed's residual is the fit's own error, \
         2 pi g x (its 1σ of ~2.5 µs) = 1.5e-4 m/s, 600× below the step (the text gives the worst seed)",
    ));
    }
    // Rocking: the gyro delays' difference, which the heading drift carries
    // (docs/physics.md#rocking-j1), fitted with its 1σ.
    let rock_g = [1_700_i64, -600, 0];
    let rock_truth = (rock_g[0] - rock_g[1]) as f64;
    let rock_seeds: u64 = if ctx.reduced { 2 } else { 20 };
    let rock = |title: &str| {
        let mut s = rocking_scenario(title, 45.0, 8.0, 2.0, 0, 62.0, 2000);
        s.gyro_delay_ns = rock_g;
        s.nav_tables = "\n[nav.estimate]\nbiases = false\n".into();
        s
    };
    let mut rock_specs = vec![spec(
        "rocking_no_noise",
        &rock("rocking 8 deg at 2 Hz, psi0 = 45 deg, model fit"),
    )];
    for seed in 1..=rock_seeds {
        let mut s = rock(&format!(
            "rocking 8 deg at 2 Hz, psi0 = 45 deg, ARW, seed {seed}"
        ));
        s.imu_errors =
            format!("seed = {seed}\n[imu.gyro_errors]\narw_deg_sqrt_h = [0.002, 0.002, 0.002]\n");
        rock_specs.push(spec(&format!("rocking_seed{seed:03}"), &s));
    }
    let rr = sweep(ctx, "model_fit_rocking", rock_specs).await?;
    o.runs += rr.len();
    let diff_of = |r: &RunOutput| -> Result<(f64, f64)> {
        let f = fit_of(r)?;
        f.delay_differences
            .iter()
            .find(|d| d.name == "tau_g1 - tau_g2")
            .map(|d| (d.value_ns, d.sigma_ns))
            .with_context(|| format!("run {}: tau_g1 - tau_g2 not observed", r.name))
    };
    let mut rock_table = String::from(
        "| run | fitted τ_g1 − τ_g2 (ns) | 1σ (ns) | error (ns) |\n|---|---|---|---|\n",
    );
    let (d0, s0) = diff_of(&rr[0])?;
    rock_table.push_str(&format!(
        "| no noise | {d0:.6} | {s0:.1e} (floor) | {:+.2e} |\n",
        d0 - rock_truth
    ));
    o.checks.push(Check::absolute(
        "rocking, no noise: tau_g1 - tau_g2",
        d0,
        rock_truth,
        1.0,
        "docs/physics.md#model-fit and #rocking-j1; 1 ns, the target without noise",
    ));
    let mut rock_vals = Vec::new();
    for r in &rr[1..] {
        let (d, sd) = diff_of(r)?;
        rock_vals.push((d, sd));
        o.checks.push(Check::absolute(
            format!("{}: tau_g1 - tau_g2 within 5σ", r.name),
            d,
            rock_truth,
            5.0 * sd,
            "docs/physics.md#model-fit: the fit's own 1σ, from the ARW of the weights",
        ));
    }
    let nr = rock_vals.len() as f64;
    let (rmean, rsd) = mean_sd(&rock_vals.iter().map(|v| v.0).collect::<Vec<_>>());
    let rsig = rock_vals.iter().map(|v| v.1).sum::<f64>() / nr;
    rock_table.push_str(&format!(
        "| ARW 0.002 deg/√h, {} seeds | mean {rmean:.3} | predicted {rsig:.3} | spread {rsd:.3} (s.e. of the mean {:.3}) |\n",
        rock_vals.len(),
        rsd / nr.sqrt()
    ));
    o.tables.push(rock_table);
    o.text = format!(
        "The plan of the three-roll experiment, fitted by docs/physics.md#model-fit: all six delays and six \
         biases at once, from the whole record of the errors against the truth (0.1 s epochs), with their \
         covariance from the IMU's noise model. Without noise (sets E and F) every delay comes out to the \
         nanosecond. With set D's noise and biases, {} seeds: the spread of each estimate against its \
         predicted 1σ, and its mean against the truth ({within_one} of {} means within one standard error; \
         68% is what an unbiased estimate gives). The fitted delays, fed back, take the delays' share of the \
         roll steps down by {:.0}× on the mean over {} seeds; one seed's residual is its own fit error, \
         limited by the noise (worst seed: {:.0}×), and the raw steps cannot fall below the noise's own. \
         Last, rocking 8° at 2 Hz about North with axis 2 at ψ0 = 45°: the fit (delays only) gives \
         τ_g1 − τ_g2 = 2.3 µs with its 1σ, without noise and with angle random walk.",
        fits.len(),
        names.len(),
        mean_before / mean_after,
        rc.len() / 2,
        1.0 / worst
    );
    let hi = spread_pts
        .iter()
        .map(|p| p.0.max(p.1))
        .fold(0.0_f64, f64::max)
        * 1.1;
    fig(
        ctx,
        &mut o,
        "model_fit_spread",
        "Spread of the fitted delays over the seeds against their predicted 1σ (set D)",
        &Chart::new(
            "Model fit, set D: spread vs predicted 1 sigma of the six delays",
            "predicted 1 sigma (µs)",
            "spread over the seeds (µs)",
        )
        .curve(Curve::new("delays", spread_pts, Style::Points))
        .curve(Curve::new(
            "spread = 1 sigma",
            vec![(0.0, 0.0), (hi, hi)],
            Style::Dashed,
        )),
    )?;
    Ok(o)
}
