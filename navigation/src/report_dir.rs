//! Where a run's report goes, decided and checked before the run starts: a finished run
//! is never lost for a folder that cannot be written, and a report is never overwritten
//! by the next run (docs/deployment.md, "Reports").

use std::io;
use std::path::{Path, PathBuf};

/// How many folders one scenario and run id may take (`<run id>`, `<run id>-2`, ...):
/// bounds the search for a free one.
pub const MAX_RUNS_PER_ID: u32 = 10_000;

/// The sub-folder of a run's folder where nav-eval puts its reports (one per algorithm).
pub const EVAL_DIR: &str = "nav-eval";

/// The default run id of a run started at `t` (the launcher's): its UTC time to the
/// second, `YYYYMMDDThhmmssZ`, as docker/bench names its runs (`date -u
/// +%Y%m%dT%H%M%SZ`); a valid key chunk and folder name that sorts in time order.
pub fn utc_run_id(t: std::time::SystemTime) -> String {
    humantime::format_rfc3339_seconds(t)
        .to_string()
        .chars()
        .filter(|c| !matches!(c, '-' | ':'))
        .collect()
}

/// A report folder that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ReportDirError {
    #[error("the scenario file {0:?} has no file name to name its report folder after")]
    Stem(PathBuf),
    #[error("run id {0:?} cannot name a report folder (\".\" and \"..\" are refused)")]
    RunId(String),
    #[error(
        "{root}: the folders {stem}/{run_id} to {stem}/{run_id}-{MAX_RUNS_PER_ID} all hold reports; \
         choose another run id"
    )]
    Full {
        root: PathBuf,
        stem: String,
        run_id: String,
    },
    #[error("report folder {dir} is not writable{who}: {source}{hint}")]
    NotWritable {
        dir: PathBuf,
        who: String,
        source: io::Error,
        hint: &'static str,
    },
}

/// The folder of one run under `root`: `root/<scenario file stem>/<run id>`, or
/// `<run id>-2`, `-3`, ... when that already holds a report (nav-client's or
/// nav-eval's): never overwritten. nav-client and nav-eval of one run both choose
/// before either writes a report, so they choose the same folder.
pub fn per_run(root: &Path, scenario: &Path, run_id: &str) -> Result<PathBuf, ReportDirError> {
    let stem = scenario
        .file_stem()
        .and_then(|s| s.to_str())
        .filter(|s| !s.is_empty() && *s != "." && *s != "..")
        .ok_or_else(|| ReportDirError::Stem(scenario.to_path_buf()))?;
    // Key chunks (the run id is one) never hold '/', so only these two could leave the
    // scenario's folder.
    if run_id.is_empty() || run_id == "." || run_id == ".." || run_id.contains('/') {
        return Err(ReportDirError::RunId(run_id.to_string()));
    }
    let base = root.join(stem);
    for n in 1..=MAX_RUNS_PER_ID {
        let name = if n == 1 {
            run_id.to_string()
        } else {
            format!("{run_id}-{n}")
        };
        let dir = base.join(name);
        if !holds_report(&dir) {
            return Ok(dir);
        }
    }
    Err(ReportDirError::Full {
        root: root.to_path_buf(),
        stem: stem.to_string(),
        run_id: run_id.to_string(),
    })
}

/// Whether a run's folder holds a report: nav-client's `report.json`, or one of
/// nav-eval's `EVAL_DIR/<algorithm>/report.json`. Empty folders (those that
/// [`ensure_writable`] created, or a run that failed before its report) do not count.
fn holds_report(dir: &Path) -> bool {
    if dir.join("report.json").exists() {
        return true;
    }
    let Ok(algorithms) = std::fs::read_dir(dir.join(EVAL_DIR)) else {
        return false;
    };
    algorithms
        .flatten()
        .any(|a| a.path().join("report.json").exists())
}

/// Creates `dir` if needed and proves it writable by creating and removing a file in
/// it, before any work is done.
pub fn ensure_writable(dir: &Path) -> Result<(), ReportDirError> {
    let probe = dir.join(format!(".sinsbench-write-probe-{}", std::process::id()));
    let result = std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&probe, b"probe"))
        .and_then(|()| std::fs::remove_file(&probe));
    result.map_err(|source| {
        let in_container = Path::new("/.dockerenv").exists();
        ReportDirError::NotWritable {
            dir: dir.to_path_buf(),
            who: current_uid().map_or(String::new(), |(u, g)| format!(" by uid {u}, gid {g}")),
            source,
            hint: if in_container {
                " (in a container: the host folder must exist and be writable by the \
                 containers' user before the run; `docker/bench run` does both, or \
                 `mkdir -p reports` and set SINSBENCH_USER=$(id -u):$(id -g); \
                 docs/deployment.md)"
            } else {
                ""
            },
        }
    })
}

/// The process's real uid and gid, from /proc (Linux); None elsewhere.
fn current_uid() -> Option<(u32, u32)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| -> Option<u32> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        line[name.len()..].split_whitespace().next()?.parse().ok()
    };
    Some((field("Uid:")?, field("Gid:")?))
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_default_run_id_is_the_utc_time_as_docker_bench_writes_it() {
        // 2026-12-24 21:35:14 UTC is 1 798 148 114 s after the epoch (`date -u -d
        // @1798148114`).
        let t = std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_798_148_114);
        assert_eq!(super::utc_run_id(t), "20261224T213514Z");
        assert_eq!(super::utc_run_id(std::time::UNIX_EPOCH), "19700101T000000Z");
    }

    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "sinsbench-report-dir-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn each_scenario_and_run_gets_its_own_folder_and_none_is_overwritten() {
        let root = temp("per-run");
        let sc = Path::new("/somewhere/scenarios/fig2_roll_north.toml");
        let first = per_run(&root, sc, "default").unwrap();
        assert_eq!(first, root.join("fig2_roll_north").join("default"));
        ensure_writable(&first).unwrap();
        // An empty folder (a run that failed before its report) is reused...
        assert_eq!(per_run(&root, sc, "default").unwrap(), first);
        // ...one with a report is not.
        std::fs::write(first.join("report.json"), "{}").unwrap();
        let second = per_run(&root, sc, "default").unwrap();
        assert_eq!(second, root.join("fig2_roll_north").join("default-2"));
        std::fs::create_dir_all(&second).unwrap();
        std::fs::write(second.join("report.json"), "{}").unwrap();
        assert_eq!(
            per_run(&root, sc, "default").unwrap(),
            root.join("fig2_roll_north").join("default-3")
        );
        // nav-eval's folder counts once it holds a report.
        let third = per_run(&root, sc, "default").unwrap();
        ensure_writable(&third.join(EVAL_DIR)).unwrap();
        assert_eq!(per_run(&root, sc, "default").unwrap(), third);
        std::fs::create_dir_all(third.join(EVAL_DIR).join("py-sins")).unwrap();
        std::fs::write(third.join(EVAL_DIR).join("py-sins/report.json"), "{}").unwrap();
        assert_eq!(
            per_run(&root, sc, "default").unwrap(),
            root.join("fig2_roll_north").join("default-4")
        );
        // Another scenario or run id has its own folder.
        assert_eq!(
            per_run(&root, Path::new("rocking_psi45.toml"), "default").unwrap(),
            root.join("rocking_psi45").join("default")
        );
        assert_eq!(
            per_run(&root, sc, "r7").unwrap(),
            root.join("fig2_roll_north").join("r7")
        );
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn run_ids_that_would_leave_the_scenario_folder_are_refused() {
        let root = temp("refused");
        for bad in ["", ".", "..", "a/b"] {
            let e = per_run(&root, Path::new("s.toml"), bad).unwrap_err();
            assert!(matches!(e, ReportDirError::RunId(_)), "{bad:?}: {e}");
        }
        let e = per_run(&root, Path::new("/"), "x").unwrap_err();
        assert!(e.to_string().contains("no file name"), "{e}");
    }

    #[test]
    fn a_folder_that_cannot_be_written_is_named_before_any_work() {
        // A regular file where the folder should be: creating it fails for any user,
        // root included (a permission test would pass under root).
        let root = temp("unwritable");
        std::fs::create_dir_all(&root).unwrap();
        let file = root.join("taken");
        std::fs::write(&file, "not a folder").unwrap();
        let e = ensure_writable(&file.join("run")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("taken/run") && msg.contains("not writable"),
            "{msg}"
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
