//! Every shipped scenario loads the way every binary loads it (typed sections, plan,
//! IMU and navigation options validated).

use sinsbench_scenario::Scenario;
use std::path::{Path, PathBuf};

fn shipped() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    assert!(
        v.len() >= 3,
        "expected the shipped scenarios in {}",
        dir.display()
    );
    v
}

#[test]
fn every_shipped_scenario_parses() {
    for path in shipped() {
        let sc = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        sc.plan().unwrap_or_else(|e| panic!("{e}"));
        sc.imu_params().unwrap_or_else(|e| panic!("{e}"));
        sc.nav_options().unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn unknown_top_level_sections_are_rejected() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/fig2_roll_north.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = format!("{text}\n[navv]\nx = 1\n");
    let e = Scenario::parse("fig2.toml", &bad).unwrap_err();
    assert!(e.to_string().contains("navv"), "{e}");
}

/// Every shipped campaign spec (campaigns/*.toml but the templates, which are scenarios)
/// expands, each of its runs a valid scenario (docs/deployment.md#campaigns).
#[test]
fn every_shipped_campaign_expands() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../campaigns");
    let mut specs = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        if p.extension().is_none_or(|e| e != "toml") || !text.contains("\ntemplate = ") {
            // A template: a scenario of its own.
            Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            continue;
        }
        let c = sinsbench_scenario::campaign::Campaign::load(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!c.runs.is_empty(), "{}", p.display());
        specs += 1;
    }
    assert!(specs >= 1, "no campaign spec in {}", dir.display());
}
