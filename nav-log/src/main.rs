//! `nav-log`: bench logs in and out (docs/bench-logs.md).
//!
//! ```text
//! nav-log run SCENARIO --imu imu.csv [--encoders encoders.csv] [--report-dir D]
//! nav-log export SCENARIO --out DIR [--encoder-rate-hz 500] [--encoder-lsb-deg 1e-4]
//! ```
//!
//! `run` navigates a recorded IMU log against the truth rebuilt from the table's
//! encoder log (or, without one, the scenario's plan as commanded), fits the delays and
//! instrument errors when the scenario has `[nav.estimate]`, and writes the report.
//! The scenario gives the site, the table, the plan the table ran and the IMU's rate,
//! form and noise grade; its delays and instrument errors are not used (they are what
//! the log is to tell). `export` writes an emulated run of the scenario in the same
//! formats, with the encoders sampled and quantised like a real table's.
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use rand::{Rng, SeedableRng};
use sinsbench_imu::{Imu, ImuParams, ImuSample, OutputForm};
use sinsbench_motion::Plan;
use sinsbench_nav::NavOptions;
use sinsbench_nav::bench_log::{self, EncoderLog, ImuLogReader};
use sinsbench_nav::report::{Identity, Report, SeriesPoint, StreamStats};
use sinsbench_nav::session::NavSession;
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// Largest log file read (bytes).
const MAX_LOG_BYTES: u64 = 64 << 30;
/// Largest encoder log read into memory (bytes).
const MAX_ENCODER_LOG_BYTES: u64 = 4 << 30;

#[derive(Parser)]
#[command(
    version,
    about = "Bench logs: navigate a recorded IMU log against the truth from the table's \
             encoders, or export an emulated run as such logs"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Navigate a bench log and fit its delays (report.json, series.csv).
    Run {
        /// Scenario: site, table, the plan the table ran, `[imu]` rate/form/noise, `[nav]`.
        scenario: PathBuf,
        /// The IMU log (CSV, docs/bench-logs.md).
        #[arg(
            long,
            required_unless_present = "imu_mcap",
            conflicts_with = "imu_mcap"
        )]
        imu: Option<PathBuf>,
        /// The IMU log as an MCAP recording (its imu/batch messages; `sinsbench-record`,
        /// or `nav-log export --mcap`).
        #[arg(long)]
        imu_mcap: Option<PathBuf>,
        /// The table's encoder log (CSV); without it the truth is the plan as commanded.
        #[arg(long)]
        encoders: Option<PathBuf>,
        /// Knot spacing of the encoder spline (ms), 0.1 to 10000.
        #[arg(long, default_value_t = 20.0)]
        knot_ms: f64,
        /// Table clock minus IMU clock (s), within ±1e6.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        table_clock_offset_s: f64,
        /// The encoders' count (deg), 0 to 1: with it, the uncertainty the
        /// quantisation adds to each estimate is found by fits against re-quantised
        /// truths (0: not estimated).
        #[arg(long, default_value_t = 0.0)]
        encoder_lsb_deg: f64,
        /// How many re-quantised truths (each one more pass over the log), at most 1000.
        #[arg(long, default_value_t = 8)]
        truth_runs: u32,
        /// Directory for report.json and series.csv.
        #[arg(long, default_value = "reports")]
        report_dir: PathBuf,
    },
    /// Propose a plan: the scenario's plan as a skeleton (or, with --from-table, one
    /// invented for its table), tuned (turns, rates, holds, repeats) within a time
    /// budget and the table's limits for the smallest delay uncertainty the model fit
    /// would give with the scenario's IMU grade.
    Design {
        scenario: PathBuf,
        /// Ignore the scenario's plan: invent the skeleton from the table alone (rolls
        /// about each axis from orientations of the others, chosen greedily).
        #[arg(long)]
        from_table: bool,
        /// The time the plan may take (s), 1 to 86400.
        #[arg(long)]
        budget_s: f64,
        /// Write the proposed scenario (the input with the plan replaced) here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// How many of the best variants to list.
        #[arg(long, default_value_t = 5)]
        show: usize,
    },
    /// Emulate the scenario and write its IMU log and encoder log.
    Export {
        scenario: PathBuf,
        /// Directory for imu.csv and encoders.csv.
        #[arg(long)]
        out: PathBuf,
        /// Encoder sample rate (Hz), 1 to 100000.
        #[arg(long, default_value_t = 500.0)]
        encoder_rate_hz: f64,
        /// Encoder count (deg): angles are rounded to it; 0 to 1 (0: no rounding).
        #[arg(long, default_value_t = 1e-4)]
        encoder_lsb_deg: f64,
        /// IMU clock reading at plan time 0 (s), within ±1e6: where the logs' time
        /// stamps start.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        clock_origin_s: f64,
        /// Where the encoders' zero sits, in counts off the plan's angles, per axis
        /// (comma-separated, each within ±0.5; default 0: counts fall on the plan's
        /// angles).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        encoder_zero_counts: Vec<f64>,
        /// Also write imu.mcap: the IMU samples as a recording's imu/batch messages
        /// (batches of 100 samples, time stamps in plan time).
        #[arg(long)]
        mcap: bool,
        /// The table's servo error (deg RMS per axis, 0 to 0.1): it follows the plan
        /// off by Gaussian values every 100 ms joined by a cubic spline, and both the
        /// IMU and the encoders see that motion, as on a real table.
        #[arg(long, default_value_t = 0.0)]
        servo_error_deg: f64,
        /// Seed of the servo error.
        #[arg(long, default_value_t = 1)]
        servo_seed: u64,
    },
}

/// Knot spacing of the emulated servo error (s): a band of a few hertz.
const SERVO_KNOT_S: f64 = 0.1;

/// `plan` followed with a servo error of `rms_rad` per axis: Gaussian values every
/// [`SERVO_KNOT_S`], midpoints between them interpolated, fitted by a cubic spline.
fn with_servo_error(plan: Plan, end_s: f64, rms_rad: f64, seed: u64) -> Result<Plan> {
    use rand_distr::Distribution;
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
    let n = (end_s / SERVO_KNOT_S).ceil() as usize + 1;
    let axes = plan.table.axes.len();
    let mut t_s = Vec::with_capacity(2 * n);
    for i in 0..2 * n - 1 {
        t_s.push(i as f64 * 0.5 * SERVO_KNOT_S);
    }
    let mut residual = Vec::with_capacity(axes);
    for _ in 0..axes {
        let v: Vec<f64> = (0..n)
            .map(|_| {
                let z: f64 = rand_distr::StandardNormal.sample(&mut rng);
                rms_rad * z
            })
            .collect();
        let mut r = Vec::with_capacity(t_s.len());
        for i in 0..n {
            r.push(v[i]);
            if i + 1 < n {
                r.push(0.5 * (v[i] + v[i + 1]));
            }
        }
        residual.push(r);
    }
    let track = sinsbench_motion::track::Track::fit(&t_s, &residual, SERVO_KNOT_S)
        .map_err(|e| anyhow::anyhow!("the servo error: {e}"))?;
    Ok(plan.with_track(Arc::new(track))?)
}

fn check(name: &str, v: f64, lo: f64, hi: f64) -> Result<f64> {
    if !(v.is_finite() && (lo..=hi).contains(&v)) {
        bail!("--{name} = {v}: must lie in [{lo}, {hi}]");
    }
    Ok(v)
}

fn open_bounded(path: &Path, max: u64) -> Result<std::fs::File> {
    let f = std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let len = f.metadata()?.len();
    if len > max {
        bail!("{}: {len} bytes, at most {max}", path.display());
    }
    Ok(f)
}

/// The IMU log, read line by line: the data lines (comments skipped), each bounded.
struct ImuLines {
    path: PathBuf,
    lines: std::io::Lines<std::io::BufReader<std::fs::File>>,
    line_no: u64,
}

impl ImuLines {
    fn open(path: &Path) -> Result<Self> {
        let file = open_bounded(path, MAX_LOG_BYTES)?;
        Ok(Self {
            path: path.to_path_buf(),
            lines: std::io::BufReader::new(file).lines(),
            line_no: 0,
        })
    }

    fn next_data(&mut self) -> Result<Option<String>> {
        for l in self.lines.by_ref() {
            self.line_no += 1;
            let l = l.with_context(|| format!("{} line {}", self.path.display(), self.line_no))?;
            if l.len() > bench_log::MAX_LINE_BYTES {
                bail!(
                    "{} line {}: longer than {} bytes",
                    self.path.display(),
                    self.line_no,
                    bench_log::MAX_LINE_BYTES
                );
            }
            if bench_log::is_data(&l) {
                return Ok(Some(l));
            }
        }
        Ok(None)
    }

    /// The reader (from the header) and the first sample.
    fn start(&mut self, imu: &ImuParams) -> Result<(ImuLogReader, ImuSample)> {
        let header = self
            .next_data()?
            .context("the IMU log has no header line")?;
        let mut reader = ImuLogReader::new(&header, imu)?;
        let first_line = self.next_data()?.context("the IMU log has no sample")?;
        let first = reader.sample(self.line_no, &first_line)?;
        Ok((reader, first))
    }
}

/// What one pass over the IMU log gave.
struct Pass {
    report: Report,
    series: Vec<SeriesPoint>,
    past_end: u64,
    jitter_s: f64,
}

/// Where the IMU samples come from.
#[derive(Clone)]
enum ImuInput<'a> {
    /// The CSV log (docs/bench-logs.md).
    Csv(&'a Path),
    /// The `imu/batch` payloads of an MCAP recording, in the recording's order.
    Mcap(Arc<Vec<Vec<u8>>>),
}

/// The `imu/batch` payloads of a recording (ours, or any MCAP with the same layout),
/// in log-time order.
fn mcap_batches(path: &Path) -> Result<Vec<Vec<u8>>> {
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut open_bounded(path, MAX_ENCODER_LOG_BYTES)?, &mut bytes)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let rec = sinsbench_recording::read_recording(&bytes)
        .with_context(|| format!("{} is not a readable recording", path.display()))?;
    let batches: Vec<Vec<u8>> = rec
        .payloads(sinsbench_recording::IMU_BATCH)
        .map(<[u8]>::to_vec)
        .collect();
    if batches.is_empty() {
        bail!("{}: no imu/batch messages", path.display());
    }
    Ok(batches)
}

/// Navigates the whole IMU log against `plan`'s truth: the report (not concluded)
/// and its series, the samples past the plan's end, the largest clock jitter.
fn navigate(
    input: &ImuInput,
    plan: Arc<Plan>,
    imu: &ImuParams,
    opts: NavOptions,
    tail_s: f64,
    id: &Identity,
) -> Result<Pass> {
    let last = imu.clock().last_index_at(plan.duration_s() + tail_s);
    let mut session = NavSession::new(plan, imu.clone(), opts);
    let mut past_end = 0u64;
    let mut feed = |s: &ImuSample, session: &mut NavSession| {
        if s.index > last {
            past_end += 1;
        } else {
            session.push(s);
        }
    };
    let mut jitter_s = 0.0;
    match input {
        ImuInput::Csv(path) => {
            let mut lines = ImuLines::open(path)?;
            let (mut reader, first) = lines.start(imu)?;
            let mut sample = Some(first);
            while let Some(s) = sample {
                feed(&s, &mut session);
                sample = match lines.next_data()? {
                    Some(l) => Some(reader.sample(lines.line_no, &l)?),
                    None => None,
                };
            }
            jitter_s = reader.max_jitter_s;
        }
        ImuInput::Mcap(batches) => {
            for (i, payload) in batches.iter().enumerate() {
                let m: sinsbench_proto::v1::ImuBatch =
                    sinsbench_proto::wire::decode("ImuBatch", payload)
                        .with_context(|| format!("imu/batch message {}", i + 1))?;
                let b = sinsbench_imu::wire::ImuBatch::try_from(&m)
                    .with_context(|| format!("imu/batch message {}", i + 1))?;
                let form_ok = match imu.form {
                    OutputForm::Rates => b.header.form == OutputForm::Rates,
                    _ => b.header.form != OutputForm::Rates,
                };
                if b.header.rate_hz != imu.rate_hz || !form_ok {
                    bail!(
                        "imu/batch message {}: {} Hz {:?}, but the scenario's IMU is {} Hz {:?}",
                        i + 1,
                        b.header.rate_hz,
                        b.header.form,
                        imu.rate_hz,
                        imu.form
                    );
                }
                for s in &b.samples {
                    feed(s, &mut session);
                }
            }
        }
    }
    session.count_missing_through(last);
    Ok(Pass {
        report: session.report(id),
        series: session.take_series(),
        past_end,
        jitter_s,
    })
}

/// The fitted parameters' values of a report's model fit, in order.
fn fitted(r: &Report) -> Vec<Option<f64>> {
    r.predicted
        .model_fit
        .as_ref()
        .map(|f| f.parameters.iter().map(|p| p.value).collect())
        .unwrap_or_default()
}

/// What `nav-log run` was asked.
struct RunArgs<'a> {
    scenario: &'a Path,
    imu: Option<&'a Path>,
    imu_mcap: Option<&'a Path>,
    encoders: Option<&'a Path>,
    knot_ms: f64,
    offset_s: f64,
    lsb_deg: f64,
    truth_runs: u32,
    report_dir: &'a Path,
}

fn run(a: RunArgs) -> Result<bool> {
    let knot_s = check("knot-ms", a.knot_ms, 0.1, 10_000.0)? * 1e-3;
    let offset_s = check("table-clock-offset-s", a.offset_s, -1e6, 1e6)?;
    let lsb_deg = check("encoder-lsb-deg", a.lsb_deg, 0.0, 1.0)?;
    if a.truth_runs > 1000 {
        bail!("--truth-runs = {}: at most 1000", a.truth_runs);
    }
    let sc = sinsbench_scenario::Scenario::load(a.scenario)?;
    let opts = sc.nav_options()?;
    let imu = sc.imu_params()?;
    let plan = sc.plan()?;
    let (input, origin_s) = match (a.imu, a.imu_mcap) {
        (Some(path), None) => {
            let (reader, _) = ImuLines::open(path)?.start(&imu)?;
            if !reader.ignored_columns.is_empty() {
                eprintln!(
                    "nav-log: IMU log columns not used: {}",
                    reader.ignored_columns.join(", ")
                );
            }
            (
                ImuInput::Csv(path),
                reader.origin_s().expect("a sample was read"),
            )
        }
        // A recording's samples carry their index: its time stamps are plan times.
        (None, Some(path)) => (ImuInput::Mcap(Arc::new(mcap_batches(path)?)), 0.0),
        _ => bail!("give the IMU log as exactly one of --imu (CSV) and --imu-mcap"),
    };
    let id = Identity {
        scenario: sc.path.clone(),
        run_id: "bench-log".into(),
        algorithm: "sinsbench".into(),
    };
    let (plan, encoder) = match a.encoders {
        Some(path) => {
            let mut text = String::new();
            std::io::Read::read_to_string(
                &mut open_bounded(path, MAX_ENCODER_LOG_BYTES)?,
                &mut text,
            )
            .with_context(|| format!("cannot read {}", path.display()))?;
            let log = EncoderLog::parse(
                text.lines().enumerate().map(|(i, l)| (i as u64 + 1, l)),
                plan.table.axes.len(),
            )?;
            drop(text);
            if opts.estimate.as_ref().is_some_and(|e| !e.alignment) {
                eprintln!(
                    "nav-log: warning: the fit takes the IMU's mount and the encoders' zeros \
                     as exact; on a real table set [nav.estimate] alignment = true \
                     (docs/physics.md#alignment)"
                );
            }
            let (track, mut info) = log.track(&plan, origin_s, offset_s, knot_s)?;
            info.lsb_deg = lsb_deg;
            eprintln!(
                "nav-log: encoder truth from {} samples at {:.1} Hz over plan time {:.3} to \
                 {:.3} s; spline knots every {:.2} ms; encoder rms about the spline {:?} deg; \
                 largest residual from the plan {:?} deg",
                info.samples,
                info.rate_hz,
                info.span_s.0,
                info.span_s.1,
                info.knot_s * 1e3,
                info.fit_rms_deg,
                info.max_residual_from_plan_deg
            );
            let truth = plan.clone().with_track(Arc::new(track))?;
            (truth, Some((log, info, plan)))
        }
        None => (plan, None),
    };
    let plan = Arc::new(plan);
    let tail_s = sc.tail_s();
    let mut pass = navigate(&input, plan.clone(), &imu, opts.clone(), tail_s, &id)?;
    if pass.past_end > 0 {
        eprintln!(
            "nav-log: {} IMU samples after the plan's end and tail ({:.3} s) were not navigated",
            pass.past_end,
            plan.duration_s() + tail_s
        );
    }
    eprintln!(
        "nav-log: IMU time stamps within {:.3e} s of the sample clock; plan time 0 at {origin_s} s",
        pass.jitter_s
    );
    if let Some((log, mut info, commanded)) = encoder {
        // The uncertainty the encoders add: fits against re-quantised truths.
        let runs = if lsb_deg > 0.0 && pass.report.predicted.model_fit.is_some() {
            a.truth_runs
        } else {
            0
        };
        let n_par = fitted(&pass.report).len();
        let mut samples: Vec<Vec<f64>> = vec![Vec::new(); n_par];
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0x5eed_1095);
        let lsb_rad = lsb_deg.to_radians();
        for k in 0..runs {
            let shift: Vec<f64> = (0..log.angle_rad.len())
                .map(|_| (rng.random::<f64>() - 0.5) * lsb_rad)
                .collect();
            let requantised = log.requantised(&plan, origin_s, offset_s, lsb_rad, &shift);
            let (track, _) = requantised.track(&commanded, origin_s, offset_s, knot_s)?;
            let truth = Arc::new(commanded.clone().with_track(Arc::new(track))?);
            let r = navigate(&input, truth, &imu, opts.clone(), tail_s, &id)?.report;
            // A parameter the plan does not observe has no value in any fit.
            for (v, s) in fitted(&r).into_iter().zip(samples.iter_mut()) {
                s.extend(v);
            }
            eprintln!("nav-log: re-quantised truth {} of {runs} fitted", k + 1);
        }
        if runs >= 2
            && let Some(fit) = &pass.report.predicted.model_fit
        {
            info.truth_runs = runs;
            for (p, s) in fit.parameters.iter().zip(&samples) {
                let mut e = p.clone();
                e.value = None;
                e.sigma = None;
                let mut t = p.clone();
                if s.len() >= 2 && p.value.is_some() {
                    let n = s.len() as f64;
                    let mean = s.iter().sum::<f64>() / n;
                    let sd = (s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
                    e.sigma = Some(sd);

                    t.sigma = p.sigma.map(|s0| s0.hypot(sd));
                } else {
                    t.sigma = None;
                }
                info.encoder_sigma.push(e);
                info.total_sigma.push(t);
            }
        }
        pass.report.encoder_truth = Some(info);
    }
    let mut report = pass.report;
    report.conclude(StreamStats::default(), &Default::default());
    let (json, csv) =
        sinsbench_nav::report::write_report_files(a.report_dir, &report, &pass.series)
            .context("cannot write the report")?;
    let r = &report;
    eprintln!(
        "nav-log: {} samples at {} Hz ({}), lost {}, out of order {}; {}",
        r.imu.samples, r.imu.rate_hz, r.imu.form, r.imu.lost, r.imu.out_of_order, r.status.reason
    );
    if let Some(fit) = &r.predicted.model_fit {
        eprintln!(
            "nav-log: model fit: rank {}, chi2/dof {:.3}{}",
            fit.rank,
            fit.chi2_per_dof,
            fit.error
                .as_ref()
                .map_or(String::new(), |e| format!(", {e}"))
        );
        let total = r.encoder_truth.as_ref().map(|e| &e.total_sigma);
        for (i, p) in fit.parameters.iter().enumerate() {
            let with_enc = total
                .and_then(|t| t.get(i))
                .and_then(|t| t.sigma)
                .map_or(String::new(), |s| format!(" (with the encoders ± {s:.3e})"));
            match (p.value, p.sigma) {
                (Some(v), Some(s)) => eprintln!(
                    "nav-log:   {} = {v:+.6e} ± {s:.3e}{with_enc} {}{}",
                    p.name,
                    p.unit,
                    if p.observable { "" } else { " (not observed)" }
                ),
                _ => eprintln!("nav-log:   {}: not fitted", p.name),
            }
        }
    }
    eprintln!("nav-log: wrote {} and {}", json.display(), csv.display());
    Ok(r.status.ok)
}

/// What `nav-log export` is asked for.
struct ExportArgs<'a> {
    scenario: &'a Path,
    out: &'a Path,
    rate_hz: f64,
    lsb_deg: f64,
    zero_counts: &'a [f64],
    origin_s: f64,
    mcap: bool,
    servo_deg: f64,
    servo_seed: u64,
}

fn export(a: ExportArgs<'_>) -> Result<bool> {
    let ExportArgs {
        scenario,
        out,
        rate_hz,
        lsb_deg,
        zero_counts,
        origin_s,
        mcap,
        servo_deg,
        servo_seed,
    } = a;
    let rate_hz = check("encoder-rate-hz", rate_hz, 1.0, 100_000.0)?;
    let lsb_deg = check("encoder-lsb-deg", lsb_deg, 0.0, 1.0)?;
    let origin_s = check("clock-origin-s", origin_s, -1e6, 1e6)?;
    for z in zero_counts {
        check("encoder-zero-counts", *z, -0.5, 0.5)?;
    }
    let sc = sinsbench_scenario::Scenario::load(scenario)?;
    if zero_counts.len() > sc.bench.table.axis.len() {
        bail!(
            "--encoder-zero-counts gives {} values, the table has {} axes",
            zero_counts.len(),
            sc.bench.table.axis.len()
        );
    }
    let servo_deg = check("servo-error-deg", servo_deg, 0.0, 0.1)?;
    let imu = sc.imu_params()?;
    let plan = sc.plan()?;
    let end_s = plan.duration_s() + sc.tail_s();
    let plan = Arc::new(if servo_deg > 0.0 {
        with_servo_error(plan, end_s, servo_deg.to_radians(), servo_seed)?
    } else {
        plan
    });
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut emulator = Imu::new(plan.clone(), imu.clone());
    let last = emulator.last_index_at(end_s);
    let imu_path = out.join("imu.csv");
    let mut w = BufWriter::new(
        std::fs::File::create(&imu_path)
            .with_context(|| format!("cannot create {}", imu_path.display()))?,
    );
    let about = format!(
        "sinsbench IMU log: {} Hz, emulated from {}",
        imu.rate_hz, sc.path
    );
    bench_log::write_imu_log(&mut w, &mut emulator, last, imu.form, origin_s, &about)
        .with_context(|| format!("cannot write {}", imu_path.display()))?;
    w.flush()?;
    if mcap {
        write_mcap(&out.join("imu.mcap"), plan.clone(), &imu, last)?;
    }
    let enc_path = out.join("encoders.csv");
    std::fs::write(
        &enc_path,
        bench_log::encoder_csv(&plan, rate_hz, lsb_deg, zero_counts, end_s, origin_s),
    )
    .with_context(|| format!("cannot write {}", enc_path.display()))?;
    eprintln!(
        "nav-log: wrote {} ({last} samples) and {} ({rate_hz} Hz, counts of {lsb_deg} deg)",
        imu_path.display(),
        enc_path.display()
    );
    Ok(true)
}

/// The emulated IMU samples 1..=`last` as an MCAP file of `imu/batch` messages in
/// the layout of a recording (`sinsbench-record`, run `sinsbench/export`): batches of
/// 100, logged at their last sample's plan time.
fn write_mcap(path: &Path, plan: Arc<Plan>, imu: &ImuParams, last: u64) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = sinsbench_recording::Recorder::new(BufWriter::new(file), "sinsbench", "export")?;
    let mut emulator = Imu::new(plan, imu.clone());
    let (mut seq, mut left) = (0u64, last);
    while left > 0 {
        let n = left.min(100);
        let samples: Vec<ImuSample> = (0..n).map(|_| emulator.next_sample()).collect();
        left -= n;
        let header = sinsbench_imu::wire::BatchHeader {
            seq,
            first_index: samples[0].index,
            rate_hz: imu.rate_hz,
            form: imu.form,
            delays: imu.delays,
            plan_revision: 0,
        };
        let payload =
            prost::Message::encode_to_vec(&sinsbench_imu::wire::batch_to_wire(&header, &samples));
        let t = samples[samples.len() - 1].t_ns.max(0) as u64;
        w.write("sinsbench/export/imu/batch", &payload, t)?;
        seq += 1;
    }
    w.finish()?;
    Ok(())
}

fn design(
    scenario: &Path,
    from_table: bool,
    budget_s: f64,
    out: Option<&Path>,
    show: usize,
) -> Result<bool> {
    use sinsbench_scenario::design;
    let budget_s = check("budget-s", budget_s, 1.0, 86_400.0)?;
    let mut sc = sinsbench_scenario::Scenario::load(scenario)?;
    let jobs = std::thread::available_parallelism().map_or(2, |n| n.get());
    if from_table {
        eprintln!(
            "nav-log: inventing a skeleton for the table (docs/physics.md#experiment-design)"
        );
        let skeleton = design::skeleton(&sc, jobs)?;
        for s in &skeleton {
            if let sinsbench_motion::config::SegmentConfig::Roll { label: Some(l), .. } = s {
                eprintln!("  {l}");
            }
        }
        sc.bench.plan.segment = skeleton;
    }
    eprintln!("nav-log: assessing the variants of the plan within {budget_s} s");
    let assessed = design::search(&sc, budget_s, jobs)?;
    println!(
        "| turns x | rate (of limit) | holds (s) | repeats | duration (s) | delays observed | largest delay 1σ (ns) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for a in assessed.iter().take(show.max(1)) {
        let v = &a.variant;
        println!(
            "| {} | {} | {} | {} | {:.1} | {} | {:.1} |",
            v.turns_times,
            v.rate_fraction,
            v.hold_s,
            v.repeats,
            v.duration_s,
            a.observed_delays,
            a.worst_delay_sigma_s * 1e9
        );
    }
    let best = &assessed[0];
    println!("\nPredicted 1σ of the best variant (docs/physics.md#experiment-design):");
    for (name, unit, s) in &best.sigmas {
        match s {
            Some(s) => println!("  {name}: {s:.3e} {unit}"),
            None => println!("  {name}: not observed"),
        }
    }
    if let Some(out) = out {
        let text = std::fs::read_to_string(scenario)
            .with_context(|| format!("cannot read {}", scenario.display()))?;
        let header = format!(
            "# Proposed by `nav-log design{} --budget-s {budget_s}` from {}: rolls x{} turns at \
             {} of the axis limits, holds of {} s, the plan {} times; predicted largest delay \
             1σ {:.1} ns.\n",
            if from_table { " --from-table" } else { "" },
            scenario.display(),
            best.variant.turns_times,
            best.variant.rate_fraction,
            best.variant.hold_s,
            best.variant.repeats,
            best.worst_delay_sigma_s * 1e9
        );
        let proposed = header + &design::with_segments(&text, &best.variant.segments);
        // What is written must load as a scenario.
        sinsbench_scenario::Scenario::parse(&out.display().to_string(), &proposed)
            .and_then(|s| s.plan().map(|_| ()))
            .context("the proposed scenario does not load (a bug)")?;
        std::fs::write(out, proposed).with_context(|| format!("cannot write {}", out.display()))?;
        eprintln!("nav-log: wrote {}", out.display());
    }
    Ok(true)
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let result = match &cli.cmd {
        Cmd::Run {
            scenario,
            imu,
            imu_mcap,
            encoders,
            knot_ms,
            table_clock_offset_s,
            encoder_lsb_deg,
            truth_runs,
            report_dir,
        } => run(RunArgs {
            scenario,
            imu: imu.as_deref(),
            imu_mcap: imu_mcap.as_deref(),
            encoders: encoders.as_deref(),
            knot_ms: *knot_ms,
            offset_s: *table_clock_offset_s,
            lsb_deg: *encoder_lsb_deg,
            truth_runs: *truth_runs,
            report_dir,
        }),
        Cmd::Design {
            scenario,
            from_table,
            budget_s,
            out,
            show,
        } => design(scenario, *from_table, *budget_s, out.as_deref(), *show),
        Cmd::Export {
            scenario,
            out,
            encoder_rate_hz,
            encoder_lsb_deg,
            clock_origin_s,
            encoder_zero_counts,
            mcap,
            servo_error_deg,
            servo_seed,
        } => export(ExportArgs {
            scenario,
            out,
            rate_hz: *encoder_rate_hz,
            lsb_deg: *encoder_lsb_deg,
            zero_counts: encoder_zero_counts,
            origin_s: *clock_origin_s,
            mcap: *mcap,
            servo_deg: *servo_error_deg,
            servo_seed: *servo_seed,
        }),
    };
    sinsbench_bus::exit_code("nav-log", result)
}
