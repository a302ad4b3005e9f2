//! The `bench_log` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

/// One bench-log case: the encoders' count and rate, the IMU's noise, and how many
/// re-quantised truths estimate the encoders' share of the uncertainty.
pub(crate) struct LogCase {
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
pub(crate) const MISALIGNED_IMU: [&str; 2] = [
    "misalignment_urad = [[0, 120, -80], [150, 0, 60], [-90, 110, 0]]\n",
    "misalignment_urad = [[0, -140, 95], [200, 0, -75], [-60, 130, 0]]\n",
];

/// How far the mount a real-table case navigates with is off the IMU's (zyx, deg).
pub(crate) const REAL_TABLE_MOUNT_OFF_DEG: [f64; 3] = [2e-3, -1e-3, 5e-4];

/// What `nav-log run` gave for a case: per delay (name, fitted, fit 1σ, total 1σ).
pub(crate) type LogFit = Vec<(String, f64, f64, Option<f64>)>;

/// A case's fit and whether it passed the consistency gate (docs/physics.md#model-fit),
/// with the gate's figures.
pub(crate) struct LogOutcome {
    pub(crate) fit: LogFit,
    pub(crate) consistent: bool,
    pub(crate) consistency: String,
}

/// Exports the case's emulated run as CSV logs and runs `nav-log run` on them.
pub(crate) fn bench_log_case(
    bin: &std::path::Path,
    dir: &std::path::Path,
    sc: &Scenario,
    c: &LogCase,
) -> Result<LogOutcome> {
    std::fs::create_dir_all(dir)?;
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, sc.toml())?;
    let nav_log = bin.join("nav-log");
    let run = |args: Vec<String>| -> Result<()> {
        let out = std::process::Command::new(&nav_log)
            .args(&args)
            .output()
            .with_context(|| format!("cannot run {}", nav_log.display()))?;
        // Exit 1 is a completed run whose verdict is not ok: read below.
        anyhow::ensure!(
            out.status.success() || out.status.code() == Some(1),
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
    let fit = r
        .predicted
        .model_fit
        .as_ref()
        .context("no model fit in the report")?;
    // The encoders' rounding is not in the fit's noise model: a record whose truth it
    // spoils beyond the weights is reported inconsistent, which the table shows. Any
    // other reason not to be ok is a failure of the case.
    anyhow::ensure!(
        r.status.ok || (fit.error.is_none() && !fit.consistent),
        "case {}: {}",
        c.name,
        r.status.reason
    );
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
    Ok(LogOutcome {
        fit: v,
        consistent: fit.consistent,
        consistency: fit.consistency.clone(),
    })
}

pub(crate) async fn bench_log(ctx: &Ctx) -> Result<Outcome> {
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
    let mut results: Vec<Option<LogOutcome>> = (0..cases.len()).map(|_| None).collect();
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
    let outcomes: Vec<LogOutcome> = results
        .into_iter()
        .map(|r| r.expect("every case ran"))
        .collect();
    let results: Vec<&LogFit> = outcomes.iter().map(|o| &o.fit).collect();
    let mut o = Outcome {
        id: "bench_log",
        title: "8. Bench logs: the truth from the table's encoders".into(),
        runs: cases.len(),
        ..Default::default()
    };
    let truth = |name: &str| fit_truth(name, &da, &dg, false);
    let mut table = String::from(
        "| case | encoder count (deg) | zero (counts off the plan) | encoder rate (Hz) | servo error (deg RMS) | mount taken | alignment fitted | IMU noise | worst delay error (ns) | of | its encoder share 1σ (ns) | worst error / total 1σ | fit consistent |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut points = Vec::new();
    let mut shares = Vec::new();
    let mut gate_notes = String::new();
    for ((c, fit), out) in cases.iter().zip(results.iter().copied()).zip(&outcomes) {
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
        if c.name == "exact" {
            o.checks.push(Check::absolute(
                format!("{}: the fit is consistent (1 = yes)", c.name),
                if out.consistent { 1.0 } else { 0.0 },
                1.0,
                0.0,
                format!(
                    "docs/physics.md#model-fit, the consistency gate: without rounding the rebuilt truth is \
                     the plan's, and the fit's residual stays below its floors ({})",
                    out.consistency
                ),
            ));
        }
        // With rounded encoders the gate reports what the weights miss: the rounding
        // is not in the IMU's noise model (docs/physics.md#encoder-truth).
        if !out.consistent {
            gate_notes.push_str(&format!(
                "\n\nCase {}: the fit is not consistent: {}.",
                c.name, out.consistency
            ));
        }
        table.push_str(&format!(
            "| {} | {} | {:?} | {} | {} | {} | {} | {} | {:+.1} | {} | {} | {} | {} |\n",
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
            if out.consistent { "yes" } else { "no" },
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
        for (n, v, _, total) in results[k].iter() {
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
    o.text.push_str(
        "\n\nThe consistency gate (docs/physics.md#model-fit) judges each fit against the IMU's white \
         noise and the floors; the encoders' rounding is in neither, so a case whose rounding shows \
         beyond them is reported not consistent (and its run not ok), as the table's last column says.",
    );
    o.text.push_str(&gate_notes);
    Ok(o)
}
