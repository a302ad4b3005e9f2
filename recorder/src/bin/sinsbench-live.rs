//! `sinsbench-live`: serves a run live to Foxglove (the WebSocket protocol, Foxglove's
//! own server): open Foxglove, "Open connection", `ws://HOST:PORT`, and the layout
//! `docs/foxglove-layout.json`. It joins the run on the Zenoh network like any other
//! process and never slows it (docs/protocol.md#live-view).
fn main() -> std::process::ExitCode {
    sinsbench_record::live_main::main()
}
