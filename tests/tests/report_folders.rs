//! Where reports go (docs/deployment.md#reports), through the real binaries: one folder
//! per scenario and run, never overwritten, and an unwritable folder refused before
//! the run starts rather than after it has finished.

use sinsbench_tests::{bin_dir, report, root, temp_dir, wait_bounded};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn an_unwritable_report_folder_stops_nav_client_and_nav_eval_before_the_run() {
    // A regular file where the report folder should be: no user, root included, can
    // create a folder there. Both services wait up to the scenario's ready timeout (30 s)
    // for a run; they must refuse at once (exit 2, the folder named) instead.
    let dir = temp_dir("report-folders-unwritable");
    let blocker = dir.join("not-a-folder");
    std::fs::write(&blocker, "a file").unwrap();
    let scenario = root().join("scenarios/fig2_roll_north.toml");
    for (program, extra) in [
        ("nav-client", vec![]),
        ("nav-eval", vec!["--algorithm", "x"]),
    ] {
        for flag in ["--report-dir", "--report-root"] {
            let t0 = Instant::now();
            let mut child = Command::new(bin_dir().join(program))
                .arg(&scenario)
                .args(&extra)
                .arg(flag)
                .arg(blocker.join("run"))
                .args(["--listen", "tcp/127.0.0.1:0"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let status = wait_bounded(&mut child, Duration::from_secs(20));
            let mut err = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
            assert_eq!(status.code(), Some(2), "{program} {flag}: {err}");
            assert!(
                err.contains("not-a-folder/run") && err.contains("not writable"),
                "{program} {flag}: {err}"
            );
            // Well before the 30 s ready timeout: it never waited for a run.
            assert!(t0.elapsed() < Duration::from_secs(10), "{program} {flag}");
        }
    }
}

#[test]
fn each_run_of_a_scenario_gets_its_own_folder_and_no_report_is_overwritten() {
    // Two in-process runs of one scenario under one --report-root: the first report
    // lands in <root>/<stem>/in-process/, the second in in-process-2/, the first intact.
    let dir = temp_dir("report-folders-per-run");
    let scenario = root().join("scenarios/fig2_roll_north.toml");
    let run = || {
        let out = Command::new(bin_dir().join("nav-client"))
            .arg(&scenario)
            .arg("--in-process")
            .arg("--report-root")
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let first = run();
    let a = dir.join("fig2_roll_north/in-process");
    let before = std::fs::read(a.join("report.json")).unwrap();
    assert!(first.contains("verdict ok"), "{first}");
    let second = run();
    let b = dir.join("fig2_roll_north/in-process-2");
    assert!(second.contains(&b.display().to_string()), "{second}");
    assert_eq!(std::fs::read(a.join("report.json")).unwrap(), before);
    assert_eq!(report(&b)["status"]["ok"], true);
}
