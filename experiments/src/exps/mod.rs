//! The paper's bench experiments (docs/physics.md), each run through the real services,
//! with the delays estimated from the navigation errors and fed back to the navigation
//! client (compensation). Every experiment has a full size (for the figures in
//! `docs/experiments.md`) and a reduced size (for the tests). One file per experiment;
//! what they share is here.

use crate::plot::{Chart, Curve, Style, save};
use crate::report::*;
use crate::scenario::{Axis, Scenario, site_gravity_mps2};
use crate::sweep::{RunOutput, RunSpec, SweepOptions, run_sweep, write_table};
use anyhow::{Context, Result};
use sinsbench_nav::predictions::{
    heading_drift_from_nu_up, rocking_mean_nu_up, rocking_mean_nu_up_small, unequal_delay_east_step,
};
use std::f64::consts::{PI, TAU};
use std::path::PathBuf;
use std::time::Instant;

mod bench_log_fit;
mod designed_plan;
mod gyro_vs_accel;
mod model_fit;
mod precession;
mod rocking;
mod roll_staircase;
mod three_roll;
mod unequal_delays;
use bench_log_fit::*;
use designed_plan::*;
use gyro_vs_accel::*;
use model_fit::*;
use precession::*;
use rocking::*;
use roll_staircase::*;
use three_roll::*;
use unequal_delays::*;

/// Where an experiment writes and how big it is.
#[derive(Clone, Debug)]
pub struct Ctx {
    pub sweep: SweepOptions,
    pub fig_dir: PathBuf,
    pub reduced: bool,
}

/// The experiments, in the order of the page docs/experiments.md.
pub const ALL: [&str; 9] = [
    "roll_staircase",
    "unequal_delays",
    "gyro_vs_accel",
    "three_roll",
    "model_fit",
    "rocking",
    "precession",
    "bench_log",
    "designed_plan",
];

/// Runs experiment `id`.
pub async fn run(ctx: &Ctx, id: &str) -> Result<Outcome> {
    let t0 = Instant::now();
    let mut o = match id {
        "roll_staircase" => roll_staircase(ctx).await,
        "unequal_delays" => unequal_delays(ctx).await,
        "gyro_vs_accel" => gyro_vs_accel(ctx).await,
        "three_roll" => three_roll(ctx).await,
        "model_fit" => model_fit(ctx).await,
        "rocking" => rocking(ctx).await,
        "precession" => precession(ctx).await,
        "bench_log" => bench_log(ctx).await,
        "designed_plan" => designed_plan(ctx).await,
        other => anyhow::bail!("unknown experiment {other:?}; known: {ALL:?}"),
    }
    .with_context(|| format!("experiment {id}"))?;
    o.wall_s = t0.elapsed().as_secs_f64();
    Ok(o)
}

/// Runs `specs` in the experiment's own folder; every run must end ok (a failed run is
/// an error naming it and its reason, never a silently missing point).
async fn sweep(ctx: &Ctx, id: &str, specs: Vec<RunSpec>) -> Result<Vec<RunOutput>> {
    let mut opts = ctx.sweep.clone();
    opts.out = ctx.sweep.out.join(id);
    let runs = run_sweep(&opts, &specs).await?;
    write_table(&opts.out, &runs)?;
    for r in &runs {
        anyhow::ensure!(r.ok, "run {} failed: {}", r.name, r.report.status.reason);
    }
    Ok(runs)
}

fn spec(name: &str, s: &Scenario) -> RunSpec {
    RunSpec {
        name: name.into(),
        toml: s.toml(),
    }
}

fn fig(ctx: &Ctx, o: &mut Outcome, stem: &str, caption: &str, chart: &Chart) -> Result<()> {
    std::fs::create_dir_all(&ctx.fig_dir)?;
    save(chart, &ctx.fig_dir.join(stem))?;
    o.figures.push((stem.to_string(), caption.to_string()));
    Ok(())
}

/// (t, column) pairs of a run's series.
fn series_xy(r: &RunOutput, col: &str, scale: f64) -> Result<Vec<(f64, f64)>> {
    let s = r.series()?;
    let t = s.column("t_s")?;
    let y = s.column(col)?;
    Ok(t.into_iter()
        .zip(y)
        .filter(|(_, y)| y.is_finite())
        .map(|(t, y)| (t, y * scale))
        .collect())
}

const MS: i64 = 1_000_000;

/// The closed form's tolerance for a roll step, shared by the roll experiments.
const ROLL_TOL: f64 = 1e-3;
const ROLL_WHY: &str = "docs/physics.md#roll-step and #unequal-delays. 0.1%: the closed form leaves out the Schuler and Earth-rate coupling during the ~13 s roll, measured at 5e-5 relative in tests/tests/navigation.rs; the integration floor is 7e-9 m/s per turn";

// ---------------------------------------------------------------- 1. Fig. 2 staircase
