//! A minimal subscriber to a sinsbench run, to copy as the start of your own consumer:
//! it prints the plan, the IMU batches, the truth, every algorithm's solutions and the
//! end-of-run messages of one run. Keys come from `sinsbench_bus::Keys` (the one place
//! that builds them); messages are decoded with the `sinsbench_proto::v1` types
//! generated from `proto/proto/sinsbench/v1/*.proto`. See docs/protocol.md.
//!
//! ```text
//! example-subscriber scenarios/fig2_roll_north.toml --connect tcp/127.0.0.1:7447 --until-end
//! ```
use anyhow::Result;
use clap::Parser;
use prost::Message;
use sinsbench_bus::{BusArgs, keys};
use sinsbench_proto::v1;
use std::path::PathBuf;

#[derive(Parser)]
#[command(about = "Print the streams of one sinsbench run")]
struct Cli {
    /// Scenario file: not read; accepted so that the same command line as the services
    /// works (the run id and prefix come from the flags).
    #[arg()]
    scenario: Option<PathBuf>,
    /// Print every Nth IMU batch and truth message (the others are counted).
    #[arg(long, default_value_t = 10)]
    every: u64,
    /// Exit once the IMU's end-of-run has arrived (and, after it, half a second of
    /// quiet), instead of running until Ctrl-C.
    #[arg(long)]
    until_end: bool,
    #[command(flatten)]
    bus: BusArgs,
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    let k = cli.bus.keys()?;
    let session = cli.bus.open().await?;
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let plan = session.declare_subscriber(k.plan()).await.map_err(z)?;
    let batches = session.declare_subscriber(k.imu_batch()).await.map_err(z)?;
    let truth = session.declare_subscriber(k.truth()).await.map_err(z)?;
    let solutions = session
        .declare_subscriber(k.nav_solution_all())
        .await
        .map_err(z)?;
    let imu_end = session
        .declare_subscriber(k.end_of_run(keys::IMU))
        .await
        .map_err(z)?;
    // Subscribed: say so with a liveliness token, so that a table told to wait for us
    // (`[run] wait_for = ["example-subscriber"]`) does not announce its plan before.
    let _alive = session
        .liveliness()
        .declare_token(k.alive("example-subscriber"))
        .await
        .map_err(z)?;
    println!("listening on {}/{}/...", k.prefix(), k.run_id());
    let (mut n_batches, mut n_truth, mut n_solutions) = (0u64, 0u64, 0u64);
    let mut ended = false;
    loop {
        let quiet = tokio::time::sleep(std::time::Duration::from_millis(500));
        tokio::select! {
            s = plan.recv_async() => {
                let Ok(s) = s else { break };
                match v1::TablePlan::decode(&*s.payload().to_bytes()) {
                    Ok(p) => println!(
                        "plan rev {}: {} segments, tail {} s, truth at {} Hz, open {}",
                        p.revision, p.segments.len(), p.tail_s, p.truth_rate_hz, p.open
                    ),
                    Err(e) => println!("plan: not a TablePlan ({e})"),
                }
            }
            s = batches.recv_async() => {
                let Ok(s) = s else { break };
                n_batches += 1;
                match v1::ImuBatch::decode(&*s.payload().to_bytes()) {
                    Ok(b) if b.seq % cli.every == 0 => println!(
                        "imu seq {}: samples {}..{} at {} Hz, t_first {} ns, dtheta[0] {:?}, dv[0] {:?}",
                        b.seq, b.first_index, b.first_index + u64::from(b.count) - 1,
                        b.sample_rate_hz, b.t_first_ns,
                        b.dtheta_body_rad.get(..3), b.dv_body_mps.get(..3)
                    ),
                    Ok(_) => {}
                    Err(e) => println!("imu: not an ImuBatch ({e})"),
                }
            }
            s = truth.recv_async() => {
                let Ok(s) = s else { break };
                n_truth += 1;
                if let Ok(t) = v1::TruthState::decode(&*s.payload().to_bytes())
                    && (n_truth - 1) % cli.every == 0
                {
                    println!("truth t {} ns: angles {:?} rad", t.t_ns, t.axis_angle_rad);
                }
            }
            s = solutions.recv_async() => {
                let Ok(s) = s else { break };
                n_solutions += 1;
                if let Ok(m) = v1::NavSolution::decode(&*s.payload().to_bytes())
                    && (n_solutions - 1) % (cli.every * 100) == 0
                {
                    let v = m.vel_enu_mps.unwrap_or_default();
                    println!(
                        "solution {} sample {}: vel ENU [{:+.6e}, {:+.6e}, {:+.6e}] m/s",
                        m.algorithm, m.sample_index, v.x, v.y, v.z
                    );
                }
            }
            s = imu_end.recv_async() => {
                let Ok(s) = s else { break };
                if let Ok(e) = v1::EndOfRun::decode(&*s.payload().to_bytes()) {
                    println!(
                        "imu end: last sample {}, {} batches, {}",
                        e.last_sample_index, e.batches, e.reason
                    );
                    ended = true;
                }
            }
            _ = quiet, if ended && cli.until_end => break,
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    println!("received {n_batches} IMU batches, {n_truth} truth messages, {n_solutions} solutions");
    session.close().await.map_err(z)?;
    Ok(())
}
