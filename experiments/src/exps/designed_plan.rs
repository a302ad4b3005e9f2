//! The `designed_plan` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// ------------------------------------------------------------ 9. the designed plan

/// The three-roll plan with set E's delays and set D's noise (seed `seed`), as the
/// model fit runs it.
pub(crate) fn set_d_three_roll(title: &str, seed: u64, fit: bool) -> Scenario {
    let mut s = three_roll_plan(title);
    s.accel_delay_ns = SET_E_ACCEL_NS;
    s.gyro_delay_ns = SET_E_GYRO_NS;
    s.imu_errors = format!("seed = {seed}\n{NAV_GRADE_ERRORS}");
    if fit {
        s.nav_tables = FIT_TABLES.into();
    }
    s
}

/// The mean of `values` and their sample standard deviation (denominator n − 1; 0 for
/// a single value).
pub(crate) fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (mean, sd)
}

/// The distance of the mean of `values` from `truth` in standard errors of that mean,
/// formatted for a table; "–" where fewer than two values leave no spread.
pub(crate) fn z_of(values: &[f64], truth: f64) -> String {
    if values.len() < 2 {
        return "–".into();
    }
    let (mean, sd) = mean_sd(values);
    format!(
        "{:+.2}",
        (mean - truth) / (sd / (values.len() as f64).sqrt())
    )
}

pub(crate) async fn designed_plan(ctx: &Ctx) -> Result<Outcome> {
    use sinsbench_scenario::design;
    // The budget of the plan that is run, and the others shown beside it.
    // Per seed, 1000× needs every delay's error below about 1.4 µs, so a largest delay 1σ
    // near 0.45 µs for the worst of 50 to 100 seeds: the 3840 s budget's (section text).
    let budget_s = if ctx.reduced { 80.0 } else { 3840.0 };
    let budgets: Vec<f64> = if ctx.reduced {
        vec![budget_s]
    } else {
        vec![80.0, 160.0, 320.0, 480.0, 960.0, 1920.0, budget_s]
    };
    // 100 seeds: the mean check then sees a bias of 0.3σ, and the spread's tolerance
    // (3 times its own uncertainty, 1/sqrt(2 (n - 1))) is 21%, near section 5's 20%.
    let seeds: u64 = if ctx.reduced { 2 } else { 100 };
    let skeleton = set_d_three_roll("designed plan: the three-roll skeleton", 1, true).toml();
    let sc = sinsbench_scenario::Scenario::parse("three-roll skeleton", &skeleton)?;
    let mut o = Outcome {
        id: "designed_plan",
        title: "9. A designed plan: per-seed compensation under set D's noise".into(),
        ..Default::default()
    };
    let mut table = String::from(
        "| budget (s) | rolls' turns × | rate (of limit) | holds (s) | repeats | duration (s) | predicted 1σ (ns): τ_a1, τ_a2, τ_a3, τ_g1, τ_g2, τ_g3 |\n|---|---|---|---|---|---|---|\n",
    );
    let mut chosen = None;
    for &b in &budgets {
        let best = design::search(&sc, b, ctx.sweep.jobs)?
            .into_iter()
            .next()
            .context("the search returned no variant")?;
        let v = &best.variant;
        let sig: Vec<String> = best
            .sigmas
            .iter()
            .filter(|(n, _, _)| n.starts_with("tau"))
            .map(|(_, _, s)| s.map_or("not observed".into(), |s| format!("{s:.0}")))
            .collect();
        table.push_str(&format!(
            "| {b} | {} | {} | {} | {} | {:.1} | {} |\n",
            v.turns_times,
            v.rate_fraction,
            v.hold_s,
            v.repeats,
            v.duration_s,
            sig.join(", ")
        ));
        if b == budget_s {
            chosen = Some(best);
        }
    }
    o.tables.push(table);
    let chosen = chosen.context("the run budget was not searched")?;
    let predicted: Vec<(String, Option<f64>)> = chosen
        .sigmas
        .iter()
        .map(|(n, _, s)| (n.clone(), *s))
        .collect();
    // The Monte Carlo on the designed plan: each seed's fit.
    let mut specs = Vec::new();
    for seed in 1..=seeds {
        let s = set_d_three_roll(
            &format!("designed plan ({budget_s} s budget), set D noise, seed {seed}"),
            seed,
            true,
        );
        specs.push(RunSpec {
            name: format!("designed_seed{seed:03}"),
            toml: design::with_segments(&s.toml(), &chosen.variant.segments),
        });
    }
    let runs = sweep(ctx, "designed_plan", specs).await?;
    o.runs = runs.len();
    let fits: Vec<_> = runs.iter().map(fit_of).collect::<Result<_>>()?;
    let n = fits.len() as f64;
    let half = fits.len() / 2;
    let mut mc = format!(
        "| parameter | truth | mean of {} | (mean − truth) / s.e. | the same, seeds 1–{half} | seeds {}–{} | spread (s.d.) | 1σ predicted by the design | 1σ reported by the runs | spread / reported 1σ |\n|---|---|---|---|---|---|---|---|---|---|\n",
        fits.len(),
        half + 1,
        fits.len()
    );
    let mut biased = Vec::new();
    for (k, (name, pred)) in predicted.iter().enumerate() {
        let vals: Vec<(f64, f64)> = fits
            .iter()
            .map(|f| {
                let p = &f.parameters[k];
                anyhow::ensure!(
                    &p.name == name,
                    "parameter {} where {name} was designed",
                    p.name
                );
                p.value
                    .zip(p.sigma)
                    .with_context(|| format!("{name} not observed"))
            })
            .collect::<Result<_>>()?;
        let truth = fit_truth(name, &SET_E_ACCEL_NS, &SET_E_GYRO_NS, true)?;
        let values: Vec<f64> = vals.iter().map(|v| v.0).collect();
        let (mean, sd) = mean_sd(&values);
        let sigma = vals.iter().map(|v| v.1).sum::<f64>() / n;
        let pred = pred.with_context(|| format!("the design did not observe {name}"))?;
        mc.push_str(&format!(
            "| {name} | {truth:.6e} | {mean:.6e} | {:+.2} | {} | {} | {sd:.3e} | {pred:.3e} | {sigma:.3e} | {:.3} |\n",
            (mean - truth) / (sd / n.sqrt()),
            z_of(&values[..half], truth),
            z_of(&values[half..], truth),
            sd / sigma
        ));
        o.checks.push(Check::relative(
            format!("designed plan: {name}'s 1σ as the design predicted it"),
            sigma,
            pred,
            0.01,
            "docs/physics.md#experiment-design: the prediction is the fit's covariance for a record \
             without errors; a run's own differs only through the iteration point, 1% bounds it",
        ));
        if !ctx.reduced {
            let z = (mean - truth) / (sd / n.sqrt());
            if z.abs() > 3.0 {
                biased.push(format!("{name} ({z:+.1} s.e.)"));
            }
            o.checks.push(Check::absolute(
                format!("designed plan: mean of {name} within 3 standard errors of the truth"),
                mean,
                truth,
                3.0 * sd / n.sqrt(),
                "docs/physics.md#model-fit: an unbiased estimate, as section 5 checks on its plan; \
                 3 s.e. because twelve parameters are checked at once",
            ));
            let se = 1.0 / (2.0 * (n - 1.0)).sqrt();
            o.checks.push(Check::relative(
                format!("designed plan: spread of {name} against its 1σ"),
                sd / sigma,
                1.0,
                3.0 * se,
                "docs/physics.md#model-fit: a second plan for the covariance (section 5 holds it to \
                 20% over 200 seeds). Here 3 times the spread's own uncertainty over these seeds, \
                 1/sqrt(2 (n - 1)), since twelve parameters are checked at once",
            ));
        }
    }
    o.tables.push(mc);
    // Compensation, checked on the three-roll plan with the same seed's noise: the
    // delays' step is the run with delays less the run without, and what the
    // compensation with this seed's fitted delays leaves of it.
    let mut comp = Vec::new();
    for (i, f) in fits.iter().enumerate() {
        let seed = i as u64 + 1;
        let mut c = set_d_three_roll(
            &format!("set D seed {seed}, delays fitted on the designed plan compensated"),
            seed,
            false,
        );
        let (a, g) = fitted_delays_ns(f)?;
        c.compensate_accel_delay_ns = Some(a);
        c.compensate_gyro_delay_ns = Some(g);
        comp.push(spec(&format!("seed{seed:03}_compensated"), &c));
        let u = set_d_three_roll(&format!("set D seed {seed}, delays"), seed, false);
        comp.push(spec(&format!("seed{seed:03}_delays"), &u));
        let mut r = set_d_three_roll(&format!("set D seed {seed}, no delays"), seed, false);
        r.accel_delay_ns = [0; 3];
        r.gyro_delay_ns = [0; 3];
        comp.push(spec(&format!("seed{seed:03}_no_delay"), &r));
    }
    let rc = sweep(ctx, "designed_plan_compensated", comp).await?;
    o.runs += rc.len();
    let mut factors = Vec::new();
    for (i, t) in rc.chunks(3).enumerate() {
        let (c, u, r0) = (&t[0].report, &t[1].report, &t[2].report);
        let (du, dc) = (
            largest_roll_step(u, Some(r0)),
            largest_roll_step(c, Some(r0)),
        );
        factors.push(du / dc);
        if i < 3 {
            o.compensation.push(Compensation {
                quantity: format!(
                    "set D seed {}: largest roll step less the noise's own",
                    i + 1
                ),
                unit: "m/s",
                fed_back: "the six delays fitted on the designed plan".into(),
                uncompensated: du,
                compensated: dc,
            });
        }
        if ctx.reduced {
            // Few seeds, a short plan: what is left must be the fit's own error.
            let g = site_gravity_mps2();
            let sigma_s = delays_rss_s(fits[i]);
            o.checks.push(Check::absolute(
                format!("set D seed {}: the delays' roll step left by the compensation", i + 1),
                dc,
                0.0,
                5.0 * TAU * g * sigma_s,
                "docs/physics.md#roll-step and #model-fit: a delay error d leaves a step 2 pi g d; 5σ \
                 of the fitted delays together (root sum of squares of their 1σ) bounds it",
            ));
        } else {
            o.checks.push(Check::absolute(
                format!("set D seed {}: the delays' roll step compensated 1000×", i + 1),
                dc / du,
                0.0,
                1e-3,
                "docs/physics.md#compensation with the delays fitted on the designed plan; 1000× per \
                 seed is the target. Taken against the same seed's run without delays, whose steps \
                 are the noise's and the biases' own",
            ));
        }
    }
    let pts: Vec<(f64, f64)> = factors
        .iter()
        .enumerate()
        .map(|(i, f)| (i as f64 + 1.0, *f))
        .collect();
    let n_pts = pts.len() as f64;
    fig(
        ctx,
        &mut o,
        "designed_plan_compensation",
        "Per seed: how far the delays fitted on the designed plan take the three-roll plan's largest roll step down",
        &Chart::new(
            "Designed plan, set D: compensation factor of the largest roll step per seed",
            "seed",
            "uncompensated / compensated step",
        )
        .curve(Curve::new("seeds", pts, Style::Points))
        .curve(Curve::new(
            "1000x (the target)",
            vec![(1.0, 1000.0), (n_pts.max(2.0), 1000.0)],
            Style::Dashed,
        )),
    )?;
    let mut sorted = factors.clone();
    sorted.sort_by(f64::total_cmp);
    let worst = sorted.first().copied().unwrap_or(f64::NAN);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
    let met = factors.iter().filter(|&&f| f >= 1000.0).count();
    let v = &chosen.variant;
    o.text = format!(
        "`nav-log design` (docs/physics.md#experiment-design) takes the three-roll plan of section 5 \
         as its skeleton and, for set D's IMU, proposes the variant with the smallest predicted delay \
         1σ within each budget (first table: the best variant per budget). The {budget_s} s proposal \
         (every roll's turns ×{}, at {} of the axis limits, holds of {} s, the plan {} times, \
         {:.1} s) is run for {} seeds with set E's delays and set D's noise and biases, and fitted \
         (second table: the 1σ the design predicted before any run, the runs' own, and the spread; \
         the mean's distance from the truth also over each half of the seeds). \
         Each seed's fitted delays are then fed back on the three-roll plan with the same seed's \
         noise: the delays' share of the largest roll step falls {median:.0}× for the median seed, \
         {worst:.0}× for the worst; {met} of {} seeds reach 1000×. Section 5's 77 s plan gives 140× \
         for its worst seed. Per seed, 1000× needs every delay's error below about 1.4 µs \
         (2 pi g times the error against the roll step), so the worst of 50 to 100 seeds (about 3σ) \
         needs a largest delay 1σ near 0.45 µs. The first table puts that between the 1920 s and the \
         3840 s budgets for this IMU; the 3840 s proposal is the one run.{}",
        v.turns_times,
        v.rate_fraction,
        v.hold_s,
        v.repeats,
        v.duration_s,
        fits.len(),
        factors.len(),
        if biased.is_empty() {
            String::new()
        } else {
            format!(
                " Over this plan the means of {} lie more than 3 standard errors from the \
                 truth (the failed check below).",
                biased.join(", ")
            )
        }
    );
    Ok(o)
}
