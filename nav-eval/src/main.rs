//! `nav-eval`: scores the navigation solutions that one or more algorithms publish on
//! `{prefix}/{run_id}/nav/{algorithm}/solution` against the table's truth, and writes
//! `<report-dir>/<algorithm>/report.json` and `series.csv` for each (the same report as
//! nav-client's, with a `solution` block). Exit code 0 when every algorithm's run is
//! ok, 1 when one is not, 2 when the run could not be scored.
fn main() -> std::process::ExitCode {
    nav_eval::program::main()
}
