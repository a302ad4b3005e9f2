//! The `rocking` experiment of docs/experiments.md: its runs, figures and checks.

use super::*;

// --------------------------------------------------------------------- 5. rocking

pub(crate) fn rocking_scenario(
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
pub(crate) fn j1_drift_deg_h(amp_rad: f64, f_hz: f64, dtau_s: f64) -> (f64, f64) {
    let w = TAU * f_hz;
    let to = |nu: f64| heading_drift_from_nu_up(nu).to_degrees() * 3600.0;
    (
        to(rocking_mean_nu_up(amp_rad, w, PI / 4.0, dtau_s)),
        to(rocking_mean_nu_up_small(amp_rad, w, PI / 4.0, dtau_s)),
    )
}

/// The amplitude whose J1-law drift is `drift` (deg/h, magnitude), by bisection on
/// the monotonic branch below the first maximum of x J1(x) (x < 2.4 rad).
pub(crate) fn j1_amplitude(drift: f64, f_hz: f64, dtau_s: f64) -> f64 {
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
pub(crate) fn heading_drift_deg_h(r: &RunOutput, f_hz: f64) -> Result<f64> {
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

pub(crate) async fn rocking(ctx: &Ctx) -> Result<Outcome> {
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
