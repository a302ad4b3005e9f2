//! The `nav-eval` service: its Zenoh shell (`service::run(config, session, shutdown)`), on top
//! of `sinsbench-bus` and the science crates.

pub mod program;
pub mod service;
