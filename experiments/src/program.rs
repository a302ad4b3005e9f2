//! The `sinsbench-experiments` program (its binary calls [`main`]).
use crate::{campaign, exps, page, sweep};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sinsbench_scenario::campaign::Campaign;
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
    /// Runs scenario files, or a campaign spec (--campaign), as one sweep on this
    /// machine and writes sweep.csv and sweep.json (and campaign.md).
    Sweep {
        #[arg(required_unless_present = "campaign")]
        scenarios: Vec<PathBuf>,
        /// A campaign spec (TOML: a template, what varies, seeds, repetitions;
        /// docs/deployment.md#campaigns) instead of scenario files: every run of it.
        #[arg(long, value_name = "SPEC", conflicts_with_all = ["scenarios", "shard"])]
        campaign: Option<PathBuf>,
        #[arg(long, default_value = "reports/sweep")]
        out: PathBuf,
        /// Only every N-th file starting at K (`K/N`), to split a sweep across hosts.
        #[arg(long, value_name = "K/N")]
        shard: Option<String>,
    },
    /// A campaign on a cluster: its runs split into tasks (task K runs the runs with
    /// index % N == K), merged by `collect` (docs/deployment.md#campaigns).
    Campaign {
        #[command(subcommand)]
        cmd: CampaignCmd,
    },
}

#[derive(Subcommand)]
enum CampaignCmd {
    /// Lists a spec's runs (index, name, parameters, seed, repetition), each validated.
    Expand { spec: PathBuf },
    /// One task: its runs into OUT/tasks/task-K/ and, once all completed, its record.
    Task {
        spec: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// The number of tasks the campaign is split into.
        #[arg(long)]
        tasks: usize,
        /// This task (default: $SLURM_ARRAY_TASK_ID, else $JOB_COMPLETION_INDEX).
        #[arg(long)]
        task: Option<usize>,
    },
    /// Merges every task's record into OUT/sweep.csv, sweep.json and campaign.md;
    /// names the missing or failed tasks (exit 1) so they can be re-run by index.
    Collect {
        spec: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        tasks: usize,
    },
    /// Writes OUT/campaign.sbatch (the job array) and OUT/collect.sbatch; with
    /// --submit, submits both (the collect job after the array, `afterany`).
    Slurm {
        spec: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        tasks: usize,
        /// Cores per task (its runs at a time).
        #[arg(long, default_value_t = 2)]
        cpus_per_task: usize,
        /// A further `#SBATCH` line for both scripts, e.g. `--partition=batch` or
        /// `--time=02:00:00` (repeatable).
        #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
        sbatch: Vec<String>,
        #[arg(long)]
        submit: bool,
    },
    /// Writes the Kubernetes manifests into OUT: `campaign.yaml` (the spec as a
    /// ConfigMap and an Indexed Job, the completion index being the task) and
    /// `collect.yaml` (the collect Job); with --rerun, `rerun.yaml` (a Job per task) and
    /// `recollect.yaml`. Results on a claim.
    Kubernetes {
        spec: PathBuf,
        #[arg(long)]
        tasks: usize,
        /// The image (docs/deployment.md#kubernetes: it holds sinsbench-experiments,
        /// table-sim, imu-emu and nav-client).
        #[arg(long)]
        image: String,
        /// Pods at a time.
        #[arg(long, default_value_t = 1)]
        parallelism: usize,
        #[arg(long, default_value_t = 2)]
        cpus_per_task: usize,
        /// The PersistentVolumeClaim the results go to (mounted at /results).
        #[arg(long, default_value = "sinsbench-results")]
        claim: String,
        /// Tasks to run again, each as a Job of its own (those `collect` named), e.g.
        /// `--rerun 2,5`.
        #[arg(long, value_delimiter = ',')]
        rerun: Vec<usize>,
        /// The folder the manifests are written to.
        #[arg(long)]
        out: PathBuf,
    },
}

/// `tasks` checked against the campaign (1 to its number of runs).
fn check_tasks(c: &Campaign, tasks: usize) -> Result<()> {
    anyhow::ensure!(
        tasks >= 1 && tasks <= c.runs.len(),
        "--tasks {tasks}: 1 to {} (the campaign's runs)",
        c.runs.len()
    );
    Ok(())
}

fn absolute(p: &std::path::Path) -> Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("{}: no absolute path", p.display()))
}

async fn run_campaign(
    cmd: CampaignCmd,
    opts: sweep::SweepOptions,
    cli_prefix: String,
    connect: Vec<String>,
) -> Result<bool> {
    let mut global_args = vec!["--prefix".to_string(), cli_prefix];
    for c in connect {
        global_args.push("--connect".into());
        global_args.push(c);
    }
    match cmd {
        CampaignCmd::Expand { spec } => {
            let c = Campaign::load(&spec)?;
            for r in &c.runs {
                let params: Vec<String> =
                    r.params.iter().map(|(k, v)| format!("{k} = {v}")).collect();
                println!(
                    "{} {}{}{} repetition {}",
                    r.name,
                    params.join(", "),
                    if params.is_empty() { "" } else { "," },
                    r.seed.map_or(String::new(), |s| format!(" seed {s},")),
                    r.repetition
                );
            }
            println!(
                "campaign {}: {} runs, fingerprint {}",
                c.name,
                c.runs.len(),
                c.fingerprint
            );
            Ok(true)
        }
        CampaignCmd::Task {
            spec,
            out,
            tasks,
            task,
        } => {
            let c = Campaign::load(&spec)?;
            check_tasks(&c, tasks)?;
            let k = campaign::task_index(task)?;
            anyhow::ensure!(k < tasks, "task {k}: must be below --tasks {tasks}");
            eprintln!(
                "sinsbench-experiments: campaign {} task {k} of {tasks}: {} runs",
                c.name,
                c.shard(k, tasks)?.len()
            );
            let ok = campaign::run_task(&c, &opts, &out, k, tasks).await?;
            println!(
                "task {k}: wrote {}",
                campaign::task_dir(&out, k).join("task.json").display()
            );
            Ok(ok)
        }
        CampaignCmd::Collect { spec, out, tasks } => {
            let c = Campaign::load(&spec)?;
            check_tasks(&c, tasks)?;
            let got = campaign::collect(&c, &out, tasks)?;
            if !got.missing.is_empty() {
                for (k, why) in &got.missing {
                    eprintln!("task {k}: {why}");
                }
                let ids: Vec<String> = got.missing.iter().map(|(k, _)| k.to_string()).collect();
                let list = ids.join(",");
                // How to re-run them where this collect runs: the Slurm array's own
                // script when it is there, in a Kubernetes pod its re-run manifest,
                // else the task command.
                let script = out.join("campaign.sbatch");
                let how = if script.exists() {
                    format!("`sbatch --array={list} {}`", script.display())
                } else if std::env::var_os("KUBERNETES_SERVICE_HOST").is_some() {
                    format!(
                        "`sinsbench-experiments campaign kubernetes SPEC --tasks {tasks} --image IMAGE --rerun {list} --out DIR`, \
                         then `kubectl apply -f DIR/rerun.yaml` and DIR/recollect.yaml once it completes"
                    )
                } else {
                    format!(
                        "`sinsbench-experiments campaign task {} --out {} --tasks {tasks} --task K` for each",
                        spec.display(),
                        out.display()
                    )
                };
                anyhow::bail!(
                    "{} of {tasks} tasks missing or failed ({}): re-run them, e.g. {how}, then collect again",
                    got.missing.len(),
                    ids.join(", "),
                );
            }
            println!(
                "campaign {}: {} runs from {tasks} tasks, {} ok; wrote {}/sweep.csv, sweep.json and campaign.md",
                c.name,
                got.runs,
                got.runs_ok,
                out.display()
            );
            Ok(got.runs_ok == got.runs)
        }
        CampaignCmd::Slurm {
            spec,
            out,
            tasks,
            cpus_per_task,
            sbatch,
            submit,
        } => {
            let c = Campaign::load(&spec)?;
            check_tasks(&c, tasks)?;
            anyhow::ensure!(cpus_per_task >= 1, "--cpus-per-task: at least 1");
            std::fs::create_dir_all(out.join("logs"))
                .with_context(|| format!("cannot create {}", out.display()))?;
            let j = campaign::JobOptions {
                spec: absolute(&spec)?,
                dir: absolute(&out)?,
                tasks,
                cpus_per_task,
                global_args,
            };
            let exe = std::env::current_exe().context("the tool's own path")?;
            let (array, collect) = campaign::slurm_scripts(&c, &exe, &j, &sbatch);
            let (a, b) = (out.join("campaign.sbatch"), out.join("collect.sbatch"));
            std::fs::write(&a, array)?;
            std::fs::write(&b, collect)?;
            println!("wrote {} and {}", a.display(), b.display());
            if submit {
                let sb = |args: &[&str]| -> Result<String> {
                    let o = std::process::Command::new("sbatch")
                        .args(args)
                        .output()
                        .context("sbatch (is this a Slurm login node?)")?;
                    anyhow::ensure!(
                        o.status.success(),
                        "sbatch {}: {}",
                        args.join(" "),
                        String::from_utf8_lossy(&o.stderr).trim()
                    );
                    // --parsable: "jobid[;cluster]".
                    Ok(String::from_utf8_lossy(&o.stdout)
                        .trim()
                        .split(';')
                        .next()
                        .unwrap_or_default()
                        .to_string())
                };
                let a_s = a.display().to_string();
                let id = sb(&["--parsable", &a_s])?;
                let dep = format!("--dependency=afterany:{id}");
                let b_s = b.display().to_string();
                let cid = sb(&["--parsable", &dep, &b_s])?;
                println!("submitted: array job {id} ({tasks} tasks), collect job {cid}");
            }
            Ok(true)
        }
        CampaignCmd::Kubernetes {
            spec,
            tasks,
            image,
            parallelism,
            cpus_per_task,
            claim,
            rerun,
            out,
        } => {
            let c = Campaign::load(&spec)?;
            check_tasks(&c, tasks)?;
            anyhow::ensure!(
                parallelism >= 1 && cpus_per_task >= 1,
                "--parallelism and --cpus-per-task: at least 1"
            );
            // The spec and its template as the ConfigMap's two files, side by side.
            let spec_text = std::fs::read_to_string(&spec)?;
            let template = spec
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join(&c.template);
            let template_text = std::fs::read_to_string(&template)
                .with_context(|| format!("cannot read {}", template.display()))?;
            let j = campaign::JobOptions {
                spec: PathBuf::from("/spec/campaign.toml"),
                dir: PathBuf::from("/results"),
                tasks,
                cpus_per_task,
                global_args,
            };
            let m = campaign::kubernetes_manifests(
                &c,
                &j,
                &campaign::Kubernetes {
                    spec_text: &spec_text,
                    template_name: &c.template,
                    template_text: &template_text,
                    image: &image,
                    parallelism,
                    claim: &claim,
                    rerun: &rerun,
                },
            )?;
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let (first, second) = if rerun.is_empty() {
                ("campaign.yaml", "collect.yaml")
            } else {
                ("rerun.yaml", "recollect.yaml")
            };
            for (name, text) in [(first, &m.campaign), (second, &m.collect)] {
                let p = out.join(name);
                std::fs::write(&p, text)
                    .with_context(|| format!("cannot write {}", p.display()))?;
                println!("wrote {}", p.display());
            }
            Ok(true)
        }
    }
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
    sinsbench::ensure_binaries(&dir, &["nav-log"])?;
    let mut opts = sweep::SweepOptions::new(dir, PathBuf::new());
    if let Some(j) = cli.jobs {
        anyhow::ensure!(j >= 1, "--jobs must be at least 1");
        opts.jobs = j;
    }
    opts.connect = cli.connect.clone();
    opts.prefix = cli.prefix.clone();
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
        Cmd::Campaign { cmd } => run_campaign(cmd, opts, cli.prefix, cli.connect).await,
        Cmd::Sweep {
            campaign: Some(spec),
            out,
            ..
        } => {
            let c = Campaign::load(&spec)?;
            eprintln!(
                "sinsbench-experiments: campaign {}: {} runs, {} at a time",
                c.name,
                c.runs.len(),
                opts.jobs
            );
            std::fs::create_dir_all(&out)?;
            let ok = campaign::run_local(&c, &opts, &out).await?;
            println!(
                "wrote {}/sweep.csv, sweep.json and campaign.md",
                out.display()
            );
            Ok(ok)
        }
        Cmd::Sweep {
            scenarios,
            out,
            shard: sh,
            campaign: None,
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

/// The program: parses the command line, runs it, and returns the exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    sinsbench::exit_code("sinsbench-experiments", rt.block_on(run(cli)))
}
