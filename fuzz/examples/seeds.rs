//! Writes seed inputs for the fuzz targets from the shipped scenarios: their plan
//! messages, IMU batches, truth and end-of-run messages, the scenario files
//! themselves, and control commands. `cargo run --example seeds` in `fuzz/` (the seeds
//! go to `fuzz/seeds/<target>/`; run the fuzzers on `corpus/<target> seeds/<target>`).

use prost::Message;
use sinsbench_imu::generator::Imu;
use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
use sinsbench_motion::wire::{plan_to_wire, segment_to_wire, truth_to_wire};
use sinsbench_proto::v1;
use std::path::Path;
use std::sync::Arc;

fn write(target: &str, name: &str, bytes: &[u8]) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("seeds").join(target);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut names: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    names.sort();
    for path in names {
        let stem = path.file_stem().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        write("scenario", &stem, text.as_bytes());
        let sc = sinsbench_scenario::Scenario::parse(&stem, &text).unwrap();
        let Ok(plan) = sc.plan() else { continue };
        if plan.segments.is_empty() {
            continue;
        }
        let plan = Arc::new(plan);
        let mut m = plan_to_wire(&plan);
        m.truth_rate_hz = 100.0;
        m.tail_s = 1.0;
        write("wire_plan", &stem, &m.encode_to_vec());
        write("wire_messages", &format!("{stem}-truth"), &truth_to_wire(&plan, &plan.truth(1.5)).encode_to_vec());
        for (i, _) in plan.segments.iter().enumerate().take(4) {
            let cmd = v1::RunControl {
                command: Some(v1::run_control::Command::RunSegment(segment_to_wire(&plan, i))),
                after_revision: None,
            };
            write("control", &format!("{stem}-{i}"), &cmd.encode_to_vec());
        }
        let Ok(p) = sc.imu_params() else { continue };
        let mut imu = Imu::new(plan.clone(), p.clone());
        let samples: Vec<_> = (0..3).map(|_| imu.next_sample()).collect();
        let header = BatchHeader {
            seq: 0,
            first_index: 1,
            rate_hz: p.rate_hz,
            form: p.form,
            delays: p.delays,
            plan_revision: 0,
        };
        write("wire_batch", &stem, &batch_to_wire(&header, &samples).encode_to_vec());
        let eor = v1::EndOfRun {
            process: "imu-emu".into(),
            last_seq: 9,
            batches: 10,
            last_sample_index: 1000,
            reason: "plan complete".into(),
            ..Default::default()
        };
        write("wire_messages", &format!("{stem}-eor"), &eor.encode_to_vec());
    }
    for (name, c) in [
        ("start", v1::run_control::Command::Start(true)),
        ("stop", v1::run_control::Command::Stop(true)),
        (
            "toml",
            v1::run_control::Command::RunSegmentToml(
                "kind = \"roll\"\naxis = 1\nturns = 1\nrate_deg_s = 30.0".into(),
            ),
        ),
    ] {
        write("control", name, &v1::RunControl {
                command: Some(c),
                after_revision: None,
            }
            .encode_to_vec());
    }
}
