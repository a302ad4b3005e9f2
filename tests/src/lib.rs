//! Helpers shared by the integration tests in `tests/`.

use table_sim::{BenchConfig, Plan};

/// A bench at 55.75 N, 37.62 E, 150 m with one axis horizontal North (no limits: an ideal
/// table), the IMU body aligned with ENU at zero angle, and the given plan segments
/// (TOML `[[plan.segment]]` entries).
pub fn north_axis_plan(segments: &str) -> Plan {
    plan_from(&format!(
        r#"
        [site]
        latitude_deg = 55.75
        longitude_deg = 37.62
        height_m = 150.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        {segments}
        "#
    ))
}

/// Parses and validates a `[site]`/`[table]`/`[plan]` TOML text; panics with the error.
pub fn plan_from(toml: &str) -> Plan {
    BenchConfig::from_toml(toml)
        .and_then(|c| c.to_plan())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Like [`plan_from`] but returns the error text.
pub fn plan_error(toml: &str) -> String {
    match BenchConfig::from_toml(toml).and_then(|c| c.to_plan()) {
        Ok(_) => panic!("plan was accepted but should be rejected:\n{toml}"),
        Err(e) => e.to_string(),
    }
}
