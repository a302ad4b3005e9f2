//! Behaviour is unchanged by construction: every shipped scenario, run in-process (the
//! whole table, IMU and navigator in this process, the same code path as
//! `nav-client --in-process`), gives the report and the series kept under
//! `tests/fixtures/in-process/<scenario>/`, produced by the code before the crates were
//! restructured. Identical means identical: both files compare equal as text (the JSON
//! is written with the shortest representation that reads back to the same f64, so
//! equal text is equal bits). Only the run id and the
//! wall-clock fields may differ; an in-process run has neither (run id "in-process",
//! no arrival rate), so nothing is masked.

use sinsbench_scenario::Scenario;
use std::path::Path;
use std::sync::Arc;

fn run(name: &str) -> (String, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let rel = format!("scenarios/{name}.toml");
    let mut sc = Scenario::load(&root.join(&rel)).unwrap_or_else(|e| panic!("{e}"));
    // Reports name the scenario as it was given on the command line.
    sc.path = rel;
    let plan = Arc::new(sc.plan().unwrap());
    let id = sinsbench_nav::report::Identity {
        scenario: sc.path.clone(),
        run_id: "in-process".into(),
        algorithm: "sinsbench".into(),
    };
    let (report, series) = sinsbench_nav::run_in_process(
        plan,
        sc.imu_params().unwrap(),
        sc.nav_options().unwrap(),
        sc.tail_s(),
        &id,
    );
    (
        serde_json::to_string_pretty(&report).unwrap(),
        sinsbench_nav::report::series_csv(&series),
    )
}

fn fixture(name: &str) -> (String, String) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/in-process")
        .join(name);
    let json = std::fs::read_to_string(dir.join("report.json")).unwrap();
    let csv = std::fs::read_to_string(dir.join("series.csv")).unwrap();
    (json, csv)
}

#[test]
fn every_shipped_scenario_gives_the_fixture_report_and_series() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "toml").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 10, "shipped scenarios: {names:?}");
    for name in &names {
        let (report, csv) = run(name);
        let (want_report, want_csv) = fixture(name);
        assert_eq!(
            report, want_report,
            "{name}: report.json differs from the fixture"
        );
        assert!(
            csv == want_csv,
            "{name}: series.csv differs from the fixture"
        );
    }
}
