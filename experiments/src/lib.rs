//! The paper's bench experiments run through the real services (`table-sim`, `imu-emu`,
//! `nav-client` over Zenoh), with sweeps, delay estimation, compensation, figures and
//! the generated page `docs/experiments.md`.
//!
//! - [`scenario`]: scenario files written as a user writes them.
//! - [`sweep`]: many runs in parallel, each on its own key prefix and run id.
//! - [`campaign`]: a campaign spec run whole, or as cluster tasks merged by `collect`.
//! - [`exps`]: the experiments; [`page`]: the markdown page; [`plot`]: the figures.
//! - [`program`]: the `sinsbench-experiments` command line (its binary is one call).

pub mod campaign;
pub mod exps;
pub mod page;
pub mod plot;
pub mod program;
pub mod report;
pub mod scenario;
pub mod sweep;
