//! `sinsbench-replay`: publishes a recording's table and IMU streams into the loop in
//! place of table-sim and imu-emu, byte for byte, at full speed (default) or as
//! recorded (`--realtime`). Start the navigator (or nav-eval) with the same scenario and
//! run id; the replay waits for it.
fn main() -> std::process::ExitCode {
    sinsbench_record::replay_main::main()
}
