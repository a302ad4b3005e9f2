//! `table-sim`: for now, loads and checks a scenario's table and plan and prints the
//! segments (the Zenoh service comes with issue #4).
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: table-sim <scenario.toml>");
        return ExitCode::from(2);
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("table-sim: cannot read {path}: {e}");
            return ExitCode::from(2);
        }
    };
    match table_sim::BenchConfig::from_toml(&text).and_then(|c| c.to_plan()) {
        Ok(plan) => {
            for (i, s) in plan.segments.iter().enumerate() {
                println!(
                    "{:>3} {:<14} {:<24} {:>10.3} s .. {:>10.3} s",
                    i + 1,
                    s.kind.name(),
                    s.label,
                    s.start_s,
                    s.end_s()
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("table-sim: {path}: {e}");
            ExitCode::FAILURE
        }
    }
}
