//! `sinsbench-record`: records every stream of a run (plan, truth, IMU batches,
//! solutions, reports, status, end-of-run messages) into an MCAP file with the protobuf
//! schemas embedded; Foxglove and the `mcap` tools open it. List `recorder` in the
//! scenario's `[run] wait_for` so that the table does not start before it.
fn main() -> std::process::ExitCode {
    sinsbench_record::record_main::main()
}
