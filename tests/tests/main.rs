//! Every integration test of the workspace in one test binary: one link of zenoh and the
//! services' libraries instead of one per file. Each module is one subject (the file of
//! the same name); the service binaries they run are built once, by
//! `sinsbench_tests::bin_dir`.

mod architecture;
mod bench_log;
mod bus;
mod campaign_k8s;
mod command_mode;
mod design;
mod docker;
mod e2e;
mod evaluator;
mod experiments;
mod fixtures;
mod hostile;
mod imu_samples;
mod live_view;
mod misalignment;
mod navigation;
mod perf_report;
mod physics_doc;
mod precession_resonance;
mod python_client;
mod record_replay;
mod recorder_view;
mod report_folders;
mod resume;
mod ros2_imu;
mod scenarios_parse;
mod slurm;
mod table_truth;
mod zenoh_auth;
