//! A campaign on a real Slurm cluster (docs/deployment.md#slurm): a one-node cluster
//! from Debian's packages (`.ci/slurm-up`: slurmctld, slurmd, munge) runs a campaign
//! of 40 runs as a job array of 4 tasks; one task is cancelled midway, `collect` names
//! it, it is re-submitted alone by its index, and the merged `sweep.csv` equals, byte
//! for byte, the one a local `sweep --campaign --jobs 2` gives for the same spec.
//!
//! `#[ignore]`d in the plain test run (it needs the cluster); `.ci/run` starts the
//! cluster and runs it with `--ignored`.

use sinsbench_tests::{bin_dir, root, temp_dir};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The shipped campaign (campaigns/delay_sweep.toml: 5 accelerometer delays × 8 seeds,
/// 40 runs) and its template, the roll of the paper's Fig. 2 at 200 Hz with white
/// accelerometer noise so that every seed is a different run.
const SHIPPED: [&str; 2] = ["delay_sweep.toml", "roll_template.toml"];

const TASKS: usize = 4;

fn tool() -> Command {
    Command::new(bin_dir().join("sinsbench-experiments"))
}

fn output(c: &mut Command) -> std::process::Output {
    c.output().unwrap_or_else(|e| panic!("{c:?}: {e}"))
}

fn ok(c: &mut Command) -> String {
    let o = output(c);
    assert!(
        o.status.success(),
        "{c:?}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Submits `script` (with `args`) and returns the job id.
fn sbatch(args: &[&str], script: &Path) -> String {
    ok(Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script))
    .trim()
    .split(';')
    .next()
    .unwrap()
    .to_string()
}

/// Waits until the job has left the queue.
fn wait_job(id: &str, limit: Duration) {
    let t0 = Instant::now();
    loop {
        let q = ok(Command::new("squeue").args(["-h", "-j", id, "-o", "%i %T"]));
        if q.trim().is_empty() {
            return;
        }
        assert!(
            t0.elapsed() < limit,
            "job {id} still queued after {limit:?}:\n{q}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
#[ignore = "needs a Slurm cluster; .ci/run starts one (.ci/slurm-up) and runs it with --ignored"]
fn a_campaign_runs_as_a_slurm_array_survives_a_killed_task_and_merges_to_the_local_sweep() {
    let probe = Command::new("sinfo").arg("-h").output();
    assert!(
        probe.as_ref().is_ok_and(|o| o.status.success()),
        "no Slurm cluster here (sinfo failed): start one with .ci/slurm-up"
    );
    let dir = temp_dir("slurm-campaign");
    for f in SHIPPED {
        std::fs::copy(root().join("campaigns").join(f), dir.join(f)).unwrap();
    }
    let spec = dir.join(SHIPPED[0]);

    // The reference: the whole campaign on this machine, 2 runs at a time.
    let t0 = Instant::now();
    ok(tool()
        .args([
            "--jobs",
            "2",
            "--prefix",
            "slurm-test-local",
            "sweep",
            "--campaign",
        ])
        .arg(&spec)
        .arg("--out")
        .arg(dir.join("local")));
    let local_s = t0.elapsed().as_secs_f64();

    // The job array, written by the tool; submitted here by hand so that one task can
    // be cancelled midway.
    let sl = dir.join("slurm");
    ok(tool()
        .args(["--prefix", "slurm-test", "campaign", "slurm"])
        .arg(&spec)
        .arg("--out")
        .arg(&sl)
        .args(["--tasks", &TASKS.to_string(), "--cpus-per-task", "1"]));
    let script = sl.join("campaign.sbatch");
    let t1 = Instant::now();
    let id = sbatch(&[], &script);
    // Task 2, cancelled once its first run has finished and before its record.
    let t2 = sl.join("tasks/task-0002");
    let started = Instant::now();
    let done_runs = |d: &Path| {
        std::fs::read_dir(d)
            .map(|it| {
                it.filter_map(Result::ok)
                    .filter(|e| e.path().join("report.json").exists())
                    .count()
            })
            .unwrap_or(0)
    };
    while done_runs(&t2) == 0 {
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "task 2 never finished a run"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !t2.join("task.json").exists(),
        "task 2 completed before it could be cancelled"
    );
    let killed_after = done_runs(&t2);
    ok(Command::new("scancel").arg(format!("{id}_2")));
    wait_job(&id, Duration::from_secs(600));
    assert!(
        !t2.join("task.json").exists(),
        "a cancelled task left a record"
    );

    // collect names the missing task by index and writes nothing.
    let o = output(
        tool()
            .args(["campaign", "collect"])
            .arg(&spec)
            .arg("--out")
            .arg(&sl)
            .args(["--tasks", &TASKS.to_string()]),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "collect with a task missing succeeded");
    assert!(
        err.contains("task 2:")
            && err.contains("1 of 4 tasks missing")
            && err.contains("--array=2"),
        "{err}"
    );
    assert!(!sl.join("sweep.csv").exists());

    // Re-submitted alone by its index, then collected.
    let id2 = sbatch(&["--array=2"], &script);
    wait_job(&id2, Duration::from_secs(600));
    let out = ok(tool()
        .args(["campaign", "collect"])
        .arg(&spec)
        .arg("--out")
        .arg(&sl)
        .args(["--tasks", &TASKS.to_string()]));
    let slurm_s = t1.elapsed().as_secs_f64();
    assert!(out.contains("40 runs from 4 tasks, 40 ok"), "{out}");
    let merged = std::fs::read(sl.join("sweep.csv")).unwrap();
    let local = std::fs::read(dir.join("local/sweep.csv")).unwrap();
    assert_eq!(
        String::from_utf8_lossy(&merged),
        String::from_utf8_lossy(&local),
        "the merged table differs from the local sweep's"
    );
    assert_eq!(merged.len(), local.len());
    // Each run once, in order, with its own seed.
    let rows: Vec<&str> = std::str::from_utf8(&local)
        .unwrap()
        .lines()
        .skip(1)
        .collect();
    assert_eq!(rows.len(), 40);
    for (i, r) in rows.iter().enumerate() {
        assert!(r.starts_with(&format!("{i},")), "{r}");
    }
    println!(
        "slurm campaign: 40 runs, {TASKS} tasks (task 2 cancelled after {killed_after} of its 10 runs, re-submitted); \
         local sweep --jobs 2 {local_s:.1} s; array, cancel, re-submit and collect {slurm_s:.1} s"
    );
}
