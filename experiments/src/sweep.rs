//! Sweeps: many scenarios run through the real services, in parallel up to a job
//! count, each run its own three processes on their own ports, key prefix and run id
//! (so runs never mix, even on a shared Zenoh network), with a progress bar; the
//! reports are collected into one table (CSV and JSON).

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Unique within the sweep; names the run's folder, key prefix and run id.
    pub name: String,
    /// Scenario TOML.
    pub toml: String,
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct RunOutput {
    pub name: String,
    pub dir: PathBuf,
    pub report: sinsbench_nav::Report,
    pub ok: bool,
    pub wall_s: f64,
}

impl RunOutput {
    /// `series.csv` of the run: column name -> values.
    pub fn series(&self) -> Result<Series> {
        Series::read(&self.dir.join("series.csv"))
    }
}

/// A CSV time series.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Series {
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut lines = text.lines();
        let columns: Vec<String> = lines
            .next()
            .with_context(|| format!("{} is empty", path.display()))?
            .split(',')
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for (i, l) in lines.enumerate() {
            let row: Result<Vec<f64>, _> = l.split(',').map(str::parse::<f64>).collect();
            let row = row.with_context(|| format!("{} line {}", path.display(), i + 2))?;
            anyhow::ensure!(
                row.len() == columns.len(),
                "{} line {}: {} values for {} columns",
                path.display(),
                i + 2,
                row.len(),
                columns.len()
            );
            rows.push(row);
        }
        Ok(Self { columns, rows })
    }

    pub fn column(&self, name: &str) -> Result<Vec<f64>> {
        let j = self
            .columns
            .iter()
            .position(|c| c == name)
            .with_context(|| format!("no column {name} in the series"))?;
        Ok(self.rows.iter().map(|r| r[j]).collect())
    }
}

/// Where and how a sweep runs.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Folder of the service binaries.
    pub bin_dir: PathBuf,
    /// Each run gets `out/<name>/` with its scenario, report and series.
    pub out: PathBuf,
    /// Runs at a time.
    pub jobs: usize,
    /// Key prefix root: run `name` uses `<prefix>/<name>` as its key prefix.
    pub prefix: String,
    /// Further Zenoh endpoints every process connects to (a shared router).
    pub connect: Vec<String>,
    pub timeout_s: f64,
    pub progress: bool,
}

impl SweepOptions {
    pub fn new(bin_dir: PathBuf, out: PathBuf) -> Self {
        Self {
            bin_dir,
            out,
            jobs: std::thread::available_parallelism().map_or(2, |n| n.get()),
            prefix: "sinsbench-sweep".into(),
            connect: Vec::new(),
            timeout_s: 1800.0,
            progress: true,
        }
    }
}

/// A Zenoh key chunk from a run name (keys may not hold `*`, `$`, `#`, `?`, spaces).
pub fn key_chunk(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Runs every spec, `jobs` at a time; returns the outputs in the specs' order. A run
/// that fails to complete is an error naming it; a run that completes with a failed
/// status is returned with `ok = false`.
pub async fn run_sweep(opts: &SweepOptions, specs: &[RunSpec]) -> Result<Vec<RunOutput>> {
    let mut names = std::collections::HashSet::new();
    for s in specs {
        anyhow::ensure!(names.insert(&s.name), "run name {} used twice", s.name);
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let bar = if opts.progress {
        ProgressBar::new(specs.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
            .expect("template"),
    );
    let sem = Arc::new(tokio::sync::Semaphore::new(opts.jobs.max(1)));
    let mut tasks = Vec::new();
    for spec in specs.iter().cloned() {
        let (sem, opts, bar) = (sem.clone(), opts.clone(), bar.clone());
        tasks.push(tokio::spawn(async move {
            let _permit = sem.acquire_owned().await.expect("never closed");
            let dir = opts.out.join(&spec.name);
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let scenario = dir.join("scenario.toml");
            std::fs::write(&scenario, &spec.toml)
                .with_context(|| format!("cannot write {}", scenario.display()))?;
            let chunk = key_chunk(&spec.name);
            let req = sinsbench::RunRequest {
                scenario,
                report_dir: dir.clone(),
                prefix: format!("{}/{chunk}", opts.prefix),
                run_id: format!("{chunk}-{}", std::process::id()),
                connect: opts.connect.clone(),
                timeout_s: opts.timeout_s,
            };
            let log = dir.join("services.log");
            let _ = std::fs::remove_file(&log);
            let r = sinsbench::run_scenario(&opts.bin_dir, &req, Some(&log), |_| {})
                .await
                .with_context(|| format!("run {}", spec.name))?;
            bar.inc(1);
            bar.set_message(spec.name.clone());
            Ok::<_, anyhow::Error>(RunOutput {
                name: spec.name,
                dir,
                ok: r.ok,
                wall_s: r.wall_s,
                report: r.report,
            })
        }));
    }
    let mut out = Vec::new();
    for t in tasks {
        out.push(t.await.context("a run task panicked")??);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// The one-row summary of a report (the sweep table's columns).
pub const TABLE_COLUMNS: [&str; 13] = [
    "name",
    "ok",
    "reason",
    "samples",
    "lost",
    "t_s",
    "vel_err_e_mps",
    "vel_err_n_mps",
    "att_err_u_rad",
    "heading_drift_deg_h",
    "est_tau1_ns",
    "est_tau2_ns",
    "est_tau3_ns",
];

fn cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => format!("\"{}\"", s.replace('"', "'")),
        other => other.to_string(),
    }
}

/// One run's line of the sweep table ([`TABLE_COLUMNS`]).
pub fn table_row(r: &RunOutput) -> String {
    let p = &r.report;
    let f = &p.final_errors;
    let est = p
        .predicted
        .estimated_delays
        .as_ref()
        .map(|e| e.accel_minus_gyro_delay_ns);
    let row = [
        json!(r.name),
        json!(r.ok),
        json!(p.status.reason),
        json!(p.imu.samples),
        json!(p.imu.lost),
        json!(f.t_s),
        json!(f.vel_err_enu_mps[0]),
        json!(f.vel_err_enu_mps[1]),
        json!(f.att_err_enu_rad[2]),
        json!(p.heading_drift_deg_h),
        json!(est.map(|e| e[0])),
        json!(est.map(|e| e[1])),
        json!(est.map(|e| e[2])),
    ];
    row.iter().map(cell).collect::<Vec<_>>().join(",")
}

/// Writes `sweep.csv` and `sweep.json` (every report in full) into `out`.
pub fn write_table(out: &Path, runs: &[RunOutput]) -> Result<()> {
    let mut csv = TABLE_COLUMNS.join(",");
    csv.push('\n');
    for r in runs {
        csv.push_str(&table_row(r));
        csv.push('\n');
    }
    std::fs::write(out.join("sweep.csv"), csv)?;
    let all: Vec<Value> = runs
        .iter()
        .map(|r| json!({"name": r.name, "ok": r.ok, "wall_s": r.wall_s, "report": r.report}))
        .collect();
    std::fs::write(out.join("sweep.json"), serde_json::to_string_pretty(&all)?)?;
    Ok(())
}
