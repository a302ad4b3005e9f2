//! `mem-bench`: each process's peak resident memory for the 1 h, 2 kHz bench scenario
//! and for the same motion repeated to 10 h, through the whole loop in fast mode
//! (target and figures in docs/benchmarks.md#memory): memory must not grow with the
//! length of a run. The processes print their peak RSS at exit when
//! `SINSBENCH_PEAK_RSS` is set (`sinsbench_bus::run::PEAK_RSS_ENV`).
use anyhow::{Context, Result, bail};
use clap::Parser;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(about = "Peak RSS of each process: a 1 h run beside the same run 10 times longer")]
struct Cli {
    /// The scenario (its segments are repeated for the long run).
    #[arg(default_value = "scenarios/bench_1h_2khz.toml")]
    scenario: PathBuf,
    /// How many times longer the long run is.
    #[arg(long, default_value_t = 10)]
    times: u32,
}

/// The scenario with its plan's segments repeated `times` times.
fn repeated(text: &str, times: u32) -> Result<String> {
    let start = text
        .find("[[plan.segment]]")
        .context("the scenario has no [[plan.segment]]")?;
    let end = start
        + text[start..]
            .find("\n[imu]")
            .context("no [imu] after the plan")?;
    let plan = &text[start..end];
    let mut out = text[..start].to_string();
    for _ in 0..times {
        out.push_str(plan);
        out.push('\n');
    }
    out.push_str(&text[end..]);
    Ok(out)
}

/// Runs the loop on `scenario`; returns the samples and each process's peak RSS (KiB).
fn run(dir: &Path, scenario: &Path, report_dir: &Path) -> Result<(u64, BTreeMap<String, u64>)> {
    let out = std::process::Command::new(dir.join("sinsbench"))
        // Built above: no nested `cargo build` inside the measured run.
        .env_remove("CARGO")
        .arg(scenario)
        .arg("--report-dir")
        .arg(report_dir)
        .env(sinsbench_bus::run::PEAK_RSS_ENV, "1")
        .stdout(std::process::Stdio::null())
        .output()
        .context("cannot start sinsbench")?;
    let mut rss = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stderr).lines() {
        if let Some((program, rest)) = line.split_once(": peak RSS ")
            && let Some(kib) = rest.strip_suffix(" KiB").and_then(|k| k.parse().ok())
        {
            rss.insert(program.to_string(), kib);
        }
    }
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(report_dir.join("report.json")).context("no report")?,
    )?;
    if !out.status.success() || report["status"]["ok"] != true {
        bail!(
            "the run on {} failed: {}",
            scenario.display(),
            report["status"]
        );
    }
    Ok((report["imu"]["samples"].as_u64().unwrap_or(0), rss))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let dir = std::env::current_exe()?
        .parent()
        .context("exe dir")?
        .to_path_buf();
    sinsbench::ensure_binaries(&dir, &["sinsbench"])?;
    let tmp = std::env::temp_dir().join(format!("mem-bench-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let text = std::fs::read_to_string(&cli.scenario)?;
    let long = tmp.join("long.toml");
    std::fs::write(&long, repeated(&text, cli.times)?)?;
    let (n1, short_rss) = run(&dir, &cli.scenario, &tmp.join("short"))?;
    let (n2, long_rss) = run(&dir, &long, &tmp.join("long"))?;
    println!("samples: {n1} (short) and {n2} (x{})", cli.times);
    println!("process       short KiB    long KiB   growth KiB");
    let mut worst: i64 = 0;
    for (p, a) in &short_rss {
        let b = long_rss.get(p).copied().unwrap_or(0);
        let growth = b as i64 - *a as i64;
        worst = worst.max(growth);
        println!("{p:<12} {a:>10} {b:>11} {growth:>12}");
    }
    println!(
        "largest growth: {worst} KiB ({} the 2 MiB target)",
        if worst <= 2048 { "within" } else { "above" }
    );
    let _ = std::fs::remove_dir_all(&tmp);
    if short_rss.len() < 3 {
        bail!("expected the peak RSS of three processes, got {short_rss:?}");
    }
    Ok(())
}
