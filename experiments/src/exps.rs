//! The paper's bench experiments (docs/physics.md), each run through the real services,
//! with the delays estimated from the navigation errors and fed back to the navigation
//! client (compensation). Every experiment has a full size (for the figures in
//! `docs/experiments.md`) and a reduced size (for the tests).

use crate::plot::{Chart, Curve, Style, save};
use crate::report::*;
use crate::scenario::{Axis, Scenario, site_gravity_mps2};
use crate::sweep::{RunOutput, RunSpec, SweepOptions, run_sweep, write_table};
use anyhow::{Context, Result};
use sinsbench_nav::predictions::{
    heading_drift_from_nu_up, rocking_mean_nu_up, rocking_mean_nu_up_small, unequal_delay_east_step,
};
use std::f64::consts::{PI, TAU};
use std::path::PathBuf;
use std::time::Instant;

/// Where an experiment writes and how big it is.
#[derive(Clone, Debug)]
pub struct Ctx {
    pub sweep: SweepOptions,
    pub fig_dir: PathBuf,
    pub reduced: bool,
}

/// The experiments, in the order of the page docs/experiments.md.
pub const ALL: [&str; 9] = [
    "roll_staircase",
    "unequal_delays",
    "gyro_vs_accel",
    "three_roll",
    "model_fit",
    "rocking",
    "precession",
    "bench_log",
    "designed_plan",
];

/// Runs experiment `id`.
pub async fn run(ctx: &Ctx, id: &str) -> Result<Outcome> {
    let t0 = Instant::now();
    let mut o = match id {
        "roll_staircase" => roll_staircase(ctx).await,
        "unequal_delays" => unequal_delays(ctx).await,
        "gyro_vs_accel" => gyro_vs_accel(ctx).await,
        "three_roll" => three_roll(ctx).await,
        "model_fit" => model_fit(ctx).await,
        "rocking" => rocking(ctx).await,
        "precession" => precession(ctx).await,
        "bench_log" => bench_log(ctx).await,
        "designed_plan" => designed_plan(ctx).await,
        other => anyhow::bail!("unknown experiment {other:?}; known: {ALL:?}"),
    }
    .with_context(|| format!("experiment {id}"))?;
    o.wall_s = t0.elapsed().as_secs_f64();
    Ok(o)
}

/// Runs `specs` in the experiment's own folder; every run must end ok (a failed run is
/// an error naming it and its reason, never a silently missing point).
async fn sweep(ctx: &Ctx, id: &str, specs: Vec<RunSpec>) -> Result<Vec<RunOutput>> {
    let mut opts = ctx.sweep.clone();
    opts.out = ctx.sweep.out.join(id);
    let runs = run_sweep(&opts, &specs).await?;
    write_table(&opts.out, &runs)?;
    for r in &runs {
        anyhow::ensure!(r.ok, "run {} failed: {}", r.name, r.report.status.reason);
    }
    Ok(runs)
}

fn spec(name: &str, s: &Scenario) -> RunSpec {
    RunSpec {
        name: name.into(),
        toml: s.toml(),
    }
}

fn fig(ctx: &Ctx, o: &mut Outcome, stem: &str, caption: &str, chart: &Chart) -> Result<()> {
    std::fs::create_dir_all(&ctx.fig_dir)?;
    save(chart, &ctx.fig_dir.join(stem))?;
    o.figures.push((stem.to_string(), caption.to_string()));
    Ok(())
}

/// (t, column) pairs of a run's series.
fn series_xy(r: &RunOutput, col: &str, scale: f64) -> Result<Vec<(f64, f64)>> {
    let s = r.series()?;
    let t = s.column("t_s")?;
    let y = s.column(col)?;
    Ok(t.into_iter()
        .zip(y)
        .filter(|(_, y)| y.is_finite())
        .map(|(t, y)| (t, y * scale))
        .collect())
}

const MS: i64 = 1_000_000;

/// The closed form's tolerance for a roll step, shared by the roll experiments.
const ROLL_TOL: f64 = 1e-3;
const ROLL_WHY: &str = "docs/physics.md#roll-step and #unequal-delays. 0.1%: the closed form leaves out the Schuler and Earth-rate coupling during the ~13 s roll, measured at 5e-5 relative in tests/tests/navigation.rs; the integration floor is 7e-9 m/s per turn";

// ---------------------------------------------------------------- 1. Fig. 2 staircase

async fn roll_staircase(ctx: &Ctx) -> Result<Outcome> {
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

// ------------------------------------------------------- 2. unequal accelerometer delays

async fn unequal_delays(ctx: &Ctx) -> Result<Outcome> {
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

// --------------------------------------------------- 3. gyro vs accelerometer delays

async fn gyro_vs_accel(ctx: &Ctx) -> Result<Outcome> {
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

// ------------------------------------------------------------------ 4. three-roll plan

/// The three-roll plan on a 3-axis table (as `scenarios/three_roll_estimation.toml`).
fn three_roll_plan(title: &str) -> Scenario {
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
const NAV_GRADE_ERRORS: &str = "
[imu.accel_errors]
bias_mps2 = [1e-4, -1e-4, 5e-5]       # 10 µg class
vrw_mps_sqrt_h = [0.003, 0.003, 0.003]
[imu.gyro_errors]
bias_deg_h = [0.01, -0.01, 0.005]
arw_deg_sqrt_h = [0.002, 0.002, 0.002]
";

async fn three_roll(ctx: &Ctx) -> Result<Outcome> {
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

// ---------------------------------------------------------------- 4b. the model fit

/// `[nav.estimate]` of the model-fit runs (delays and biases, 0.1 s epochs).
const FIT_TABLES: &str = "\n[nav.estimate]\nepoch_s = 0.1\n";
/// Set E's delays (ns): accelerometers, gyros; away from every test's.
const SET_E_ACCEL_NS: [i64; 3] = [730_000, -260_000, 1_410_000];
const SET_E_GYRO_NS: [i64; 3] = [-120_000, 340_000, 55_000];
/// Set D's biases (NAV_GRADE_ERRORS), as the fit reports them (m/s², deg/h).
const D_ACCEL_BIAS_MPS2: [f64; 3] = [1e-4, -1e-4, 5e-5];
const D_GYRO_BIAS_DEG_H: [f64; 3] = [0.01, -0.01, 0.005];

/// The run's model fit, which must exist and have converged.
fn fit_of(r: &RunOutput) -> Result<&sinsbench_nav::report::ModelFit> {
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
fn fitted_delays_ns(f: &sinsbench_nav::report::ModelFit) -> Result<([i64; 3], [i64; 3])> {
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
fn delays_rss_s(f: &sinsbench_nav::report::ModelFit) -> f64 {
    f.parameters
        .iter()
        .filter(|p| p.name.starts_with("tau"))
        .map(|p| (p.sigma.unwrap_or(f64::INFINITY) * 1e-9).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The true value of fitted parameter `name` in its report unit.
fn fit_truth(name: &str, a: &[i64; 3], g: &[i64; 3], biased: bool) -> Result<f64> {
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
fn largest_roll_step(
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

async fn model_fit(ctx: &Ctx) -> Result<Outcome> {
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

// --------------------------------------------------------------------- 5. rocking

fn rocking_scenario(
    title: &str,
    psi0_deg: f64,
    amp_deg: f64,
    f_hz: f64,
    dtau_ns: i64,
    duration_s: f64,
    rate_hz: u32,
) -> Scenario {
    let ramp = 2.0 / f_hz;
    let axes = vec![Axis {
        name: "rocking",
        direction_enu: [0.0, 1.0, 0.0],
        max_rate_deg_s: 1000.0,
        max_accel_deg_s2: None,
        range_deg: None,
    }];
    let mut s = Scenario::new(title, axes).segment(format!(
        "kind = \"rocking\"\naxis = 1\namplitude_deg = {amp_deg:?}\nfrequency_hz = {f_hz:?}\nduration_s = {duration_s:?}\nramp_s = {ramp:?}"
    ));
    // Axis 2 at heading psi0 (clockwise) from the North rocking axis: the mount's yaw
    // turns counterclockwise (docs/physics.md#rocking-j1).
    s.mount_euler_zyx_deg = Some([-psi0_deg, 0.0, 0.0]);
    s.gyro_delay_ns = [dtau_ns, 0, 0];
    s.rate_hz = rate_hz;
    s.series_every_s = 1.0 / (8.0 * f_hz);
    s
}

/// The J1-law heading drift (deg/h) and its small-amplitude form at psi0 = 45°.
fn j1_drift_deg_h(amp_rad: f64, f_hz: f64, dtau_s: f64) -> (f64, f64) {
    let w = TAU * f_hz;
    let to = |nu: f64| heading_drift_from_nu_up(nu).to_degrees() * 3600.0;
    (
        to(rocking_mean_nu_up(amp_rad, w, PI / 4.0, dtau_s)),
        to(rocking_mean_nu_up_small(amp_rad, w, PI / 4.0, dtau_s)),
    )
}

/// The amplitude whose J1-law drift is `drift` (deg/h, magnitude), by bisection on
/// the monotonic branch below the first maximum of x J1(x) (x < 2.4 rad).
fn j1_amplitude(drift: f64, f_hz: f64, dtau_s: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 2.4);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if j1_drift_deg_h(mid, f_hz, dtau_s).0.abs() < drift {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The mean heading drift (deg/h) of a rocking run: the change of the heading error
/// (`att_err_u_rad`) between two whole periods of the rocking where its amplitude is
/// steady (after the ramp of two periods), over the time between them. The heading
/// error ripples at twice the rocking frequency; over whole periods the ripple cancels
/// exactly, where a line fit over a few periods would leave ~3/(π N ω T) of it.
fn heading_drift_deg_h(r: &RunOutput, f_hz: f64) -> Result<f64> {
    let (a, b) = segment_span(&r.report, 1);
    let period = 1.0 / f_hz;
    let periods = ((b - a) * f_hz).round();
    let (t0, t1) = (a + 3.0 * period, a + (periods - 3.0) * period);
    anyhow::ensure!(t1 > t0, "run {}: too short for a steady window", r.name);
    let s = r.series()?;
    let t = s.column("t_s")?;
    let y = s.column("att_err_u_rad")?;
    // The series is decimated to about 1/8 period at sample times: interpolate.
    let at = |x: f64| -> Result<f64> {
        let k = t.partition_point(|&ti| ti <= x);
        anyhow::ensure!(
            k > 0 && k < t.len(),
            "run {}: {x} s outside the series",
            r.name
        );
        Ok(y[k - 1] + (y[k] - y[k - 1]) * (x - t[k - 1]) / (t[k] - t[k - 1]))
    };
    Ok(((at(t1)? - at(t0)?) / (t1 - t0)).to_degrees() * 3600.0)
}

async fn rocking(ctx: &Ctx) -> Result<Outcome> {
    let red = ctx.reduced;
    let mut o = Outcome {
        id: "rocking",
        title: "6. Harmonic rocking with an inter-axis gyro delay".into(),
        ..Default::default()
    };
    // (a) drift against psi0: 8° at 2 Hz, dtau = 10 µs.
    let psis: Vec<f64> = if red {
        vec![0.0, 45.0, 90.0, 135.0]
    } else {
        (0..=12).map(|k| 15.0 * f64::from(k)).collect()
    };
    let dur_a = if red { 8.0 } else { 24.0 };
    let specs: Vec<RunSpec> = psis
        .iter()
        .map(|&p| {
            spec(
                &format!("psi0_{p:.0}"),
                &rocking_scenario(
                    &format!("rocking 8 deg at 2 Hz, psi0 = {p} deg"),
                    p,
                    8.0,
                    2.0,
                    10_000,
                    dur_a,
                    2000,
                ),
            )
        })
        .collect();
    let ra = sweep(ctx, "rocking_psi0", specs).await?;
    o.runs += ra.len();
    let (mut sins_pts, mut law_pts) = (Vec::new(), Vec::new());
    let mut peak: f64 = 0.0;
    for (&p, r) in psis.iter().zip(&ra) {
        let d = heading_drift_deg_h(r, 2.0)?;
        let law = closed_form(&r.report, 1)
            .and_then(|c| c.heading_drift_deg_h)
            .with_context(|| format!("psi0 {p}: no J1 prediction"))?;
        peak = peak.max(law.abs());
        sins_pts.push((p, d));
        law_pts.push((p, law));
    }
    for ((p, d), (_, law)) in sins_pts.iter().zip(&law_pts) {
        o.checks.push(Check::absolute(format!("drift at psi0 = {p}°"), *d, *law, 2e-3 * peak,
            "docs/physics.md#rocking-j1 eqs. 26–31 (J1 law, sin 2ψ0 shape). 0.2% of the peak: 2.4e-5 measured at this amplitude over 60 s in tests/tests/navigation.rs; the shorter fit window leaves the heading error's 2f ripple (amplitude ~κ0²ω dτ/8) in the slope at ~1e-4"));
        if (*p - 45.0).abs() < 1e-9 {
            o.rows.push(Row::new(
                "heading drift, 8° at 2 Hz, ψ0 = 45°, dτ = 10 µs",
                "deg/h",
                Some(*law),
                None,
                *d,
            ));
        }
    }
    fig(
        ctx,
        &mut o,
        "rocking_psi0",
        "Heading drift against the heading ψ0 of the instrument axes: the sin 2ψ0 shape",
        &Chart::new(
            "Rocking 8 deg at 2 Hz, dtau = 10 µs: drift vs psi0",
            "psi0 (deg)",
            "heading drift (deg/h)",
        )
        .curve(Curve::new("full SINS", sins_pts, Style::Points))
        .curve(Curve::new("J1 law", law_pts, Style::Line)),
    )?;

    // (b) drift against amplitude at 0.5 Hz: the J1 law and where the small form fails.
    let amps: Vec<f64> = if red {
        vec![5.0, 30.0, 60.0]
    } else {
        vec![2.0, 5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 90.0]
    };
    let dur_b = if red { 16.0 } else { 30.0 };
    let dtau_b = 10e-6;
    let specs: Vec<RunSpec> = amps
        .iter()
        .map(|&a| {
            spec(
                &format!("amp_{a:.0}deg"),
                &rocking_scenario(
                    &format!("rocking {a} deg at 0.5 Hz, psi0 = 45 deg"),
                    45.0,
                    a,
                    0.5,
                    10_000,
                    dur_b,
                    2000,
                ),
            )
        })
        .collect();
    let rb = sweep(ctx, "rocking_amplitude", specs).await?;
    o.runs += rb.len();
    let mut pts = Vec::new();
    // The sign of psi0 in the mounting convention (the report's closed form knows it).
    let mut sign = 1.0;
    for (&a, r) in amps.iter().zip(&rb) {
        let d = heading_drift_deg_h(r, 0.5)?;
        let law = closed_form(&r.report, 1)
            .and_then(|c| c.heading_drift_deg_h)
            .with_context(|| format!("{a} deg: no J1 prediction"))?;
        let small = closed_form(&r.report, 1)
            .and_then(|c| c.heading_drift_small_amplitude_deg_h)
            .with_context(|| format!("{a} deg: no small-amplitude prediction"))?;
        sign = (law / j1_drift_deg_h(a.to_radians(), 0.5, dtau_b).0).signum();
        pts.push((a, d));
        o.checks.push(Check::relative(format!("drift at {a}° (J1 law)"), d, law, 2e-3,
            "docs/physics.md#rocking-j1 eq. 31, exact in κ0. 0.2%: 4.4e-4 measured at 30° over 60 s in tests/tests/navigation.rs (finite window: the 2f ripple); 5x that"));
        if (59.0..=61.0).contains(&a) {
            o.rows.push(Row::new(
                "heading drift, 60° at 0.5 Hz, dτ = 10 µs (J1 law)",
                "deg/h",
                Some(law),
                None,
                d,
            ));
            o.rows.push(Row::new(
                "  same, small-amplitude form",
                "deg/h",
                Some(small),
                None,
                d,
            ));
            o.checks.push(Check::absolute("the small-amplitude form fails at 60°: |SINS/small − 1|", (d / small - 1.0).abs(), 0.5, 0.45,
                "docs/physics.md#rocking-j1: κ0²/4 replaces κ0 J1(κ0)/2, off by ~κ0²/8 = 14% at 60°; the check asserts it is off by more than 5%"));
        }
    }
    let dense: Vec<f64> = (1..=100).map(|k| 0.9 * f64::from(k)).collect();
    fig(
        ctx,
        &mut o,
        "rocking_amplitude",
        "Heading drift against the rocking amplitude at 0.5 Hz: the exact J1 law and the small-amplitude form",
        &Chart::new(
            "Rocking at 0.5 Hz, psi0 = 45 deg, dtau = 10 µs: drift vs amplitude",
            "amplitude kappa0 (deg)",
            "heading drift (deg/h)",
        )
        .curve(Curve::new("full SINS", pts, Style::Points))
        .curve(Curve::new(
            "J1 law (exact)",
            dense
                .iter()
                .map(|&a| (a, sign * j1_drift_deg_h(a.to_radians(), 0.5, dtau_b).0))
                .collect(),
            Style::Line,
        ))
        .curve(Curve::new(
            "small-amplitude form",
            dense
                .iter()
                .map(|&a| (a, sign * j1_drift_deg_h(a.to_radians(), 0.5, dtau_b).1))
                .collect(),
            Style::Dashed,
        )),
    )?;

    // (c) Paper Fig. 4: the amplitude giving 0.01 deg/h with dtau = 1 µs, found from runs.
    let target: f64 = 0.01;
    let dtau = 1e-6;
    let freqs: Vec<f64> = if red {
        vec![0.5, 10.0, 100.0]
    } else {
        vec![0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]
    };
    let iterations = if red { 2 } else { 3 };
    let rate = |f: f64| (200.0 * f).max(2000.0) as u32;
    let dur = |f: f64| {
        if red {
            (12.0 / f).max(3.0)
        } else {
            (30.0 / f).max(8.0)
        }
    };
    // Start from the paper's small-amplitude formula; each run rescales the amplitude
    // by sqrt(target / drift) (drift ∝ κ0² near the answer).
    let mut amp: Vec<f64> = freqs
        .iter()
        .map(|&f| (target.to_radians() / 3600.0 / dtau).sqrt() / (PI * f))
        .collect();
    let mut last = vec![f64::NAN; freqs.len()];
    for it in 0..iterations {
        let specs: Vec<RunSpec> = freqs
            .iter()
            .zip(&amp)
            .map(|(&f, &a)| {
                spec(
                    &format!("f{f}_it{it}"),
                    &rocking_scenario(
                        &format!("Fig. 4 search, {f} Hz, iteration {it}"),
                        45.0,
                        a.to_degrees(),
                        f,
                        1000,
                        dur(f),
                        rate(f),
                    ),
                )
            })
            .collect();
        let rc = sweep(ctx, &format!("rocking_fig4_it{it}"), specs).await?;
        o.runs += rc.len();
        for (k, r) in rc.iter().enumerate() {
            last[k] = heading_drift_deg_h(r, freqs[k])?.abs();
            amp[k] *= (target / last[k]).sqrt();
        }
    }
    let mut sim_pts = Vec::new();
    let mut table = String::from(
        "| f (Hz) | κ0 from runs (arcmin) | J1 law (arcmin) | small-amplitude form (arcmin) | last run's drift (deg/h) |\n|---|---|---|---|---|\n",
    );
    for (k, &f) in freqs.iter().enumerate() {
        let law = j1_amplitude(target, f, dtau);
        let small = (target.to_radians() / 3600.0 / dtau).sqrt() / (PI * f);
        let am = |x: f64| x.to_degrees() * 60.0;
        sim_pts.push((f, am(amp[k])));
        table.push_str(&format!(
            "| {f} | {:.4} | {:.4} | {:.4} | {:.5} |\n",
            am(amp[k]),
            am(law),
            am(small),
            last[k]
        ));
        o.checks.push(Check::relative(format!("Fig. 4 amplitude at {f} Hz"), amp[k], law, 1e-2,
            "docs/physics.md#rocking-j1 eq. 31 solved for κ0 at 0.01 deg/h. 1%: drift ∝ κ0², so 1% in κ0 is 2% in drift, well above the ~1e-3 fit error of the runs; the search converges quadratically"));
    }
    o.tables.push(table);
    let dense_f: Vec<f64> = (0..=60)
        .map(|k| 0.5 * 10f64.powf(f64::from(k) / 60.0 * (200f64).log10()))
        .collect();
    fig(
        ctx,
        &mut o,
        "rocking_fig4",
        "Paper Fig. 4: the rocking amplitude that gives 0.01 deg/h with dτ = 1 µs, against frequency",
        &Chart::new(
            "Fig. 4: amplitude for 0.01 deg/h, dtau = 1 µs",
            "rocking frequency (Hz)",
            "amplitude kappa0 (arcmin)",
        )
        .log_log()
        .curve(Curve::new("from runs (full SINS)", sim_pts, Style::Points))
        .curve(Curve::new(
            "J1 law",
            dense_f
                .iter()
                .map(|&f| (f, j1_amplitude(target, f, dtau).to_degrees() * 60.0))
                .collect(),
            Style::Line,
        ))
        .curve(Curve::new(
            "sqrt(nu/dtau)/(pi f)",
            dense_f
                .iter()
                .map(|&f| {
                    (
                        f,
                        ((target.to_radians() / 3600.0 / dtau).sqrt() / (PI * f)).to_degrees()
                            * 60.0,
                    )
                })
                .collect(),
            Style::Dashed,
        )),
    )?;

    // Compensation: dtau estimated from the psi0 = 45° run by the J1 law, fed back.
    let i45 = psis
        .iter()
        .position(|&p| (p - 45.0).abs() < 1e-9)
        .expect("45 in the sweep");
    let d45 = heading_drift_deg_h(&ra[i45], 2.0)?;
    // deg/h per second of dtau, by the J1 law in the report of that run (dtau = 10 µs).
    let per_s = closed_form(&ra[i45].report, 1)
        .and_then(|c| c.heading_drift_deg_h)
        .context("no J1 prediction at 45 deg")?
        / 10e-6;
    let dtau_hat_ns = (d45 / per_s * 1e9).round() as i64;
    let mut s = rocking_scenario(
        "rocking 8 deg at 2 Hz, psi0 = 45 deg, estimated dtau compensated",
        45.0,
        8.0,
        2.0,
        10_000,
        dur_a,
        2000,
    );
    s.compensate_gyro_delay_ns = Some([dtau_hat_ns, 0, 0]);
    let rc = sweep(
        ctx,
        "rocking_compensated",
        vec![spec("psi0_45_compensated", &s)],
    )
    .await?;
    o.runs += 1;
    let dc = heading_drift_deg_h(&rc[0], 2.0)?;
    o.compensation.push(Compensation {
        quantity: "heading drift, 8° at 2 Hz, ψ0 = 45°".into(),
        unit: "deg/h",
        fed_back: format!(
            "tau_g1 = {dtau_hat_ns} ns (dτ from the drift by the J1 law; true 10000)"
        ),
        uncompensated: d45,
        compensated: dc,
    });
    o.checks.push(Check::absolute(
        "compensated rocking drift",
        dc.abs(),
        0.0,
        d45.abs() * 1e-2,
        "docs/physics.md#compensation (gyro: correct by T_g ω); 1% is the factor-of-100 target (docs/benchmarks.md#targets)",
    ));
    o.text = "A single horizontal axis along North rocks the IMU as `κ0 sin ωt`; instrument axes 1, 2 lie horizontal at \
              heading ψ0 (the mounting's yaw) and the gyro of axis 1 lags that of axis 2 by dτ. docs/physics.md#rocking-j1 eqs. 26–31: \
              the mean vertical rate error is `κ0 ω² J1(κ0) sin 2ψ0 dτ/2`, seen as a steady heading drift. Three sweeps: \
              ψ0, the amplitude (where κ0²/4 stops being a good stand-in for κ0 J1(κ0)/2), and the paper's Fig. 4, \
              where for each frequency the amplitude giving 0.01 deg/h with dτ = 1 µs is found by runs of the full loop \
              (a few rescaling runs per frequency, started from the small-amplitude formula).".into();
    Ok(o)
}

// ------------------------------------------------------------------ 6. precession

fn precession_scenario(detuning: f64, duration_s: f64, comp: Option<[i64; 3]>) -> Scenario {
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
fn tilt_rate_deg_h(r: &RunOutput, t0: f64, t1: f64) -> Result<[f64; 2]> {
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

async fn precession(ctx: &Ctx) -> Result<Outcome> {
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

/// One bench-log case: the encoders' count and rate, the IMU's noise, and how many
/// re-quantised truths estimate the encoders' share of the uncertainty.
struct LogCase {
    name: &'static str,
    lsb_deg: f64,
    rate_hz: f64,
    knot_ms: f64,
    noisy: bool,
    truth_runs: u32,
    /// The encoders' zero, in counts off the plan's angles, per axis.
    zero_counts: [f64; 3],
    /// The table's servo error (deg RMS per axis; `nav-log export --servo-error-deg`).
    servo_deg: f64,
    /// The mount the navigation takes, where it is not the IMU's (zyx Euler, deg).
    mount_taken_deg: Option<[f64; 3]>,
    /// Whether the fit estimates the alignment (docs/physics.md#alignment).
    alignment: bool,
    /// Whether the IMU's instruments are misaligned (`MISALIGNED_IMU`) and the fit
    /// estimates it (docs/physics.md#misalignment).
    misaligned: bool,
}

impl LogCase {
    /// A case on the plan's own motion, mount known, no alignment fitted.
    fn plain(name: &'static str, lsb_deg: f64, rate_hz: f64, knot_ms: f64) -> Self {
        Self {
            name,
            lsb_deg,
            rate_hz,
            knot_ms,
            noisy: false,
            truth_runs: 0,
            zero_counts: [0.0; 3],
            servo_deg: 0.0,
            mount_taken_deg: None,
            alignment: false,
            misaligned: false,
        }
    }

    /// A real table: a servo error of 1e-3 deg RMS, encoders of 1e-4 deg counts at
    /// 500 Hz with their zero off the plan's, the mount known to 7 arcsec.
    fn real_table(name: &'static str, truth_runs: u32, noisy: bool, alignment: bool) -> Self {
        Self {
            noisy,
            truth_runs,
            zero_counts: [0.37, -0.21, 0.13],
            servo_deg: 1e-3,
            mount_taken_deg: Some(REAL_TABLE_MOUNT_OFF_DEG),
            alignment,
            ..Self::plain(name, 1e-4, 500.0, 20.0)
        }
    }
}

/// The misalignments of an IMU calibrated coarsely (µrad, `[imu.*_errors]` lines):
/// 60 to 200 µrad, every term.
const MISALIGNED_IMU: [&str; 2] = [
    "misalignment_urad = [[0, 120, -80], [150, 0, 60], [-90, 110, 0]]\n",
    "misalignment_urad = [[0, -140, 95], [200, 0, -75], [-60, 130, 0]]\n",
];

/// How far the mount a real-table case navigates with is off the IMU's (zyx, deg).
const REAL_TABLE_MOUNT_OFF_DEG: [f64; 3] = [2e-3, -1e-3, 5e-4];

/// What `nav-log run` gave for a case: per delay (name, fitted, fit 1σ, total 1σ).
type LogFit = Vec<(String, f64, f64, Option<f64>)>;

/// Exports the case's emulated run as CSV logs and runs `nav-log run` on them.
fn bench_log_case(
    bin: &std::path::Path,
    dir: &std::path::Path,
    sc: &Scenario,
    c: &LogCase,
) -> Result<LogFit> {
    std::fs::create_dir_all(dir)?;
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, sc.toml())?;
    let nav_log = bin.join("nav-log");
    let run = |args: Vec<String>| -> Result<()> {
        let out = std::process::Command::new(&nav_log)
            .args(&args)
            .output()
            .with_context(|| format!("cannot run {}", nav_log.display()))?;
        anyhow::ensure!(
            out.status.success(),
            "nav-log {} failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
        Ok(())
    };
    let p = |x: &std::path::Path| x.display().to_string();
    run(vec![
        "export".into(),
        p(&scenario),
        "--out".into(),
        p(dir),
        "--encoder-rate-hz".into(),
        c.rate_hz.to_string(),
        "--encoder-lsb-deg".into(),
        c.lsb_deg.to_string(),
        format!(
            "--encoder-zero-counts={},{},{}",
            c.zero_counts[0], c.zero_counts[1], c.zero_counts[2]
        ),
        "--servo-error-deg".into(),
        c.servo_deg.to_string(),
    ])?;
    // What the navigation takes: the mount it believes, the alignment fitted or not.
    let mut taken = sc.clone();
    if let Some(m) = c.mount_taken_deg {
        taken.mount_euler_zyx_deg = Some(m);
    }
    if c.alignment {
        taken.nav_tables = format!("{FIT_TABLES}alignment = true\n");
    }
    if c.misaligned {
        taken.nav_tables.push_str("misalignments = true\n");
    }
    let navigated = dir.join("navigated.toml");
    std::fs::write(&navigated, taken.toml())?;
    run(vec![
        "run".into(),
        p(&navigated),
        "--imu".into(),
        p(&dir.join("imu.csv")),
        "--encoders".into(),
        p(&dir.join("encoders.csv")),
        "--knot-ms".into(),
        c.knot_ms.to_string(),
        "--encoder-lsb-deg".into(),
        if c.truth_runs > 0 { c.lsb_deg } else { 0.0 }.to_string(),
        "--truth-runs".into(),
        c.truth_runs.to_string(),
        "--report-dir".into(),
        p(&dir.join("report")),
    ])?;
    let r = sinsbench_nav::Report::read(&dir.join("report").join("report.json"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    anyhow::ensure!(r.status.ok, "case {}: {}", c.name, r.status.reason);
    let fit = r
        .predicted
        .model_fit
        .as_ref()
        .context("no model fit in the report")?;
    let total = r.encoder_truth.as_ref().map(|e| &e.total_sigma);
    let mut v = Vec::new();
    for (i, q) in fit.parameters.iter().enumerate() {
        if !q.name.starts_with("tau") {
            continue;
        }
        let (Some(x), Some(s)) = (q.value, q.sigma) else {
            anyhow::bail!("case {}: {} not observed", c.name, q.name);
        };
        let t = total.and_then(|t| t.get(i)).and_then(|t| t.sigma);
        v.push((q.name.clone(), x, s, t));
    }
    Ok(v)
}

async fn bench_log(ctx: &Ctx) -> Result<Outcome> {
    // Set E's delays (model_fit), away from the tests' scenario.
    let (da, dg) = (SET_E_ACCEL_NS, SET_E_GYRO_NS);
    let full = !ctx.reduced;
    let boot = if full { 8 } else { 4 };
    let mut cases = vec![LogCase::plain("exact", 0.0, 500.0, 20.0)];
    if full {
        for (name, lsb) in [("lsb_1e-6", 1e-6), ("lsb_1e-5", 1e-5)] {
            cases.push(LogCase {
                truth_runs: boot,
                ..LogCase::plain(name, lsb, 500.0, 20.0)
            });
        }
    }
    cases.push(LogCase {
        truth_runs: if full { boot } else { 0 },
        ..LogCase::plain("lsb_1e-4", 1e-4, 500.0, 20.0)
    });
    if full {
        // The encoders' zero off the plan's angles: holds are no longer count-aligned.
        for (name, z) in [
            ("lsb_1e-4_zero_a", [0.37, -0.21, 0.13]),
            ("lsb_1e-4_zero_b", [-0.44, 0.29, 0.08]),
        ] {
            cases.push(LogCase {
                truth_runs: boot,
                zero_counts: z,
                ..LogCase::plain(name, 1e-4, 500.0, 20.0)
            });
        }
        cases.push(LogCase::plain("lsb_1e-4_100hz", 1e-4, 100.0, 50.0));
        cases.push(LogCase::plain("lsb_1e-4_2000hz", 1e-4, 2000.0, 20.0));
    }
    cases.push(LogCase {
        noisy: true,
        truth_runs: boot,
        zero_counts: [0.37, -0.21, 0.13],
        ..LogCase::plain("noisy_lsb_1e-4", 1e-4, 500.0, 20.0)
    });
    // A real table: it follows the plan with a servo error, and the IMU's mount is
    // known to arcseconds only (docs/physics.md#alignment).
    cases.push(LogCase::real_table("real_table", boot, true, true));
    if full {
        cases.push(LogCase::real_table(
            "real_table_no_imu_noise",
            boot,
            false,
            true,
        ));
        cases.push(LogCase::real_table(
            "real_table_alignment_not_fitted",
            0,
            false,
            false,
        ));
        // An IMU calibrated coarsely: its misalignments fitted with the alignment.
        cases.push(LogCase {
            misaligned: true,
            ..LogCase::real_table("real_table_misaligned_imu", boot, true, true)
        });
    }
    let out = ctx.sweep.out.join("bench_log");
    let bin = ctx.sweep.bin_dir.clone();
    let jobs = ctx.sweep.jobs.max(1);
    let mut results: Vec<Option<LogFit>> = (0..cases.len()).map(|_| None).collect();
    let cases = std::sync::Arc::new(cases);
    for start in (0..cases.len()).step_by(jobs) {
        let mut handles = Vec::new();
        for i in start..(start + jobs).min(cases.len()) {
            let (cases, bin, dir) = (cases.clone(), bin.clone(), out.join(cases[i].name));
            handles.push(tokio::task::spawn_blocking(move || {
                let c = &cases[i];
                let mut s = three_roll_plan(&format!("bench log, {}", c.name));
                s.accel_delay_ns = da;
                s.gyro_delay_ns = dg;
                s.nav_tables = FIT_TABLES.into();
                if c.noisy {
                    s.imu_errors = format!("seed = 1\n{NAV_GRADE_ERRORS}");
                }
                if c.misaligned {
                    let [a, g] = MISALIGNED_IMU;
                    s.imu_errors = s
                        .imu_errors
                        .replace("[imu.accel_errors]\n", &format!("[imu.accel_errors]\n{a}"))
                        .replace("[imu.gyro_errors]\n", &format!("[imu.gyro_errors]\n{g}"));
                    if !(s.imu_errors.contains(a) && s.imu_errors.contains(g)) {
                        let e = anyhow::anyhow!("the misalignments found no [imu.*_errors]");
                        return (i, Err(e));
                    }
                }
                (i, bench_log_case(&bin, &dir, &s, c))
            }));
        }
        for h in handles {
            let (i, r) = h.await.context("a bench-log case panicked")?;
            results[i] = Some(r.with_context(|| format!("bench-log case {}", cases[i].name))?);
        }
    }
    let results: Vec<LogFit> = results
        .into_iter()
        .map(|r| r.expect("every case ran"))
        .collect();
    let mut o = Outcome {
        id: "bench_log",
        title: "8. Bench logs: the truth from the table's encoders".into(),
        runs: cases.len(),
        ..Default::default()
    };
    let truth = |name: &str| fit_truth(name, &da, &dg, false);
    let mut table = String::from(
        "| case | encoder count (deg) | zero (counts off the plan) | encoder rate (Hz) | servo error (deg RMS) | mount taken | alignment fitted | IMU noise | worst delay error (ns) | of | its encoder share 1σ (ns) | worst error / total 1σ |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut points = Vec::new();
    let mut shares = Vec::new();
    for (c, fit) in cases.iter().zip(&results) {
        let mut worst = (0.0f64, String::new(), None::<f64>);
        let mut worst_ratio: Option<f64> = None;
        for (name, v, sd, total) in fit {
            let e = v - truth(name)?;
            if e.abs() >= worst.0.abs() {
                let share = total.map(|t| (t * t - sd * sd).max(0.0).sqrt());
                worst = (e, name.clone(), share);
            }
            if let Some(t) = total {
                let r = e.abs() / t;
                worst_ratio = Some(worst_ratio.map_or(r, |w: f64| w.max(r)));
            }
            if c.name == "exact" {
                o.checks.push(Check::absolute(
                    format!("exact encoders: {name}"),
                    *v,
                    truth(name)?,
                    1.0,
                    "docs/physics.md#encoder-truth: without rounding the rebuilt truth is the plan's to 1e-13 deg, \
                     so the model fit's 1 ns target of docs/physics.md#model-fit holds through the CSV logs",
                ));
            }
            if c.noisy || (c.alignment && c.truth_runs > 0) {
                let t = total.context("a total 1σ for the case")?;
                o.checks.push(Check::absolute(
                    format!("{}: {name} within 3 total 1σ", c.name),
                    *v,
                    truth(name)?,
                    3.0 * t,
                    "docs/physics.md#encoder-truth: the fit's 1σ (IMU white noise) and the encoders' share from \
                     re-quantised truths in quadrature; 3σ holds for all six with probability 0.98",
                ));
            }
        }
        table.push_str(&format!(
            "| {} | {} | {:?} | {} | {} | {} | {} | {} | {:+.1} | {} | {} | {} |\n",
            c.name,
            if c.lsb_deg > 0.0 {
                format!("{:e}", c.lsb_deg)
            } else {
                "exact".into()
            },
            c.zero_counts,
            c.rate_hz,
            c.servo_deg,
            c.mount_taken_deg
                .map_or("the IMU's".into(), |m| format!("off by {m:?} deg")),
            match (c.alignment, c.misaligned) {
                (true, true) => "yes, and the misalignments",
                (true, false) => "yes",
                _ => "no",
            },
            if c.noisy && c.misaligned {
                "set D, misaligned 60–200 µrad"
            } else if c.noisy {
                "set D"
            } else {
                "none"
            },
            worst.0,
            worst.1,
            worst.2.map_or("–".into(), |s| format!("{s:.1}")),
            worst_ratio.map_or("–".into(), |r| format!("{r:.2}")),
        ));
        if !c.noisy
            && c.rate_hz == 500.0
            && c.lsb_deg > 0.0
            && c.zero_counts == [0.0; 3]
            && c.servo_deg == 0.0
        {
            points.push((c.lsb_deg, worst.0.abs()));
            if let Some(s) = worst.2 {
                shares.push((c.lsb_deg, s));
            }
        }
    }
    o.tables.push(table);
    if points.len() >= 2 {
        let mut chart = Chart::new(
            "Bench log: worst delay error against the encoder count (500 Hz, no IMU noise)",
            "encoder count (deg)",
            "worst delay error (ns)",
        )
        .log_log()
        .curve(Curve::new("worst |error|", points, Style::Points));
        if shares.len() >= 2 {
            chart = chart.curve(Curve::new("its encoder share, 1σ", shares, Style::Dashed));
        }
        fig(
            ctx,
            &mut o,
            "bench_log_quantisation",
            "The worst delay error of the model fit against the encoder count",
            &chart,
        )?;
    } else {
        let f = &results[0];
        let pts: Vec<(f64, f64)> = f
            .iter()
            .enumerate()
            .map(|(i, (n, v, _, _))| {
                (
                    i as f64 + 1.0,
                    (v - truth(n).unwrap_or(0.0)).abs().max(1e-6),
                )
            })
            .collect();
        fig(
            ctx,
            &mut o,
            "bench_log_quantisation",
            "The delay errors through exact encoder logs",
            &Chart::new(
                "Bench log, exact encoders: delay errors",
                "delay (1..6)",
                "|error| (ns)",
            )
            .curve(Curve::new("|error|", pts, Style::Points)),
        )?;
    }
    let ratio = |name: &str| -> Option<f64> {
        let k = cases.iter().position(|c| c.name == name)?;
        let mut worst: Option<f64> = None;
        for (n, v, _, total) in &results[k] {
            let t = (*total)?;
            let r = (v - truth(n).ok()?).abs() / t;
            worst = Some(worst.map_or(r, |w: f64| w.max(r)));
        }
        worst
    };
    let calibration = match (
        ratio("lsb_1e-4"),
        ratio("lsb_1e-4_zero_a"),
        ratio("lsb_1e-4_zero_b"),
    ) {
        (Some(aligned), Some(a), Some(b)) => format!(
            " How well the re-quantised truths describe the rounding depends on where the \
             counts fall. With the encoders' zero off the plan's angles (rows zero_a and \
             zero_b), the worst delay lies {:.2} of its total 1σ from the truth. With every \
             count on the plan's angles (row lsb_1e-4), the worst lies {aligned:.2} of its \
             total 1σ away{}.",
            a.max(b),
            if aligned > 3.0 {
                ": there the share underestimates the error. The emulated table follows its \
                 plan exactly, and 60 deg/s² ramps and 60 deg/s rolls sampled at 500 Hz put \
                 the counts in patterns that repeat every 5 samples, which the spline follows \
                 coherently; the re-quantised truths, rebuilt from the spline, do not repeat \
                 them. A real table's servo error breaks the patterns (rows real_table...)"
            } else {
                ""
            }
        ),
        _ => String::new(),
    };
    o.text = format!(
        "The three-roll plan with set E's delays is exported by `nav-log export` as the CSV logs of \
         docs/bench-logs.md: the IMU's samples, and the encoder angles at the rate given, rounded to \
         the count given, with the encoders' zero the given fraction of a count off the plan's \
         angles. `nav-log run` navigates it back. The truth is rebuilt from the encoders \
         (docs/physics.md#encoder-truth: a cubic spline with 20 ms knots of their residual from the \
         plan), and the model fit estimates the six delays and six biases. \"Its encoder share\" is \
         the standard deviation of the worst delay over {boot} fits against re-quantised truths (a \
         random sub-count shift of each axis's zero). \"Total 1σ\" adds it in quadrature to the \
         fit's own 1σ. Without noise the fit's own 1σ is a floor, so the total is the encoder share \
         alone. A share estimated from {boot} fits is itself uncertain by about ±25 %.{calibration} \
         The rows real_table are a real table's conditions: it follows the plan off by a servo error \
         of 1e-3 deg RMS (`export --servo-error-deg`), which the IMU and the encoders both see; the \
         encoders' zeros lie off the plan's; and the scenario's mount is off the IMU's by \
         {REAL_TABLE_MOUNT_OFF_DEG:?} deg (zyx, 7 arcsec at most). With the alignment fitted \
         (docs/physics.md#alignment) the delays come back within the total 1σ; without it, the \
         mount's offset alone moves them by microseconds. The row real_table_misaligned_imu adds \
         a coarsely calibrated IMU, every misalignment term 60–200 µrad (the accelerometers' upper \
         ones too), fitted with the alignment (docs/physics.md#misalignment)."
    );
    Ok(o)
}

// ------------------------------------------------------------ 9. the designed plan

/// The three-roll plan with set E's delays and set D's noise (seed `seed`), as the
/// model fit runs it.
fn set_d_three_roll(title: &str, seed: u64, fit: bool) -> Scenario {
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
fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (mean, sd)
}

/// The distance of the mean of `values` from `truth` in standard errors of that mean,
/// formatted for a table; "–" where fewer than two values leave no spread.
fn z_of(values: &[f64], truth: f64) -> String {
    if values.len() < 2 {
        return "–".into();
    }
    let (mean, sd) = mean_sd(values);
    format!(
        "{:+.2}",
        (mean - truth) / (sd / (values.len() as f64).sqrt())
    )
}

async fn designed_plan(ctx: &Ctx) -> Result<Outcome> {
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
