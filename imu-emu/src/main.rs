//! `imu-emu`: the IMU emulator. Serves the IMU over Zenoh (the default): takes the
//! table's announced plan and publishes delayed samples in numbered batches; or with
//! `--csv` generates a scenario's samples offline.
use anyhow::{Context, Result};
use clap::Parser;
use sinsbench_bus::BusArgs;
use sinsbench_imu::{ImuParams, generator::Imu};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    version,
    about = "IMU emulator: exact delayed samples over Zenoh, or as CSV"
)]
struct Cli {
    /// Scenario file (TOML with [imu] and optional [run]; [site], [table] and [plan]
    /// are used offline with --csv).
    scenario: PathBuf,
    /// Generate the samples offline into this CSV file ("-" for stdout) instead of
    /// serving them over Zenoh.
    #[arg(long)]
    csv: Option<String>,
    /// Also publish every sample as ROS 2 `sensor_msgs/msg/Imu` on this topic, as
    /// `rmw_zenoh` does, for ROS 2 nodes on the same Zenoh network
    /// (docs/protocol.md#ros2), e.g. `/sinsbench/imu`.
    #[arg(long, value_name = "TOPIC")]
    ros2_topic: Option<String>,
    /// The ROS 2 domain of --ros2-topic (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    ros2_domain_id: Option<u32>,
    /// The ROS 2 node name our publisher appears under.
    #[arg(long, default_value = "sinsbench_imu_emu")]
    ros2_node: String,
    #[command(flatten)]
    bus: BusArgs,
}

/// The ROS 2 topic the flags ask for, validated.
fn ros2_topic(cli: &Cli) -> Result<Option<sinsbench_proto::ros2::Ros2Topic>> {
    let Some(topic) = &cli.ros2_topic else {
        return Ok(None);
    };
    let env = std::env::var("ROS_DOMAIN_ID").ok();
    let domain = sinsbench_proto::ros2::resolve_domain_id(cli.ros2_domain_id, env.as_deref())?;
    Ok(Some(
        sinsbench_proto::ros2::Ros2Topic::new(domain, topic, &cli.ros2_node)
            .context("--ros2-topic")?,
    ))
}

/// The scenario's samples as the IMU log `nav-log` reads (bench_log's format: plan
/// time in s, then the increments or the rates in body axes), to a file or stdout.
fn write_csv(
    plan: Arc<sinsbench_motion::Plan>,
    params: ImuParams,
    tail_s: f64,
    dest: &str,
) -> Result<()> {
    let form = params.form;
    let rate_hz = params.rate_hz;
    let mut imu = Imu::new(plan.clone(), params);
    let last = imu.last_index_at(plan.duration_s() + tail_s);
    let out: Box<dyn Write> = if dest == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(std::fs::File::create(dest).with_context(|| format!("cannot create {dest}"))?)
    };
    let mut out = BufWriter::new(out);
    let about = format!("sinsbench IMU log: {rate_hz} Hz, emulated by imu-emu");
    let n = sinsbench_nav::bench_log::write_imu_log(&mut out, &mut imu, last, form, 0.0, &about)
        .with_context(|| format!("cannot write {dest}"))?;
    out.flush()?;
    eprintln!("imu-emu: {n} samples written");
    Ok(())
}

async fn serve(
    cli: &Cli,
    params: ImuParams,
    scenario: &sinsbench_scenario::Scenario,
    session: zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> Result<bool> {
    let ros2 = ros2_topic(cli)?.map(|t| (t, imu_emu::service::ros2_gid(&session)));
    let run = &scenario.run;
    let cfg = imu_emu::service::ImuConfig {
        params,
        keys: cli.bus.keys()?,
        batch_samples: run.batch_samples,
        ready_timeout_s: run.ready_timeout_s,
        consumers: run.consumers().map(String::from).collect(),
        ros2,
        zid: session.zid().to_string(),
        expected: sinsbench_cores::expected_plan(scenario)?,
        flow_window_bytes: cli.bus.flow_window_bytes()?,
    };
    let outcome = imu_emu::service::run(cfg, &session, shutdown).await?;
    eprintln!(
        "imu-emu: {} samples in {} batches{}",
        outcome.samples,
        outcome.batches,
        if outcome.interrupted {
            " (interrupted)"
        } else {
            ""
        }
    );
    Ok(!outcome.interrupted)
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let loaded =
        sinsbench_scenario::Scenario::load(&cli.scenario).and_then(|sc| Ok((sc.imu_params()?, sc)));
    let (params, scenario) = match loaded {
        Ok(x) => x,
        Err(e) => return sinsbench_bus::exit_code("imu-emu", Err(e.into())),
    };
    match &cli.csv {
        Some(dest) => sinsbench_bus::exit_code(
            "imu-emu",
            scenario
                .plan()
                .map_err(anyhow::Error::from)
                .and_then(|plan| write_csv(Arc::new(plan), params, scenario.run.tail_s, dest))
                .map(|()| true),
        ),
        None => sinsbench_bus::serve("imu-emu", &cli.bus, |session, shutdown| {
            serve(&cli, params, &scenario, session, shutdown)
        }),
    }
}
