//! A campaign: one scenario template, the parameters that vary over it (lists or
//! ranges), the noise seeds and the repetitions, expanded deterministically into
//! numbered runs, so that any run, or any task of a cluster job (its shard of the
//! runs), can be re-run alone and gives the same scenario text.
//!
//! ```toml
//! name = "roll-delays"            # letters, digits, '-' and '_'
//! template = "roll.toml"          # a scenario file, relative to this spec
//! seeds = [1, 2, 3]               # or { first = 1, count = 20 }; into [imu] seed
//! repetitions = 1                 # each run this many times (default 1)
//!
//! [[vary]]
//! key = "imu.accel_delay_ns"      # a dotted path in the template
//! values = [[0, 0, 0], [100000, 0, 0]]
//!
//! [[vary]]
//! key = "plan.segment.1.rate_deg_s"   # a number indexes an array, from 0
//! range = { from = 10.0, to = 60.0, steps = 6 }
//! ```
//!
//! Order: the parameters' combinations with the first `[[vary]]` slowest, then the
//! seeds, then the repetitions; run `i` is named `r{i:05}`. Task `k` of `n` takes the
//! runs with `i % n == k`.

use serde::Deserialize;
use std::path::Path;

/// At most this many runs in one campaign.
pub const MAX_RUNS: usize = 100_000;
/// At most this many `[[vary]]` entries.
pub const MAX_VARY: usize = 16;
/// At most this many values in one list or range.
pub const MAX_VALUES: usize = 10_000;
/// At most this many repetitions of each run.
pub const MAX_REPETITIONS: u32 = 1000;
/// The longest key path.
pub const MAX_KEY_LEN: usize = 256;

/// A campaign spec that cannot be expanded: the field and the limit.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Parse {
        path: String,
        source: Box<toml::de::Error>,
    },
    #[error("{what}: {why}")]
    Invalid { what: String, why: String },
    #[error("run {index} ({params}): {source}")]
    Run {
        index: usize,
        params: String,
        source: Box<crate::ScenarioError>,
    },
}

fn invalid(what: impl Into<String>, why: impl Into<String>) -> CampaignError {
    CampaignError::Invalid {
        what: what.into(),
        why: why.into(),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: String,
    template: String,
    #[serde(default)]
    seeds: Option<Seeds>,
    #[serde(default)]
    repetitions: Option<u32>,
    #[serde(default)]
    vary: Vec<Vary>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Seeds {
    List(Vec<u64>),
    Range { first: u64, count: u64 },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Vary {
    key: String,
    #[serde(default)]
    values: Option<Vec<toml::Value>>,
    #[serde(default)]
    range: Option<Range>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Range {
    from: f64,
    to: f64,
    steps: usize,
}

/// One run of a campaign.
#[derive(Clone, Debug, PartialEq)]
pub struct CampaignRun {
    /// 0, 1, ... in the campaign's order.
    pub index: usize,
    /// `r{index:05}`.
    pub name: String,
    /// Each varied key and its value here, as TOML (in the spec's order).
    pub params: Vec<(String, String)>,
    pub seed: Option<u64>,
    /// 0, 1, ... within the run's repetitions.
    pub repetition: u32,
    /// The scenario file of the run.
    pub toml: String,
}

/// An expanded campaign.
#[derive(Clone, Debug)]
pub struct Campaign {
    pub name: String,
    /// The spec's `template` entry as written: a scenario file relative to the spec.
    pub template: String,
    /// The varied keys, in the spec's order.
    pub keys: Vec<String>,
    pub runs: Vec<CampaignRun>,
    /// A fingerprint of every run's scenario text (FNV-1a, 64 bits, hex): tasks and
    /// the collect step agree on the campaign only if theirs are equal.
    pub fingerprint: String,
}

impl Campaign {
    /// Reads, validates and expands the spec at `path` (its template relative to it).
    pub fn load(path: &Path) -> Result<Self, CampaignError> {
        let read = |p: &Path| {
            std::fs::read_to_string(p).map_err(|source| CampaignError::Read {
                path: p.display().to_string(),
                source,
            })
        };
        let text = read(path)?;
        let spec: SpecFile = toml::from_str(&text).map_err(|e| CampaignError::Parse {
            path: path.display().to_string(),
            source: Box::new(e),
        })?;
        let template_path = path.parent().unwrap_or(Path::new(".")).join(&spec.template);
        let template = read(&template_path)?;
        Self::expand(&spec, &template, &template_path.display().to_string())
    }

    /// [`Campaign::load`] on texts: `spec` and `template` (named `template_name` in
    /// errors).
    pub fn from_texts(spec: &str, template: &str) -> Result<Self, CampaignError> {
        let spec: SpecFile = toml::from_str(spec).map_err(|e| CampaignError::Parse {
            path: "campaign spec".into(),
            source: Box::new(e),
        })?;
        Self::expand(&spec, template, "template")
    }

    fn expand(spec: &SpecFile, template: &str, template_name: &str) -> Result<Self, CampaignError> {
        let ok_name = !spec.name.is_empty()
            && spec.name.len() <= 64
            && spec
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok_name {
            return Err(invalid(
                format!("name = {:?}", spec.name),
                "1 to 64 letters, digits, '-' or '_' (it names key prefixes and jobs)",
            ));
        }
        let base: toml::Table = template.parse().map_err(|e| CampaignError::Parse {
            path: template_name.to_string(),
            source: Box::new(e),
        })?;
        if spec.vary.len() > MAX_VARY {
            return Err(invalid(
                "vary",
                format!("{} entries: at most {MAX_VARY}", spec.vary.len()),
            ));
        }
        let mut axes: Vec<(String, Vec<toml::Value>)> = Vec::new();
        for (i, v) in spec.vary.iter().enumerate() {
            let what = format!("vary[{i}] (key {:?})", v.key);
            if v.key.is_empty() || v.key.len() > MAX_KEY_LEN {
                return Err(invalid(what, format!("key: 1 to {MAX_KEY_LEN} characters")));
            }
            if axes.iter().any(|(k, _)| *k == v.key) {
                return Err(invalid(what, "this key is varied twice"));
            }
            let values = match (&v.values, &v.range) {
                (Some(list), None) => list.clone(),
                (None, Some(r)) => range_values(r).map_err(|why| invalid(&what, why))?,
                _ => return Err(invalid(what, "give exactly one of `values` and `range`")),
            };
            if values.is_empty() || values.len() > MAX_VALUES {
                return Err(invalid(
                    what,
                    format!("{} values: 1 to {MAX_VALUES}", values.len()),
                ));
            }
            axes.push((v.key.clone(), values));
        }
        let seeds: Vec<Option<u64>> = match &spec.seeds {
            None => vec![None],
            Some(Seeds::List(l)) if !l.is_empty() && l.len() <= MAX_RUNS => {
                l.iter().copied().map(Some).collect()
            }
            Some(Seeds::Range { first, count })
                if *count >= 1
                    && *count <= MAX_RUNS as u64
                    && first.checked_add(*count).is_some() =>
            {
                (*first..first + count).map(Some).collect()
            }
            Some(_) => {
                return Err(invalid(
                    "seeds",
                    format!(
                        "a list of 1 to {MAX_RUNS} seeds, or first + count within u64 with count 1 to {MAX_RUNS}"
                    ),
                ));
            }
        };
        let reps = spec.repetitions.unwrap_or(1);
        if reps == 0 || reps > MAX_REPETITIONS {
            return Err(invalid(
                format!("repetitions = {reps}"),
                format!("1 to {MAX_REPETITIONS}"),
            ));
        }
        let combos = axes
            .iter()
            .try_fold(1usize, |n, (_, v)| n.checked_mul(v.len()))
            .and_then(|n| n.checked_mul(seeds.len()))
            .and_then(|n| n.checked_mul(reps as usize))
            .filter(|n| *n <= MAX_RUNS)
            .ok_or_else(|| {
                invalid(
                    "the campaign",
                    format!("values × seeds × repetitions: at most {MAX_RUNS} runs"),
                )
            })?;
        let mut runs = Vec::with_capacity(combos);
        let n_combos = combos / seeds.len() / reps as usize;
        for c in 0..n_combos {
            // Mixed radix, the first axis slowest.
            let mut rest = c;
            let mut pick = vec![0usize; axes.len()];
            for (j, (_, v)) in axes.iter().enumerate().rev() {
                pick[j] = rest % v.len();
                rest /= v.len();
            }
            let mut table = base.clone();
            let mut params = Vec::new();
            for (j, (key, values)) in axes.iter().enumerate() {
                let v = values[pick[j]].clone();
                params.push((key.clone(), v.to_string()));
                set_path(&mut table, key, v)
                    .map_err(|why| invalid(format!("vary key {key:?}"), why))?;
            }
            let described = params
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ");
            for seed in &seeds {
                let mut t = table.clone();
                if let Some(s) = seed {
                    let s = i64::try_from(*s)
                        .map_err(|_| invalid("seeds", format!("{s}: at most {}", i64::MAX)))?;
                    set_path(&mut t, "imu.seed", toml::Value::Integer(s))
                        .map_err(|why| invalid("seeds", why))?;
                }
                let text = toml::to_string(&t)
                    .map_err(|e| invalid("the expanded scenario", e.to_string()))?;
                for repetition in 0..reps {
                    let index = runs.len();
                    let toml = format!(
                        "# Run {index} of campaign {:?}: {}{}, repetition {repetition}.\n# Written by sinsbench-experiments campaign.\n\n{text}",
                        spec.name,
                        if params.is_empty() {
                            "the template"
                        } else {
                            &described
                        },
                        seed.map_or(String::new(), |s| format!(", seed {s}")),
                    );
                    crate::Scenario::parse(&format!("run {index}"), &toml)
                        .and_then(|s| s.check().map(|_| ()))
                        .map_err(|e| CampaignError::Run {
                            index,
                            params: described.clone(),
                            source: Box::new(e),
                        })?;
                    runs.push(CampaignRun {
                        index,
                        name: format!("r{index:05}"),
                        params: params.clone(),
                        seed: *seed,
                        repetition,
                        toml,
                    });
                }
            }
        }
        let fingerprint = fnv1a(runs.iter().map(|r| r.toml.as_str()));
        Ok(Self {
            name: spec.name.clone(),
            template: spec.template.clone(),
            keys: axes.into_iter().map(|(k, _)| k).collect(),
            runs,
            fingerprint,
        })
    }

    /// The runs of task `task` of `tasks` (`index % tasks == task`).
    pub fn shard(&self, task: usize, tasks: usize) -> Result<Vec<&CampaignRun>, CampaignError> {
        if tasks == 0 || task >= tasks || tasks > self.runs.len() {
            return Err(invalid(
                format!("task {task} of {tasks}"),
                format!(
                    "needs 0 <= task < tasks <= {} (the campaign's runs)",
                    self.runs.len()
                ),
            ));
        }
        Ok(self
            .runs
            .iter()
            .filter(|r| r.index % tasks == task)
            .collect())
    }
}

fn range_values(r: &Range) -> Result<Vec<toml::Value>, String> {
    if !(r.from.is_finite() && r.to.is_finite()) {
        return Err("range: from and to must be finite".into());
    }
    if r.steps < 2 || r.steps > MAX_VALUES {
        return Err(format!(
            "range: steps = {}: 2 to {MAX_VALUES} (both ends included)",
            r.steps
        ));
    }
    let n = (r.steps - 1) as f64;
    Ok((0..r.steps)
        .map(|i| {
            // Both ends exactly; between them from + i (to - from) / n.
            let x = if i + 1 == r.steps {
                r.to
            } else {
                r.from + i as f64 * (r.to - r.from) / n
            };
            toml::Value::Float(x)
        })
        .collect())
}

/// Sets the dotted `path` in `table` to `value`: every part but the last must exist
/// (tables by name, arrays by a 0-based index); the last may be new in a table.
fn set_path(table: &mut toml::Table, path: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = path.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err("an empty part in the dotted path".into());
    }
    let mut root = toml::Value::Table(std::mem::take(table));
    let r = set_in(&mut root, &parts, "", value);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    r
}

fn set_in(
    cur: &mut toml::Value,
    parts: &[&str],
    above: &str,
    value: toml::Value,
) -> Result<(), String> {
    let (p, rest) = parts.split_first().expect("non-empty");
    let here = if above.is_empty() {
        p.to_string()
    } else {
        format!("{above}.{p}")
    };
    let index = |len: usize| -> Result<usize, String> {
        let i: usize = p
            .parse()
            .map_err(|_| format!("{above}: an array: index it by 0..{len}"))?;
        if i < len {
            Ok(i)
        } else {
            Err(format!("{here}: index {i}, the array has {len}"))
        }
    };
    match (cur, rest.is_empty()) {
        (toml::Value::Table(t), true) => {
            t.insert(p.to_string(), value);
            Ok(())
        }
        (toml::Value::Array(a), true) => {
            let i = index(a.len())?;
            a[i] = value;
            Ok(())
        }
        (toml::Value::Table(t), false) => {
            let next = t
                .get_mut(*p)
                .ok_or_else(|| format!("{here}: not in the template"))?;
            set_in(next, rest, &here, value)
        }
        (toml::Value::Array(a), false) => {
            let i = index(a.len())?;
            set_in(&mut a[i], rest, &here, value)
        }
        _ => Err(format!("{above}: neither a table nor an array")),
    }
}

/// FNV-1a (64 bits) over the texts, each followed by a NUL, in hex.
fn fnv1a<'a>(texts: impl Iterator<Item = &'a str>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for t in texts {
        for b in t.bytes().chain(std::iter::once(0)) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEMPLATE: &str = r#"
[site]
latitude_deg = 45.0
longitude_deg = 0.0

[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0

[[plan.segment]]
kind = "hold"
duration_s = 0.5

[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 30.0

[imu]
rate_hz = 200
accel_delay_ns = [0, 0, 0]
"#;

    /// Two varied keys (2 × 3 values), 2 seeds, 2 repetitions: 24 runs.
    const TWO_AXES: &str = r#"
seeds = { first = 7, count = 2 }
repetitions = 2
[[vary]]
key = "imu.accel_delay_ns"
values = [[0, 0, 0], [100000, 0, 0]]
[[vary]]
key = "plan.segment.1.rate_deg_s"
range = { from = 10.0, to = 30.0, steps = 3 }
"#;

    fn spec(body: &str) -> Result<Campaign, CampaignError> {
        Campaign::from_texts(
            &format!("name = \"c\"\ntemplate = \"t.toml\"\n{body}"),
            TEMPLATE,
        )
    }

    #[test]
    fn runs_are_expanded_in_order_first_axis_slowest_then_seeds_then_repetitions() {
        let c = spec(TWO_AXES).unwrap();
        assert_eq!(c.runs.len(), 2 * 3 * 2 * 2);
        assert_eq!(c.keys, ["imu.accel_delay_ns", "plan.segment.1.rate_deg_s"]);
        let r = &c.runs[7];
        // 7 = combination 1 (delays 0, rate 20; 4 runs each), seed 8 (its second),
        // repetition 1.
        assert_eq!(r.name, "r00007");
        assert_eq!(r.params[0].1, "[0, 0, 0]");
        assert_eq!(r.params[1].1, "20.0");
        assert_eq!((r.seed, r.repetition), (Some(8), 1));
        let sc = crate::Scenario::parse("r", &r.toml).unwrap();
        assert_eq!(sc.imu.as_ref().unwrap().seed, 8);
        // The last combination: delays 1e5 ns, rate 30 (the range's end, exactly).
        let last = c.runs.last().unwrap();
        assert_eq!(last.params[0].1, "[100000, 0, 0]");
        assert_eq!(last.params[1].1, "30.0");
        // Expansion is deterministic: the same texts, the same fingerprint.
        let again = spec(TWO_AXES).unwrap();
        assert_eq!(again.fingerprint, c.fingerprint);
        assert_eq!(again.runs, c.runs);
    }

    #[test]
    fn shards_cover_every_run_once() {
        let c = spec("seeds = { first = 1, count = 10 }").unwrap();
        let mut seen: Vec<usize> = (0..3)
            .flat_map(|k| c.shard(k, 3).unwrap().into_iter().map(|r| r.index))
            .collect();
        seen.sort();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        assert!(c.shard(3, 3).is_err());
        assert!(c.shard(0, 11).is_err());
    }

    #[test]
    fn bad_specs_name_the_field_and_the_limit() {
        for (body, needle) in [
            ("[[vary]]\nkey = \"imu.nope\"\nvalues = [1]", "run 0"),
            (
                "[[vary]]\nkey = \"plan.segment.5.rate_deg_s\"\nvalues = [1.0]",
                "the array has 2",
            ),
            (
                "[[vary]]\nkey = \"bench.x\"\nvalues = [1.0]",
                "not in the template",
            ),
            ("[[vary]]\nkey = \"imu.rate_hz\"\nvalues = []", "1 to"),
            (
                "[[vary]]\nkey = \"imu.rate_hz\"\nvalues = [1]\nrange = { from = 1.0, to = 2.0, steps = 2 }",
                "exactly one",
            ),
            (
                "[[vary]]\nkey = \"imu.rate_hz\"\nrange = { from = 1.0, to = 2.0, steps = 1 }",
                "steps",
            ),
            ("repetitions = 0", "repetitions"),
            ("seeds = { first = 1, count = 200000 }", "seeds"),
            (
                "[[vary]]\nkey = \"plan.segment.1.rate_deg_s\"\nrange = { from = 1.0, to = 2.0, steps = 400 }\n[[vary]]\nkey = \"plan.segment.0.duration_s\"\nrange = { from = 1.0, to = 2.0, steps = 400 }",
                "at most 100000 runs",
            ),
            (
                "[[vary]]\nkey = \"plan.segment.1.rate_deg_s\"\nvalues = [500.0]",
                "run 0",
            ),
            ("colour = 1", "unknown field"),
        ] {
            let e = spec(body).unwrap_err().to_string();
            assert!(e.contains(needle), "{body}: {e}");
        }
        let e = Campaign::from_texts("name = \"a b\"\ntemplate = \"t\"", TEMPLATE)
            .unwrap_err()
            .to_string();
        assert!(e.contains("name"), "{e}");
    }
}
