//! `sinsbench-experiments`: regenerates every figure and `docs/experiments.md` from runs
//! of the real services (`all`), runs a chosen experiment, or sweeps scenario files.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sinsbench_experiments::{exps, page, sweep};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    version,
    about = "The paper's bench experiments through the real services, and sweeps"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Runs at a time (default: the number of cores).
    #[arg(long, global = true)]
    jobs: Option<usize>,
    /// A Zenoh endpoint every process also connects to (a shared router), repeatable.
    #[arg(long = "connect", value_name = "ENDPOINT", global = true)]
    connect: Vec<String>,
    /// Key prefix root of the runs (each run adds its own name).
    #[arg(long, default_value = "sinsbench-sweep", global = true)]
    prefix: String,
}

#[derive(Subcommand)]
enum Cmd {
    /// Every experiment: figures into <docs>/figures, the page <docs>/experiments.md.
    All {
        #[arg(long, default_value = "docs")]
        docs: PathBuf,
        /// Where the runs go (scenario, report, series per run).
        #[arg(long, default_value = "reports/experiments")]
        runs: PathBuf,
        /// The reduced sizes the tests use (quick, fewer sweep points).
        #[arg(long)]
        reduced: bool,
        /// Only these experiments (default: all).
        #[arg(long = "only", value_name = "ID")]
        only: Vec<String>,
    },
    /// Runs scenario files as one sweep and writes sweep.csv and sweep.json.
    Sweep {
        scenarios: Vec<PathBuf>,
        #[arg(long, default_value = "reports/sweep")]
        out: PathBuf,
        /// Only every N-th file starting at K (`K/N`), to split a sweep across hosts.
        #[arg(long, value_name = "K/N")]
        shard: Option<String>,
    },
}

fn shard(spec: &str) -> Result<(usize, usize)> {
    let (k, n) = spec
        .split_once('/')
        .with_context(|| format!("--shard {spec}: expected K/N, e.g. 0/3"))?;
    let (k, n): (usize, usize) = (
        k.parse()
            .with_context(|| format!("--shard {spec}: K is not a number"))?,
        n.parse()
            .with_context(|| format!("--shard {spec}: N is not a number"))?,
    );
    anyhow::ensure!(n > 0 && k < n, "--shard {spec}: needs 0 <= K < N");
    Ok((k, n))
}

async fn run(cli: Cli) -> Result<bool> {
    let dir = sinsbench::bin_dir()?;
    sinsbench::ensure_binaries(&dir)?;
    let mut opts = sweep::SweepOptions::new(dir, PathBuf::new());
    if let Some(j) = cli.jobs {
        anyhow::ensure!(j >= 1, "--jobs must be at least 1");
        opts.jobs = j;
    }
    opts.connect = cli.connect;
    opts.prefix = cli.prefix;
    match cli.cmd {
        Cmd::All {
            docs,
            runs,
            reduced,
            only,
        } => {
            opts.out = runs;
            let ctx = exps::Ctx {
                sweep: opts,
                fig_dir: docs.join("figures"),
                reduced,
            };
            let ids: Vec<String> = if only.is_empty() {
                exps::ALL.iter().map(|s| s.to_string()).collect()
            } else {
                only
            };
            let mut outcomes = Vec::new();
            for id in &ids {
                eprintln!("sinsbench-experiments: {id} ...");
                let o = exps::run(&ctx, id).await?;
                for c in o.failed_checks() {
                    eprintln!(
                        "  FAILED {}: {:+.6e} vs {:+.6e} (tolerance {:.2e})",
                        c.what, c.measured, c.reference, c.tolerance
                    );
                }
                eprintln!(
                    "  {} runs, {} checks, {:.0} s",
                    o.runs,
                    o.checks.len(),
                    o.wall_s
                );
                outcomes.push(o);
            }
            let command = format!(
                "cargo run --release -p sinsbench-experiments -- all{}",
                if reduced { " --reduced" } else { "" }
            );
            let md = page::markdown(&outcomes, "figures", &command, reduced);
            std::fs::create_dir_all(&docs)?;
            let path = docs.join("experiments.md");
            std::fs::write(&path, md)
                .with_context(|| format!("cannot write {}", path.display()))?;
            println!("wrote {} and {}", path.display(), ctx.fig_dir.display());
            Ok(outcomes.iter().all(|o| o.failed_checks().is_empty()))
        }
        Cmd::Sweep {
            scenarios,
            out,
            shard: sh,
        } => {
            anyhow::ensure!(
                !scenarios.is_empty(),
                "sweep: give at least one scenario file"
            );
            let (k, n) = sh.as_deref().map(shard).transpose()?.unwrap_or((0, 1));
            let mut specs = Vec::new();
            for (i, p) in scenarios.iter().enumerate().filter(|(i, _)| i % n == k) {
                let toml = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read {}", p.display()))?;
                let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
                specs.push(sweep::RunSpec {
                    name: format!("{i:03}_{stem}"),
                    toml,
                });
            }
            opts.out = out.clone();
            let runs = sweep::run_sweep(&opts, &specs).await?;
            sweep::write_table(&out, &runs)?;
            for r in &runs {
                println!("{:<40} {}", r.name, r.report.status.reason);
            }
            println!("wrote {}/sweep.csv and sweep.json", out.display());
            Ok(runs.iter().all(|r| r.ok))
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    sinsbench::exit_code("sinsbench-experiments", rt.block_on(run(cli)))
}
