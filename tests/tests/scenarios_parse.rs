//! Every shipped scenario parses and validates (table, plan and IMU parts).

use std::path::Path;

#[test]
fn every_shipped_scenario_parses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let (bench, others) = table_sim::BenchConfig::from_scenario_toml(&text)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        bench
            .to_plan()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let imu = others
            .get("imu")
            .unwrap_or_else(|| panic!("{}: no [imu]", path.display()));
        imu_emu::ImuConfig::from_toml(&toml::to_string(imu).unwrap())
            .and_then(|c| c.to_params())
            .unwrap_or_else(|e| panic!("{}: [imu]: {e}", path.display()));
        let nav = others
            .get("nav")
            .map(|v| toml::to_string(v).unwrap())
            .unwrap_or_default();
        nav_client::config::NavConfig::from_toml(&nav)
            .and_then(|c| c.to_options())
            .unwrap_or_else(|e| panic!("{}: [nav]: {e}", path.display()));
        n += 1;
    }
    assert!(
        n >= 3,
        "expected the shipped scenarios in {}",
        dir.display()
    );
}

#[test]
fn unknown_top_level_sections_are_rejected() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/fig2_roll_north.toml"),
    )
    .unwrap();
    let bad = format!("{text}\n[navv]\nx = 1\n");
    let e = table_sim::BenchConfig::from_scenario_toml(&bad).unwrap_err();
    assert!(e.to_string().contains("navv"), "{e}");
}
