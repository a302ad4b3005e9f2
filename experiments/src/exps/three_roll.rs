//! The `three_roll` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// ------------------------------------------------------------------ 4. three-roll plan

/// The three-roll plan on a 3-axis table (as `scenarios/three_roll_estimation.toml`).
pub(crate) fn three_roll_plan(title: &str) -> Scenario {
    let axes = vec![
        Axis::new("outer", [0.0, 0.0, 1.0], 60.0, 60.0),
        Axis::new("middle", [1.0, 0.0, 0.0], 60.0, 60.0),
        Axis::new("inner", [0.0, 0.0, 1.0], 60.0, 60.0),
    ];
    Scenario::new(title, axes)
        .move_to(1, 90.0)
        .hold(2.0)
        .roll(2, 1, "roll about instrument axis 1")
        .hold(2.0)
        .move_to(3, -90.0)
        .hold(2.0)
        .roll(2, 1, "roll about instrument axis 2")
        .hold(2.0)
        .move_to(1, 180.0)
        .move_to(2, 90.0)
        .hold(2.0)
        .roll(3, 1, "roll about instrument axis 3")
        .hold(2.0)
}

/// Navigation-grade instrument errors for the noisy case.
pub(crate) const NAV_GRADE_ERRORS: &str = "
[imu.accel_errors]
bias_mps2 = [1e-4, -1e-4, 5e-5]       # 10 µg class
vrw_mps_sqrt_h = [0.003, 0.003, 0.003]
[imu.gyro_errors]
bias_deg_h = [0.01, -0.01, 0.005]
arw_deg_sqrt_h = [0.002, 0.002, 0.002]
";

pub(crate) async fn three_roll(ctx: &Ctx) -> Result<Outcome> {
    // (name, accel delays, gyro delays, noise)
    let mut sets: Vec<(&str, [i64; 3], [i64; 3], bool)> = vec![
        ("A", [500_000, 1_000_000, 2_000_000], [0; 3], false),
        ("B_leading", [-300_000, 200_000, 700_000], [0; 3], false),
        (
            "C_gyro_delayed",
            [1_000_000, 1_250_000, 1_500_000],
            [250_000; 3],
            false,
        ),
        ("D_noise", [500_000, 1_000_000, 2_000_000], [0; 3], true),
    ];
    if ctx.reduced {
        sets.remove(2);
    }
    let mut specs = Vec::new();
    for (name, a, gy, noisy) in &sets {
        let mut s = three_roll_plan(&format!("three-roll estimation plan, set {name}"));
        s.accel_delay_ns = *a;
        s.gyro_delay_ns = *gy;
        if *noisy {
            s.imu_errors = NAV_GRADE_ERRORS.into();
        }
        specs.push(spec(name, &s));
    }
    let runs = sweep(ctx, "three_roll", specs.clone()).await?;
    let mut o = Outcome {
        id: "three_roll",
        title: "4. The three-roll estimation plan".into(),
        runs: runs.len(),
        ..Default::default()
    };
    let mut table = String::from(
        "| set | axis | true τ_a − τ_g (µs) | estimated (µs) | error (µs) | relative |\n|---|---|---|---|---|---|\n",
    );
    let mut pts = Vec::new();
    let mut comp_specs = Vec::new();
    for ((name, a, gy, noisy), r) in sets.iter().zip(&runs) {
        let est = r
            .report
            .predicted
            .estimated_delays
            .as_ref()
            .map(|e| e.accel_minus_gyro_delay_ns)
            .with_context(|| format!("set {name}: no estimated delays in the report"))?;
        for k in 0..3 {
            let truth = (a[k] - gy[k]) as f64;
            let e = est[k];
            pts.push((truth * 1e-3, e * 1e-3));
            table.push_str(&format!(
                "| {name} | {} | {:.3} | {:.3} | {:+.3} | {:+.2e} |\n",
                k + 1,
                truth * 1e-3,
                e * 1e-3,
                (e - truth) * 1e-3,
                (e - truth) / truth
            ));
            if *noisy {
                o.checks.push(Check::absolute(format!("set {name}, axis {}: estimate with noise and biases", k + 1), e * 1e-9, truth * 1e-9, 25e-6,
                    "docs/physics.md#three-roll three-roll law. 25 µs: VRW q = 0.003 m/s/√h = 5e-5 m/s/√s random-walks the velocity by q√T = 1.9e-4 m/s over a 14 s roll, 3 µs in s_k = dV/(2πg); τ_k sums three s_k: σ = 5.2 µs, 3σ = 16 µs. A 1e-4 m/s² bias in the rotation plane is not averaged out over the 2 s ramps at both ends: ≤ 2e-4 m/s, 3 µs per s_k, ≤ 9 µs in τ_k"));
            } else {
                o.checks.push(Check::relative(format!("set {name}, axis {}: estimate", k + 1), e * 1e-9, truth * 1e-9, 1e-2,
                    "docs/physics.md#three-roll three-roll law; 1% is the target without noise (docs/benchmarks.md#targets) (drift-corrected steps: the Coriolis and tilt drift of earlier errors is removed)"));
            }
        }
        // Feed the estimates back as accelerometer delays (the gyros' common delay gives no step).
        let mut s = three_roll_plan(&format!(
            "three-roll plan, set {name}, estimated delays compensated"
        ));
        s.accel_delay_ns = *a;
        s.gyro_delay_ns = *gy;
        if *noisy {
            s.imu_errors = NAV_GRADE_ERRORS.into();
        }
        s.compensate_accel_delay_ns = Some(est.map(|x| x.round() as i64));
        comp_specs.push(spec(&format!("{name}_compensated"), &s));
    }
    o.tables.push(table);
    let rc = sweep(ctx, "three_roll_compensated", comp_specs).await?;
    o.runs += rc.len();
    for (((name, _, _, noisy), r0), r1) in sets.iter().zip(&runs).zip(&rc) {
        let size = |rep: &sinsbench_nav::Report| {
            indices_of(rep, "roll")
                .iter()
                .map(|&i| {
                    let v = step(rep, i);
                    (v[0] * v[0] + v[1] * v[1]).sqrt()
                })
                .fold(0.0_f64, f64::max)
        };
        let (s0, s1) = (size(&r0.report), size(&r1.report));
        o.compensation.push(Compensation {
            quantity: format!("set {name}: largest horizontal roll step"),
            unit: "m/s",
            fed_back: "the three estimates as accelerometer delays".into(),
            uncompensated: s0,
            compensated: s1,
        });
        if !noisy {
            o.checks.push(Check::absolute(
                format!("set {name}: compensated roll steps"),
                s1,
                0.0,
                s0 * 1e-2,
                "docs/physics.md#compensation; 1% is the factor-of-100 target (docs/benchmarks.md#targets)",
            ));
        }
    }
    o.text = "The plan of docs/physics.md#three-roll on a 3-axis table: each instrument axis in turn horizontal along North, a 2π roll \
              about it, with 2 s holds before and after. Each step is taken less the drift that the errors carried into \
              the roll cause during it (the Coriolis term of the velocity error and the tilt of the attitude error \
              at its start), so earlier steps do not leak into later ones; the report also gives the step bridged \
              between line fits over the holds, which is exact without noise but lets a body-fixed bias seen in \
              the holds leak in (25 µs here with set D's biases). `τ_1 = s_2 + s_3 − s_1` \
              etc., with `s_k = dV_k/(2πg)`, gives each accelerometer delay relative to the gyros (negative: the \
              accelerometer leads). Set D adds navigation-grade biases and noise.".into();
    let lo = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let hi = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    fig(
        ctx,
        &mut o,
        "three_roll_estimates",
        "Estimated against true relative delays, all sets",
        &Chart::new(
            "Three-roll plan: estimated vs true tau_a - tau_g",
            "true delay (µs)",
            "estimated delay (µs)",
        )
        .curve(Curve::new("estimates", pts, Style::Points))
        .curve(Curve::new(
            "estimate = truth",
            vec![(lo, lo), (hi, hi)],
            Style::Dashed,
        )),
    )?;
    Ok(o)
}
