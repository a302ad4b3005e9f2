//! Any text as a scenario file: parsing and validating every section never panics and
//! never runs long; a scenario that validates has a bounded plan and a valid IMU.
use sinsbench_motion::plan::MAX_PLAN_DURATION_S;

/// The target: one input as libFuzzer gives it.
pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(sc) = sinsbench_scenario::Scenario::parse("fuzz.toml", text) else {
        return;
    };
    if let Ok((plan, imu, _nav)) = sc.check() {
        assert!(plan.duration_s() <= MAX_PLAN_DURATION_S);
        if let Some(p) = imu {
            assert!(p.rate_hz >= 1);
        }
    }
}
