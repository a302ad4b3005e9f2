//! Any sequence of command payloads against a table in command mode: decoding and
//! applying them never panics, a refused command leaves the plan unchanged, and the
//! plan stays within the plan bounds whatever is commanded.
use prost::Message;
use sinsbench_motion::config::BenchConfig;
use sinsbench_motion::control::CommandedPlan;
use sinsbench_motion::plan::{MAX_PLAN_DURATION_S, MAX_SEGMENTS, Plan};
use sinsbench_proto::v1;
use std::sync::{Arc, OnceLock};

const BENCH: &str = r#"
[site]
latitude_deg = 45.0
longitude_deg = 0.0
[table]
[[table.axis]]
direction_enu = [0.0, 0.0, 1.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
range_deg = [-90.0, 90.0]
[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
[[plan.segment]]
kind = "hold"
duration_s = 1.0
"#;

fn loaded() -> &'static Plan {
    static P: OnceLock<Plan> = OnceLock::new();
    P.get_or_init(|| {
        BenchConfig::from_toml(BENCH)
            .and_then(|c| c.to_plan())
            .unwrap()
    })
}

/// The target: one input as libFuzzer gives it, read as the sequence it encodes.
pub fn check(data: &[u8]) {
    let Ok(cmds) = <Vec<(Vec<u8>, Option<u16>)> as arbitrary::Arbitrary>::arbitrary_take_rest(
        arbitrary::Unstructured::new(data),
    ) else {
        return;
    };
    let loaded = loaded();
    let mut run = CommandedPlan {
        plan: Arc::new(Plan::new(loaded.table.clone(), Vec::new()).unwrap()),
        revision: 0,
        open: true,
    };
    for (bytes, now_ds) in cmds.iter().take(64) {
        let Ok(cmd) = v1::RunControl::decode(bytes.as_slice()) else {
            continue;
        };
        let before = run.plan.clone();
        let now_s = now_ds.map(|d| f64::from(d) * 0.1);
        match run.apply(&cmd, loaded, now_s, 0.5) {
            Ok(_) => run.revision += 1,
            Err(_) => assert!(Arc::ptr_eq(&before, &run.plan)),
        }
        assert!(run.plan.segments.len() <= MAX_SEGMENTS);
        assert!(run.plan.duration_s() <= MAX_PLAN_DURATION_S);
    }
}
