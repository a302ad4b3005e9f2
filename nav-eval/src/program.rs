//! The `nav-eval` program (its binary calls [`main`]).
use anyhow::{Context, Result};
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::path::PathBuf;
use std::process::ExitCode;

/// `nav-eval`'s flags.
#[derive(Parser)]
#[command(
    version,
    about = "Score the navigation solutions published by any algorithm against the table's truth"
)]
struct Cli {
    /// Scenario file (TOML; `[nav]` gives the scoring options: linear model, drift
    /// window; `[run]` the timeouts and the series decimation).
    scenario: PathBuf,
    /// An algorithm to score (repeatable): its name in the solution key.
    #[arg(
        long = "algorithm",
        required_unless_present = "ros2_odometry",
        value_parser = sinsbench_bus::session::algorithm_name
    )]
    algorithms: Vec<String>,
    /// Also score a ROS 2 navigator from its `nav_msgs/msg/Odometry` on this topic, as
    /// `rmw_zenoh` publishes it (repeatable; docs/protocol.md#ros2), e.g.
    /// `/ekf/odom`. Its report is named `ros2` and the topic's tokens joined by `_`
    /// (`ros2_ekf_odom`).
    #[arg(long = "ros2-odometry", value_name = "TOPIC")]
    ros2_odometry: Vec<String>,
    /// The ROS 2 domain of --ros2-odometry (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    ros2_domain_id: Option<u32>,
    /// The frame an Odometry's pose must be in (`header.frame_id`): the local
    /// east-north-up frame at the table's site.
    #[arg(long, default_value = "enu")]
    ros2_world_frame: String,
    /// The frame an Odometry's twist must be in (`child_frame_id`): the IMU's axes.
    #[arg(long, default_value = "imu")]
    ros2_body_frame: String,
    /// Directory under which each algorithm's report goes (`<dir>/<algorithm>/`).
    #[arg(long, default_value = "reports", conflicts_with = "report_root")]
    report_dir: PathBuf,
    /// One folder per scenario and run under ROOT instead, shared with nav-client's
    /// `--report-root`: each algorithm's report goes to ROOT/<scenario file
    /// stem>/<run id>/nav-eval/<algorithm>/. Checked writable before the run starts.
    #[arg(long, value_name = "ROOT")]
    report_root: Option<PathBuf>,
    /// Realtime: count a solution that arrives more than this many seconds after its
    /// sample's nominal time as late (a late solution fails the algorithm's run).
    #[arg(long, value_parser = positive_seconds)]
    max_lag_s: Option<f64>,
    #[command(flatten)]
    bus: BusArgs,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{s:?}: must be a number of seconds > 0")),
    }
}

/// The folder under which each algorithm's report goes, created and proven writable
/// before the run starts.
fn report_dir(cli: &Cli, scenario: &std::path::Path) -> Result<PathBuf> {
    use sinsbench_nav::report_dir::{EVAL_DIR, ensure_writable, per_run};
    let dir = match &cli.report_root {
        Some(root) => per_run(root, scenario, &cli.bus.run_id)?.join(EVAL_DIR),
        None => cli.report_dir.clone(),
    };
    ensure_writable(&dir)?;
    Ok(dir)
}

/// The ROS 2 topics the flags ask for, validated (at most
/// [`crate::service::MAX_ROS2_TOPICS`]).
fn ros2_sources(cli: &Cli) -> Result<Vec<crate::service::Ros2Odometry>> {
    use crate::service::{MAX_ROS2_TOPICS, Ros2Odometry};
    if cli.ros2_odometry.len() > MAX_ROS2_TOPICS {
        anyhow::bail!(
            "--ros2-odometry given {} times: at most {MAX_ROS2_TOPICS}",
            cli.ros2_odometry.len()
        );
    }
    let env = std::env::var("ROS_DOMAIN_ID").ok();
    let domain = sinsbench_proto::ros2::resolve_domain_id(cli.ros2_domain_id, env.as_deref())?;
    let frames = sinsbench_nav::solution::OdometryFrames {
        world_frame: cli.ros2_world_frame.clone(),
        body_frame: cli.ros2_body_frame.clone(),
    };
    cli.ros2_odometry
        .iter()
        .map(|t| {
            let topic = sinsbench_proto::ros2::Ros2Topic::new(domain, t, "sinsbench_nav_eval")
                .with_context(|| format!("--ros2-odometry {t}"))?;
            let algorithm = Ros2Odometry::algorithm_of(&topic);
            sinsbench_bus::session::algorithm_name(&algorithm)
                .map_err(|e| anyhow::anyhow!("--ros2-odometry {t}: {e}"))?;
            Ok(Ros2Odometry {
                topic,
                algorithm,
                frames: frames.clone(),
            })
        })
        .collect()
}

/// `nav-eval`'s whole program: compiled here once, so the binary is only its call (a
/// binary would otherwise compile all the zenoh and tokio code its run instantiates).
pub fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let ros2 = match ros2_sources(&cli) {
        Ok(r) => r,
        Err(e) => return sinsbench_bus::exit_code("nav-eval", Err(e)),
    };
    let mut algorithms = cli.algorithms.clone();
    algorithms.extend(ros2.iter().map(|r| r.algorithm.clone()));
    let mut seen = std::collections::HashSet::new();
    if let Some(dup) = algorithms.iter().find(|a| !seen.insert(*a)) {
        eprintln!("nav-eval: algorithm {dup} named twice (--algorithm or --ros2-odometry)");
        return ExitCode::from(2);
    }
    let loaded = sinsbench_scenario::Scenario::load(&cli.scenario)
        .and_then(|sc| Ok((sc.nav_options()?, sc)));
    let (opts, scenario) = match loaded {
        Ok(x) => x,
        Err(e) => return sinsbench_bus::exit_code("nav-eval", Err(e.into())),
    };
    let report_dir = match report_dir(&cli, std::path::Path::new(&scenario.path)) {
        Ok(d) => d,
        Err(e) => return sinsbench_bus::exit_code("nav-eval", Err(e)),
    };
    let keys = match cli.bus.keys() {
        Ok(k) => k,
        Err(e) => return sinsbench_bus::exit_code("nav-eval", Err(e.into())),
    };
    let expected = match sinsbench_cores::expected_plan(&scenario) {
        Ok(e) => e,
        Err(e) => return sinsbench_bus::exit_code("nav-eval", Err(e.into())),
    };
    let cfg = crate::service::EvalConfig {
        expected,
        opts,
        keys,
        algorithms,
        ros2_odometry: ros2,
        scenario: scenario.path.clone(),
        ready_timeout_s: scenario.run.ready_timeout_s,
        silence_timeout_s: scenario.run.silence_timeout_s,
        max_lag_s: cli.max_lag_s,
    };
    sinsbench_bus::serve("nav-eval", &cli.bus, |session, shutdown| {
        serve(cfg, &report_dir, session, shutdown)
    })
}

/// The evaluator over Zenoh: the core under the driver, then each algorithm's report
/// written (and said when the reports could not also be published).
async fn serve(
    cfg: crate::service::EvalConfig,
    report_dir: &std::path::Path,
    session: zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> Result<bool> {
    let out = crate::service::run(cfg, &session, shutdown).await?;
    let mut ok = true;
    for e in &out.evaluations {
        ok &= write_evaluation(e, report_dir)?;
    }
    // Written whole, but not on the wire: the reports' readers there did not get them.
    if let Some(e) = &out.publish_error {
        anyhow::bail!("the reports are written, but {e}");
    }
    Ok(ok)
}

/// One algorithm's summary on stderr and its report files; whether it is ok.
fn write_evaluation(e: &crate::service::Evaluation, report_dir: &std::path::Path) -> Result<bool> {
    let r = &e.report;
    let s = r
        .solution
        .as_ref()
        .context("an evaluator report has a solution block")?;
    let f = &r.final_errors;
    eprintln!(
        "nav-eval: {}: {} solutions scored of {}, skipped {}, refused {}, lag max {} samples; {}",
        r.algorithm,
        s.scored,
        s.expected_last_index,
        s.skipped,
        s.bad_values,
        s.lag_samples_max,
        r.status.reason
    );
    eprintln!(
        "nav-eval: {}: final t = {:.3} s, vel err ENU [{:+.6e}, {:+.6e}, {:+.6e}] m/s",
        r.algorithm, f.t_s, f.vel_err_enu_mps[0], f.vel_err_enu_mps[1], f.vel_err_enu_mps[2]
    );
    let dir = report_dir.join(&r.algorithm);
    let (json, _) = sinsbench_nav::report::write_report_files(&dir, r, &e.series)
        .context("cannot write the report")?;
    eprintln!("nav-eval: wrote {}", json.display());
    Ok(r.status.ok)
}
