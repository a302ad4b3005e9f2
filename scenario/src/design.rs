//! Experiment design (docs/physics.md#experiment-design): from a plan's skeleton (its
//! orientations and rolls), the variants within a time budget and the table's limits,
//! each with the 1σ the model fit would give for an IMU of the scenario's grade, before
//! anything is run. No IO.
//!
//! The knobs: every roll's turns times `m`, every roll's rate (and acceleration) at a
//! fraction of its axis's limits, every hold's length, and the whole skeleton repeated
//! as often as the budget allows. A variant's information is the model fit's over a
//! record without errors ([`sinsbench_nav::estimator::predict`]); the variants are
//! ranked by the delays they observe, then by the largest delay 1σ.

use sinsbench_imu::ImuParams;
use sinsbench_motion::config::{BenchConfig, PlanConfig, SegmentConfig};
use sinsbench_nav::estimator::{self, EstimatorOptions, ParamKind};
use sinsbench_nav::session::Scorer;

/// Multipliers of every roll's turns tried.
pub const TURNS: [i32; 3] = [1, 2, 4];
/// Fractions of each axis's rate and acceleration limits tried for the rolls.
pub const RATE_FRACTIONS: [f64; 2] = [0.5, 1.0];
/// Hold lengths tried (s).
pub const HOLDS_S: [f64; 3] = [1.0, 2.0, 5.0];
/// At most this many repetitions of the skeleton.
pub const MAX_REPEATS: usize = 1000;

/// One variant of the skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Variant {
    pub turns_times: i32,
    /// Fraction of the axis limits (an axis without limits keeps the skeleton's rate).
    pub rate_fraction: f64,
    pub hold_s: f64,
    pub repeats: usize,
    pub segments: Vec<SegmentConfig>,
    pub duration_s: f64,
}

/// A variant with what the fit would give.
#[derive(Clone, Debug)]
pub struct Assessed {
    pub variant: Variant,
    /// Observed delays (of those fitted) and the largest of their 1σ (s).
    pub observed_delays: usize,
    pub worst_delay_sigma_s: f64,
    /// Every parameter: name, unit, 1σ in the report's unit (`None`: not observed).
    pub sigmas: Vec<(String, String, Option<f64>)>,
    pub rank: usize,
}

/// The variants of `bench`'s plan within `budget_s` that its table can run (each
/// validated as a plan), from the skeleton repeated as often as fits.
pub fn variants(bench: &BenchConfig, budget_s: f64) -> Vec<Variant> {
    let mut out = Vec::new();
    for &m in &TURNS {
        for &f in &RATE_FRACTIONS {
            for &hold in &HOLDS_S {
                let one: Vec<SegmentConfig> = bench
                    .plan
                    .segment
                    .iter()
                    .map(|s| tuned(bench, s, m, f, hold))
                    .collect();
                let mut b = bench.clone();
                b.plan.segment = one.clone();
                let Ok(plan) = b.to_plan() else { continue };
                let d = plan.duration_s();
                if !(d > 0.0 && d <= budget_s) {
                    continue;
                }
                // A repetition can take longer than the first (its moves start from
                // where the one before ended): fewer repeats until the plan fits.
                let mut repeats = ((budget_s / d).floor() as usize).clamp(1, MAX_REPEATS);
                let fitted = loop {
                    let segments: Vec<SegmentConfig> =
                        (0..repeats).flat_map(|_| one.iter().cloned()).collect();
                    b.plan.segment = segments.clone();
                    match b.to_plan() {
                        Ok(plan) if plan.duration_s() <= budget_s => {
                            break Some((segments, plan.duration_s()));
                        }
                        _ if repeats > 1 => repeats -= 1,
                        _ => break None,
                    }
                };
                let Some((segments, duration_s)) = fitted else {
                    continue;
                };
                out.push(Variant {
                    turns_times: m,
                    rate_fraction: f,
                    hold_s: hold,
                    repeats,
                    segments,
                    duration_s,
                });
            }
        }
    }
    out
}

fn tuned(bench: &BenchConfig, s: &SegmentConfig, m: i32, f: f64, hold: f64) -> SegmentConfig {
    let limits = |axis: usize| {
        bench
            .table
            .axis
            .get(axis.wrapping_sub(1))
            .map(|a| (a.max_rate_deg_s, a.max_accel_deg_s2))
            .unwrap_or((None, None))
    };
    match s.clone() {
        SegmentConfig::Hold { label, .. } => SegmentConfig::Hold {
            label,
            duration_s: hold,
        },
        SegmentConfig::Roll {
            label,
            axis,
            turns,
            rate_deg_s,
            accel_deg_s2,
        } => {
            let (r, a) = limits(axis);
            SegmentConfig::Roll {
                label,
                axis,
                turns: turns.saturating_mul(m),
                rate_deg_s: r.map(|r| r * f).or(rate_deg_s),
                accel_deg_s2: a.map(|a| a * f).or(accel_deg_s2),
            }
        }
        other => other,
    }
}

/// What the model fit would give for `v` with an IMU of `imu`'s rate and `opts`'
/// noise (docs/physics.md#experiment-design).
pub fn assess(
    bench: &BenchConfig,
    v: &Variant,
    imu: &ImuParams,
    tail_s: f64,
    opts: &EstimatorOptions,
) -> Result<Assessed, String> {
    let mut b = bench.clone();
    b.plan.segment = v.segments.clone();
    let plan = b.to_plan().map_err(|e| e.to_string())?;
    let start = Scorer::start_index_of(imu);
    let last = imu.clock().last_index_at(plan.duration_s() + tail_s);
    let e = estimator::predict(&plan, imu, start, last, opts).map_err(|e| e.to_string())?;
    let mut observed = 0;
    let mut worst: f64 = 0.0;
    let mut sigmas = Vec::new();
    for p in &e.params {
        if p.param.kind == ParamKind::Delay
            && let Some(s) = p.sigma
        {
            observed += 1;
            worst = worst.max(s);
        }
        sigmas.push((
            p.param.name(),
            p.param.unit().to_string(),
            p.sigma.map(|s| p.param.in_unit(s)),
        ));
    }
    Ok(Assessed {
        variant: v.clone(),
        observed_delays: observed,
        worst_delay_sigma_s: if observed > 0 { worst } else { f64::INFINITY },
        sigmas,
        rank: e.rank,
    })
}

/// Ranks assessed variants: more observed delays first, then the smaller largest
/// delay 1σ, then the shorter plan.
pub fn rank(v: &mut [Assessed]) {
    v.sort_by(|a, b| {
        b.observed_delays
            .cmp(&a.observed_delays)
            .then(a.worst_delay_sigma_s.total_cmp(&b.worst_delay_sigma_s))
            .then(a.variant.duration_s.total_cmp(&b.variant.duration_s))
    });
}

/// Why a design search could not run.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error("{0}")]
    Scenario(#[from] crate::ScenarioError),
    #[error(
        "the scenario gives no IMU noise (its [imu] errors or [nav.estimate] \
         arw_deg_sqrt_h / vrw_mps_sqrt_h): without it every plan looks perfect"
    )]
    NoNoise,
    #[error(
        "no variant of the scenario's plan fits in {0} s within the table's limits \
         (its shortest form is longer, or the table refuses it)"
    )]
    NothingFits(f64),
    #[error("a variant could not be assessed: {0}")]
    Assess(String),
    #[error(
        "the table can run no roll from any of the orientations tried (an axis of limited \
         range cannot roll): no skeleton to invent"
    )]
    NoBlocks,
}

/// The estimator options a design assesses with: the scenario's `[nav.estimate]`, and
/// its IMU's noise where that gives none.
pub fn options_of(sc: &crate::Scenario) -> Result<EstimatorOptions, DesignError> {
    let imu = sc.imu_params()?;
    let mut opts = sc.nav_options()?.estimate.unwrap_or_default();
    let noise = opts
        .noise
        .unwrap_or_else(|| estimator::WhiteNoise::of(&imu.errors));
    if noise
        .gyro_rad_sqrt_s
        .iter()
        .chain(&noise.accel_mps_sqrt_s)
        .all(|&q| q == 0.0)
    {
        return Err(DesignError::NoNoise);
    }
    opts.noise = Some(noise);
    Ok(opts)
}

/// Every variant of `sc`'s plan within `budget_s`, assessed on `jobs` threads and
/// ranked best first ([`rank`]).
pub fn search(
    sc: &crate::Scenario,
    budget_s: f64,
    jobs: usize,
) -> Result<Vec<Assessed>, DesignError> {
    let imu = sc.imu_params()?;
    let opts = options_of(sc)?;
    let variants = variants(&sc.bench, budget_s);
    if variants.is_empty() {
        return Err(DesignError::NothingFits(budget_s));
    }
    let mut assessed = assess_all(sc, &variants, &imu, &opts, jobs)?;
    rank(&mut assessed);
    Ok(assessed)
}

/// Angles each axis but the rolling one may be set to in an invented skeleton (deg).
pub const ORIENTATIONS_DEG: [f64; 4] = [0.0, 90.0, 180.0, -90.0];
/// At most this many blocks in an invented skeleton.
pub const MAX_BLOCKS: usize = 6;
/// Holds around each roll of an invented skeleton (s).
const BLOCK_HOLD_S: f64 = 2.0;
/// Rate and acceleration of a roll about an axis without limits (deg/s, deg/s²).
const DEFAULT_ROLL: (f64, f64) = (30.0, 30.0);

/// The blocks an invented skeleton is built of: for every axis of `bench`'s table, the
/// other axes set to each combination of [`ORIENTATIONS_DEG`], a hold, one turn about
/// that axis at its limits, a hold. Only blocks the table can run are kept.
pub fn blocks(bench: &BenchConfig) -> Vec<Vec<SegmentConfig>> {
    let n = bench.table.axis.len();
    let mut out = Vec::new();
    for roll in 1..=n {
        let others: Vec<usize> = (1..=n).filter(|&a| a != roll).collect();
        let combos = ORIENTATIONS_DEG.len().pow(others.len() as u32);
        for c in 0..combos {
            let mut segs = Vec::new();
            let mut k = c;
            for &axis in &others {
                let angle_deg = ORIENTATIONS_DEG[k % ORIENTATIONS_DEG.len()];
                k /= ORIENTATIONS_DEG.len();
                segs.push(SegmentConfig::MoveTo {
                    label: None,
                    axis,
                    angle_deg,
                    rate_deg_s: None,
                    accel_deg_s2: None,
                });
            }
            let a = &bench.table.axis[roll - 1];
            let label = format!(
                "roll about axis {roll}{}",
                if others.is_empty() {
                    String::new()
                } else {
                    let at: Vec<String> = others
                        .iter()
                        .zip(&segs)
                        .map(|(o, s)| match s {
                            SegmentConfig::MoveTo { angle_deg, .. } => {
                                format!("axis {o} at {angle_deg} deg")
                            }
                            _ => String::new(),
                        })
                        .collect();
                    format!(", {}", at.join(", "))
                }
            );
            segs.push(SegmentConfig::Hold {
                label: None,
                duration_s: BLOCK_HOLD_S,
            });
            segs.push(SegmentConfig::Roll {
                label: Some(label),
                axis: roll,
                turns: 1,
                rate_deg_s: Some(a.max_rate_deg_s.unwrap_or(DEFAULT_ROLL.0)),
                accel_deg_s2: Some(a.max_accel_deg_s2.unwrap_or(DEFAULT_ROLL.1)),
            });
            segs.push(SegmentConfig::Hold {
                label: None,
                duration_s: BLOCK_HOLD_S,
            });
            let mut b = bench.clone();
            b.plan.segment = segs.clone();
            if b.to_plan().is_ok() {
                out.push(segs);
            }
        }
    }
    out
}

/// Invents a skeleton for `sc`'s table and IMU grade, ignoring its plan
/// (docs/physics.md#experiment-design): greedily, the block of [`blocks`] that gives
/// the most observed delays and then the least `sigma² T` (the largest delay 1σ
/// squared times the skeleton's duration: what it costs per unit of information once
/// repeated to fill a budget), until no block lowers it or [`MAX_BLOCKS`] are taken.
pub fn skeleton(sc: &crate::Scenario, jobs: usize) -> Result<Vec<SegmentConfig>, DesignError> {
    let imu = sc.imu_params()?;
    let opts = options_of(sc)?;
    let candidates = blocks(&sc.bench);
    if candidates.is_empty() {
        return Err(DesignError::NoBlocks);
    }
    let mut chosen: Vec<SegmentConfig> = Vec::new();
    let mut best: Option<(usize, f64)> = None;
    for _ in 0..MAX_BLOCKS {
        let trials: Vec<Variant> = candidates
            .iter()
            .filter_map(|blk| {
                let segments: Vec<SegmentConfig> = chosen.iter().chain(blk).cloned().collect();
                let mut b = sc.bench.clone();
                b.plan.segment = segments.clone();
                let duration_s = b.to_plan().ok()?.duration_s();
                Some(Variant {
                    turns_times: 1,
                    rate_fraction: 1.0,
                    hold_s: BLOCK_HOLD_S,
                    repeats: 1,
                    segments,
                    duration_s,
                })
            })
            .collect();
        let assessed = assess_all(sc, &trials, &imu, &opts, jobs)?;
        let score = |a: &Assessed| {
            (
                a.observed_delays,
                a.worst_delay_sigma_s.powi(2) * a.variant.duration_s,
            )
        };
        let Some(top) = assessed.iter().min_by(|x, y| {
            let (ox, cx) = score(x);
            let (oy, cy) = score(y);
            oy.cmp(&ox).then(cx.total_cmp(&cy))
        }) else {
            break;
        };
        let s = score(top);
        let better = match best {
            None => true,
            Some((o, c)) => s.0 > o || (s.0 == o && s.1 < c),
        };
        if !better {
            break;
        }
        best = Some(s);
        chosen = top.variant.segments.clone();
    }
    Ok(chosen)
}

/// Assesses `variants` on `jobs` threads, in their order.
fn assess_all(
    sc: &crate::Scenario,
    variants: &[Variant],
    imu: &ImuParams,
    opts: &EstimatorOptions,
    jobs: usize,
) -> Result<Vec<Assessed>, DesignError> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(v) = variants.get(i) else { break };
                    let r = assess(&sc.bench, v, imu, sc.tail_s(), opts);
                    results
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push((i, r));
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    // The order the threads finished in must not decide ties.
    results.sort_by_key(|(i, _)| *i);
    results
        .into_iter()
        .map(|(_, r)| r.map_err(DesignError::Assess))
        .collect()
}

/// The `[[plan.segment]]` tables of `segments`, as scenario TOML.
pub fn segments_toml(segments: &[SegmentConfig]) -> String {
    #[derive(serde::Serialize)]
    struct Wrapper<'a> {
        plan: &'a PlanConfig,
    }
    let plan = PlanConfig {
        segment: segments.to_vec(),
    };
    // Segments hold only numbers, strings and options: always representable.
    toml::to_string(&Wrapper { plan: &plan }).expect("a plan serialises as TOML")
}

/// `text` (a scenario file) with its `[[plan.segment]]` tables replaced by
/// `segments`, placed where the first of them stood.
pub fn with_segments(text: &str, segments: &[SegmentConfig]) -> String {
    let mut out = String::new();
    let mut in_segment = false;
    let mut placed = false;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with("[[plan.segment]]") {
            in_segment = true;
            if !placed {
                out.push_str(&segments_toml(segments));
                placed = true;
            }
            continue;
        }
        if in_segment && t.starts_with('[') {
            in_segment = false;
        }
        if !in_segment {
            out.push_str(line);
            out.push('\n');
        }
    }
    if !placed {
        out.push_str(&segments_toml(segments));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_written_as_toml_read_back_the_same() {
        let text = "[[plan.segment]]\nkind = \"hold\"\nduration_s = 2.0\n\
                    [[plan.segment]]\nlabel = \"r\"\nkind = \"roll\"\naxis = 2\nturns = -3\nrate_deg_s = 30.0\n\
                    [[plan.segment]]\nkind = \"precession\"\nouter_rate_deg_s = 10.0\npreset = \"one_to_two\"\n\
                    cone_angle_deg = 30.0\nduration_s = 5.0\n";
        #[derive(serde::Deserialize)]
        struct W {
            plan: PlanConfig,
        }
        let first: W = toml::from_str(text).unwrap();
        let again: W = toml::from_str(&segments_toml(&first.plan.segment)).unwrap();
        assert_eq!(first.plan, again.plan);
    }
}
