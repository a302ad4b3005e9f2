//! Campaigns on a cluster (docs/deployment.md#campaigns): a campaign spec
//! (`sinsbench_scenario::campaign`) run whole on this machine, or as `tasks` shards —
//! Slurm array tasks or Kubernetes indexed-job pods — each writing its own folder and
//! a completion record, merged by `collect` into the same `sweep.csv` / `sweep.json`
//! a local run gives (the rows are built by one function from the reports), with the
//! missing or failed tasks named by index.
//!
//! Layout of a campaign's results folder `DIR`:
//! - `tasks/task-KKKK/<run>/`: each run's scenario, report, series and logs;
//! - `tasks/task-KKKK/task.json`: written last, atomically: the fingerprint, the task
//!   and task count, and every run's row and report (a task killed midway has none);
//! - `sweep.csv`, `sweep.json`, `campaign.md`: written by `collect` (or by a local run).

use crate::sweep::{RunOutput, RunSpec, SweepOptions, run_sweep, table_row};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use sinsbench_scenario::campaign::{Campaign, CampaignRun};
use std::path::{Path, PathBuf};

/// The CSV header of a campaign's table: the run's index, its varied keys, seed and
/// repetition, then the sweep's columns.
fn header(c: &Campaign) -> String {
    let mut cols = vec!["index".to_string()];
    cols.extend(c.keys.iter().cloned());
    cols.push("seed".into());
    cols.push("repetition".into());
    cols.extend(crate::sweep::TABLE_COLUMNS.iter().map(|s| s.to_string()));
    cols.join(",")
}

/// One run's CSV line: its index and parameters, then [`table_row`].
fn row(run: &CampaignRun, out: &RunOutput) -> String {
    let mut cells = vec![run.index.to_string()];
    // A value as TOML wrote it, quoted (arrays hold commas).
    cells.extend(
        run.params
            .iter()
            .map(|(_, v)| format!("\"{}\"", v.replace('"', "'"))),
    );
    cells.push(run.seed.map_or(String::new(), |s| s.to_string()));
    cells.push(run.repetition.to_string());
    cells.push(table_row(out));
    cells.join(",")
}

fn specs_of(runs: &[&CampaignRun]) -> Vec<RunSpec> {
    runs.iter()
        .map(|r| RunSpec {
            name: r.name.clone(),
            toml: r.toml.clone(),
        })
        .collect()
}

/// The outputs' summary for `sweep.json`.
fn report_json(out: &RunOutput) -> Value {
    json!({"name": out.name, "ok": out.ok, "wall_s": out.wall_s, "report": out.report})
}

/// Writes `sweep.csv`, `sweep.json` and `campaign.md` from rows and reports in the
/// campaign's order.
fn write_results(
    c: &Campaign,
    dir: &Path,
    rows: &[String],
    reports: &[Value],
    how: &str,
) -> Result<()> {
    let mut csv = header(c);
    csv.push('\n');
    for r in rows {
        csv.push_str(r);
        csv.push('\n');
    }
    std::fs::write(dir.join("sweep.csv"), csv)?;
    std::fs::write(
        dir.join("sweep.json"),
        serde_json::to_string_pretty(reports)?,
    )?;
    let ok = reports.iter().filter(|r| r["ok"] == true).count();
    let failed: Vec<String> = reports
        .iter()
        .filter(|r| r["ok"] != true)
        .map(|r| {
            format!(
                "{} ({})",
                r["name"].as_str().unwrap_or("?"),
                r["report"]["status"]["reason"].as_str().unwrap_or("?")
            )
        })
        .collect();
    let mut md = format!(
        "# Campaign {}\n\n{} runs ({}), {ok} ok{}. Fingerprint {}. Varied: {}.\n\n\
         The table of every run is `sweep.csv`; every report in full is `sweep.json`.\n",
        c.name,
        c.runs.len(),
        how,
        if failed.is_empty() {
            String::new()
        } else {
            format!("; not ok: {}", failed.join(", "))
        },
        c.fingerprint,
        if c.keys.is_empty() {
            "nothing (seeds and repetitions only)".to_string()
        } else {
            c.keys.join(", ")
        }
    );
    md.push_str(&format!(
        "\n| run | {} | seed | repetition | ok | vel err E (m/s) | vel err N (m/s) |\n|{}\n",
        c.keys.join(" | "),
        "---|".repeat(c.keys.len() + 6)
    ));
    for (run, r) in c.runs.iter().zip(reports) {
        let f = &r["report"]["final"];
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            run.name,
            run.params
                .iter()
                .map(|(_, v)| v.clone())
                .collect::<Vec<_>>()
                .join(" | "),
            run.seed.map_or(String::new(), |s| s.to_string()),
            run.repetition,
            r["ok"],
            f["vel_err_enu_mps"][0],
            f["vel_err_enu_mps"][1],
        ));
    }
    std::fs::write(dir.join("campaign.md"), md)?;
    Ok(())
}

/// The whole campaign on this machine, `opts.jobs` runs at a time, into `dir`.
pub async fn run_local(c: &Campaign, opts: &SweepOptions, dir: &Path) -> Result<bool> {
    let runs: Vec<&CampaignRun> = c.runs.iter().collect();
    let mut o = opts.clone();
    o.out = dir.join("runs");
    o.prefix = format!("{}/{}", opts.prefix, c.name);
    let outs = run_sweep(&o, &specs_of(&runs)).await?;
    let rows: Vec<String> = runs.iter().zip(&outs).map(|(r, o)| row(r, o)).collect();
    let reports: Vec<Value> = outs.iter().map(report_json).collect();
    write_results(c, dir, &rows, &reports, "on one machine")?;
    Ok(outs.iter().all(|o| o.ok))
}

/// The folder of task `k`.
pub fn task_dir(dir: &Path, k: usize) -> PathBuf {
    dir.join("tasks").join(format!("task-{k:04}"))
}

/// The task index from the flag, else from the scheduler's environment
/// (`SLURM_ARRAY_TASK_ID`, Kubernetes' `JOB_COMPLETION_INDEX`).
pub fn task_index(flag: Option<usize>) -> Result<usize> {
    if let Some(k) = flag {
        return Ok(k);
    }
    for var in ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"] {
        if let Ok(v) = std::env::var(var) {
            return v
                .trim()
                .parse()
                .with_context(|| format!("{var} = {v:?}: not a task index"));
        }
    }
    anyhow::bail!(
        "no task index: give --task K, or run as a Slurm array task (SLURM_ARRAY_TASK_ID) or a Kubernetes indexed job (JOB_COMPLETION_INDEX)"
    )
}

/// A task's completion record (`task.json`), written by [`run_task`] once every run
/// of the task has finished and read by [`collect`].
#[derive(Debug, Serialize, Deserialize)]
struct TaskRecord {
    campaign: String,
    fingerprint: String,
    task: usize,
    tasks: usize,
    wall_s: f64,
    runs: Vec<RecordedRun>,
}

/// One run in a [`TaskRecord`]: its campaign index, its CSV line ([`row`]) and its
/// summary for `sweep.json` ([`report_json`]).
#[derive(Debug, Serialize, Deserialize)]
struct RecordedRun {
    index: usize,
    row: String,
    result: Value,
}

/// Task `k` of `tasks`: its runs into `tasks/task-KKKK/`, then its record. A run that
/// cannot complete is an error (no record: `collect` names the task).
pub async fn run_task(
    c: &Campaign,
    opts: &SweepOptions,
    dir: &Path,
    k: usize,
    tasks: usize,
) -> Result<bool> {
    let runs = c.shard(k, tasks)?;
    let tdir = task_dir(dir, k);
    let record = tdir.join("task.json");
    // A re-run removes the old record first: a record describes the runs now in the
    // folder, and one killed midway leaves none.
    let _ = std::fs::remove_file(&record);
    let mut o = opts.clone();
    o.out = tdir.clone();
    o.prefix = format!("{}/{}", opts.prefix, c.name);
    o.progress = false;
    let started = std::time::Instant::now();
    let outs = run_sweep(&o, &specs_of(&runs)).await?;
    let body = TaskRecord {
        campaign: c.name.clone(),
        fingerprint: c.fingerprint.clone(),
        task: k,
        tasks,
        wall_s: started.elapsed().as_secs_f64(),
        runs: runs
            .iter()
            .zip(&outs)
            .map(|(r, o)| RecordedRun {
                index: r.index,
                row: row(r, o),
                result: report_json(o),
            })
            .collect(),
    };
    let tmp = tdir.join("task.json.part");
    std::fs::write(&tmp, serde_json::to_string(&body)?)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &record).with_context(|| format!("cannot write {}", record.display()))?;
    Ok(outs.iter().all(|o| o.ok))
}

/// What `collect` found.
#[derive(Debug)]
pub struct Collected {
    /// Tasks without a complete record (killed, failed, not run, or of another
    /// campaign), with why.
    pub missing: Vec<(usize, String)>,
    pub runs_ok: usize,
    pub runs: usize,
    /// The tasks' own wall times (s).
    pub task_wall_s: Vec<f64>,
}

/// The largest task record read (bytes): a record holds its runs' reports in full.
const MAX_RECORD_BYTES: u64 = 1 << 30;

/// Merges every task's record into `sweep.csv`, `sweep.json` and `campaign.md`, when
/// all `tasks` are complete; otherwise writes nothing and names the missing tasks.
pub fn collect(c: &Campaign, dir: &Path, tasks: usize) -> Result<Collected> {
    c.shard(0, tasks)?;
    let mut missing = Vec::new();
    let mut rows: Vec<Option<String>> = vec![None; c.runs.len()];
    let mut reports: Vec<Option<Value>> = vec![None; c.runs.len()];
    let mut task_wall_s = Vec::new();
    for k in 0..tasks {
        let path = task_dir(dir, k).join("task.json");
        let rec: TaskRecord = match std::fs::metadata(&path) {
            Err(_) => {
                missing.push((k, "no record: not run, killed or failed".into()));
                continue;
            }
            Ok(m) if m.len() > MAX_RECORD_BYTES => {
                missing.push((
                    k,
                    format!("record of {} bytes: at most {MAX_RECORD_BYTES}", m.len()),
                ));
                continue;
            }
            Ok(_) => match std::fs::read_to_string(&path)
                .map_err(|e| e.to_string())
                .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
            {
                Ok(v) => v,
                Err(e) => {
                    missing.push((k, format!("unreadable record: {e}")));
                    continue;
                }
            },
        };
        if rec.fingerprint != c.fingerprint || rec.tasks != tasks {
            missing.push((
                k,
                format!(
                    "a record of another campaign or split (fingerprint {}, {} tasks)",
                    rec.fingerprint, rec.tasks
                ),
            ));
            continue;
        }
        let expected: Vec<usize> = c.shard(k, tasks)?.iter().map(|r| r.index).collect();
        let got: Vec<usize> = rec.runs.iter().map(|r| r.index).collect();
        if got != expected {
            missing.push((
                k,
                format!("its record holds runs {got:?}, not {expected:?}"),
            ));
            continue;
        }
        // The indices are this task's own: in range, each once.
        for r in rec.runs {
            rows[r.index] = Some(r.row);
            reports[r.index] = Some(r.result);
        }
        task_wall_s.push(rec.wall_s);
    }
    let runs = c.runs.len();
    if !missing.is_empty() {
        return Ok(Collected {
            missing,
            runs_ok: 0,
            runs,
            task_wall_s,
        });
    }
    // Every task's runs matched its shard, and the shards cover every run once.
    let rows: Vec<String> = rows
        .into_iter()
        .collect::<Option<_>>()
        .context("a run without a row in its task's record")?;
    let reports: Vec<Value> = reports
        .into_iter()
        .collect::<Option<_>>()
        .context("a run without a report in its task's record")?;
    let runs_ok = reports.iter().filter(|r| r["ok"] == true).count();
    write_results(c, dir, &rows, &reports, &format!("{tasks} tasks"))?;
    Ok(Collected {
        missing,
        runs_ok,
        runs,
        task_wall_s,
    })
}

/// Where and how the cluster jobs run the tool.
#[derive(Clone, Debug)]
pub struct JobOptions {
    /// The campaign spec (absolute in the scripts).
    pub spec: PathBuf,
    /// The shared results folder.
    pub dir: PathBuf,
    pub tasks: usize,
    /// Cores per task: its runs at a time.
    pub cpus_per_task: usize,
    /// The tool's own arguments before the subcommand (`--prefix`, `--connect`).
    pub global_args: Vec<String>,
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=:,+@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The Slurm array job (`campaign.sbatch`) and the collect job (`collect.sbatch`).
pub fn slurm_scripts(
    c: &Campaign,
    exe: &Path,
    j: &JobOptions,
    extra_sbatch: &[String],
) -> (String, String) {
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let globals: String = j
        .global_args
        .iter()
        .map(|a| format!(" {}", shell_quote(a)))
        .collect();
    let extra: String = extra_sbatch
        .iter()
        .map(|l| format!("#SBATCH {l}\n"))
        .collect();
    let array = format!(
        "#!/bin/bash\n\
         # Campaign {name} ({runs} runs, fingerprint {fp}) as a Slurm job array: task K runs\n\
         # the runs with index % {n} == K (SLURM_ARRAY_TASK_ID). Written by\n\
         # `sinsbench-experiments campaign slurm`. Re-run task K alone with\n\
         #   sbatch --array=K {script}\n\
         #SBATCH --job-name=sinsbench-{name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --output={logs}/task-%a.log\n\
         {extra}set -euo pipefail\n\
         exec {exe} --jobs \"${{SLURM_CPUS_PER_TASK:-{cpus}}}\"{globals} campaign task {spec} --out {dir} --tasks {n}\n",
        name = c.name,
        runs = c.runs.len(),
        fp = c.fingerprint,
        n = j.tasks,
        last = j.tasks - 1,
        cpus = j.cpus_per_task,
        script = q(&j.dir.join("campaign.sbatch")),
        logs = j.dir.join("logs").display(),
        exe = q(exe),
        spec = q(&j.spec),
        dir = q(&j.dir),
    );
    let collect = format!(
        "#!/bin/bash\n\
         # Merges campaign {name}'s {n} tasks into sweep.csv, sweep.json and campaign.md, or\n\
         # names the missing tasks (exit 1). Written by `sinsbench-experiments campaign slurm`.\n\
         #SBATCH --job-name=sinsbench-{name}-collect\n\
         #SBATCH --output={logs}/collect.log\n\
         {extra}set -euo pipefail\n\
         exec {exe} campaign collect {spec} --out {dir} --tasks {n}\n",
        name = c.name,
        n = j.tasks,
        logs = j.dir.join("logs").display(),
        exe = q(exe),
        spec = q(&j.spec),
        dir = q(&j.dir),
    );
    (array, collect)
}

/// What the Kubernetes manifests hold beside the job options.
#[derive(Clone, Debug)]
pub struct Kubernetes<'a> {
    /// The spec's text and its template's file name and text (the ConfigMap's files).
    pub spec_text: &'a str,
    pub template_name: &'a str,
    pub template_text: &'a str,
    pub image: &'a str,
    /// Pods at a time.
    pub parallelism: usize,
    /// The PersistentVolumeClaim of the results.
    pub claim: &'a str,
    /// Tasks to run again, each alone (after `collect` named them); empty: the campaign.
    pub rerun: &'a [usize],
}

/// The manifests `campaign kubernetes` writes, each a file of its own: applied at
/// different moments, never together.
#[derive(Clone, Debug)]
pub struct Manifests {
    /// The ConfigMap and the Indexed Job (or, for a re-run, one Job per task).
    pub campaign: String,
    /// The collect Job, to apply once the campaign's Job has completed.
    pub collect: String,
}

/// The longest campaign name in a Kubernetes object name: `sinsbench-NAME-recollect`
/// must be a DNS label (at most 63 characters), and so must an indexed pod's host
/// name `sinsbench-NAME-K`.
pub const MAX_KUBERNETES_NAME: usize = 40;

/// Whether `s` is an RFC 1123 DNS label: 1 to 63 lowercase letters, digits or '-',
/// starting and ending with a letter or a digit (Kubernetes' rule for object names).
pub fn is_dns_label(s: &str) -> bool {
    let b = s.as_bytes();
    !b.is_empty()
        && b.len() <= 63
        && b.iter()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == b'-')
        && b[0] != b'-'
        && b[b.len() - 1] != b'-'
}

/// The Kubernetes manifests: the spec and its template as a ConfigMap, an Indexed Job
/// of `tasks` completions (completion index → task), and the collect Job. With
/// `rerun`, one plain Job per listed task instead of the Indexed Job, and a collect
/// Job of its own name (`-recollect`). Results go to the PersistentVolumeClaim
/// `claim`, mounted at `/results`.
pub fn kubernetes_manifests(c: &Campaign, j: &JobOptions, k: &Kubernetes) -> Result<Manifests> {
    let Kubernetes {
        spec_text,
        template_name,
        template_text,
        image,
        parallelism,
        claim,
        rerun,
    } = *k;
    anyhow::ensure!(
        c.name.len() <= MAX_KUBERNETES_NAME && is_dns_label(&c.name),
        "name = {:?}: for Kubernetes, 1 to {MAX_KUBERNETES_NAME} lowercase letters, digits or '-', \
         starting and ending with a letter or digit (it names the Jobs and their pods, RFC 1123 labels)",
        c.name
    );
    // The spec names its template relatively, and the ConfigMap puts both in /spec:
    // the template must be a file beside the spec, and its name a ConfigMap key.
    anyhow::ensure!(
        !template_name.is_empty()
            && template_name.len() <= 253
            && !template_name.starts_with("..")
            && template_name != "."
            && template_name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || "-._".contains(ch)),
        "template = {template_name:?}: for Kubernetes a file beside the spec, its name of \
         letters, digits, '-', '.' or '_' (a ConfigMap key; not '.' or '..'), at most 253 characters"
    );
    anyhow::ensure!(
        is_dns_label(claim) && claim.len() <= 63,
        "--claim {claim:?}: a PersistentVolumeClaim name, 1 to 63 lowercase letters, digits or '-'"
    );
    if let Some(&bad) = rerun.iter().find(|&&t| t >= j.tasks) {
        anyhow::bail!("--rerun {bad}: must be below --tasks {}", j.tasks);
    }
    let spec_file = "campaign.toml";
    let cm = format!("sinsbench-{}-spec", c.name);
    let globals: Vec<Value> = j.global_args.iter().map(|a| json!(a)).collect();
    // The root file system is read-only: /tmp is a scratch volume of the pod's own.
    let volumes = json!([
        {"name": "spec", "configMap": {"name": cm}},
        {"name": "results", "persistentVolumeClaim": {"claimName": claim}},
        {"name": "tmp", "emptyDir": {}}
    ]);
    let mounts = json!([
        {"name": "spec", "mountPath": "/spec", "readOnly": true},
        {"name": "results", "mountPath": "/results"},
        {"name": "tmp", "mountPath": "/tmp"}
    ]);
    let security = json!({
        "runAsNonRoot": true,
        "runAsUser": 10001,
        "allowPrivilegeEscalation": false,
        "readOnlyRootFilesystem": true,
        "capabilities": {"drop": ["ALL"]}
    });
    let labels = json!({"app.kubernetes.io/name": "sinsbench", "sinsbench/campaign": c.name});
    // A Job of one container; `spec` holds the Job's own fields.
    let job_doc =
        |name: String, container: &str, args: Vec<Value>, cpus: Option<usize>, spec: Value| {
            let mut ctr = json!({
                "name": container,
                "image": image,
                "command": ["/usr/local/bin/sinsbench-experiments"],
                "args": args,
                "securityContext": security,
                "volumeMounts": mounts
            });
            if let Some(n) = cpus {
                ctr["resources"] = json!({"requests": {"cpu": n.to_string()}});
            }
            let mut spec = spec;
            spec["template"] = json!({
                "metadata": {"labels": labels},
                "spec": {"restartPolicy": "Never", "containers": [ctr], "volumes": volumes}
            });
            json!({
                "apiVersion": "batch/v1",
                "kind": "Job",
                "metadata": {"name": name, "labels": labels},
                "spec": spec
            })
        };
    let task_args = |task: Option<usize>| {
        let mut a: Vec<Value> = vec![json!("--jobs"), json!(j.cpus_per_task.to_string())];
        a.extend(globals.iter().cloned());
        a.extend([
            json!("campaign"),
            json!("task"),
            json!(format!("/spec/{spec_file}")),
            json!("--out"),
            json!("/results"),
            json!("--tasks"),
            json!(j.tasks.to_string()),
        ]);
        if let Some(t) = task {
            a.extend([json!("--task"), json!(t.to_string())]);
        }
        a
    };
    let config_map = json!({
        "apiVersion": "v1",
        "kind": "ConfigMap",
        "metadata": {"name": cm, "labels": labels},
        "data": {spec_file: spec_text, template_name: template_text}
    });
    let mut docs = vec![config_map];
    if rerun.is_empty() {
        docs.push(job_doc(
            format!("sinsbench-{}", c.name),
            "task",
            task_args(None),
            Some(j.cpus_per_task),
            json!({
                "completionMode": "Indexed",
                "completions": j.tasks,
                "parallelism": parallelism,
                "backoffLimitPerIndex": 1
            }),
        ));
    } else {
        for &t in rerun {
            docs.push(job_doc(
                format!("sinsbench-{}-task-{t}", c.name),
                "task",
                task_args(Some(t)),
                Some(j.cpus_per_task),
                json!({"backoffLimit": 1}),
            ));
        }
    }
    let collect_name = if rerun.is_empty() {
        format!("sinsbench-{}-collect", c.name)
    } else {
        format!("sinsbench-{}-recollect", c.name)
    };
    let collect = job_doc(
        collect_name,
        "collect",
        [
            "campaign",
            "collect",
            &format!("/spec/{spec_file}"),
            "--out",
            "/results",
            "--tasks",
            &j.tasks.to_string(),
        ]
        .iter()
        .map(|a| json!(a))
        .collect(),
        None,
        json!({"backoffLimit": 0}),
    );
    let what = if rerun.is_empty() {
        format!(
            "as a Kubernetes Indexed Job: pod K runs task\n# K (JOB_COMPLETION_INDEX) of {}",
            j.tasks
        )
    } else {
        let ts: Vec<String> = rerun.iter().map(|t| t.to_string()).collect();
        format!(
            "tasks {} of {} run again, each as a Job of its own",
            ts.join(", "),
            j.tasks
        )
    };
    let header = format!(
        "# Campaign {} ({} runs, fingerprint {}): {what},\n\
         # results on the claim {claim}. Written by `sinsbench-experiments campaign kubernetes`\n\
         # (docs/deployment.md#kubernetes).\n",
        c.name,
        c.runs.len(),
        c.fingerprint,
    );
    // YAML is a superset of JSON: one document per object, readable by kubectl.
    let mut campaign =
        format!("{header}# Apply it first; the collect manifest once its Jobs have completed.\n");
    for d in &docs {
        campaign.push_str(&format!("---\n{}\n", serde_json::to_string_pretty(d)?));
    }
    Ok(Manifests {
        campaign,
        collect: format!(
            "{header}# The collect Job: apply it once the campaign's Jobs have completed.\n---\n{}\n",
            serde_json::to_string_pretty(&collect)?
        ),
    })
}
