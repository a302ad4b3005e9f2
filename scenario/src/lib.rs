//! A scenario file, typed: the TOML is parsed once and every section deserialised
//! once into its owner's type (`[site]`/`[table]`/`[plan]` into
//! [`BenchConfig`], `[imu]` into [`ImuConfig`], `[nav]` into [`NavConfig`], `[run]`
//! into [`RunConfig`]); an unknown top-level section is an error naming it. Every
//! binary loads a scenario through [`Scenario::load`].

pub mod campaign;
pub mod design;
pub mod run_config;

pub use run_config::{Control, Pacing, RunConfig};
use serde::Deserialize;
use sinsbench_imu::{ImuConfig, ImuParams};
use sinsbench_motion::{BenchConfig, Plan};
use sinsbench_nav::NavOptions;
use sinsbench_nav::config::NavConfig;
use std::path::Path;

/// The top-level sections of a scenario file.
pub const SECTIONS: &[&str] = &["site", "table", "plan", "imu", "nav", "run"];

/// A scenario that failed to load; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error("{path}: the scenario has no [{section}] section")]
    Missing { path: String, section: &'static str },
}

/// A loaded scenario: every section typed (validation into SI values is each type's
/// own `to_*` method, called through the accessors below).
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file, as given (names it in errors and reports).
    pub path: String,
    pub bench: BenchConfig,
    /// `[imu]`: required by the IMU and by an in-process run, not by the table.
    pub imu: Option<ImuConfig>,
    pub nav: NavConfig,
    pub run: RunConfig,
}

fn section<T: for<'de> Deserialize<'de>>(
    all: &mut toml::Table,
    name: &str,
) -> Result<Option<T>, String> {
    all.remove(name)
        .map(|v| T::deserialize(v).map_err(|e| format!("[{name}]: {e}")))
        .transpose()
}

impl Scenario {
    /// Reads and parses `path`.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: name.clone(),
            source,
        })?;
        Self::parse(&name, &text)
    }

    /// Parses the text of a scenario named `path`.
    pub fn parse(path: &str, text: &str) -> Result<Self, ScenarioError> {
        let invalid = |message: String| ScenarioError::Invalid {
            path: path.to_string(),
            message,
        };
        let mut all: toml::Table = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        if let Some(k) = all.keys().find(|k| !SECTIONS.contains(&k.as_str())) {
            return Err(invalid(format!(
                "unknown field `{k}`: the sections of a scenario are {SECTIONS:?}"
            )));
        }
        let imu = section::<ImuConfig>(&mut all, "imu").map_err(invalid)?;
        let nav = section::<NavConfig>(&mut all, "nav")
            .map_err(invalid)?
            .unwrap_or_default();
        let run = section::<RunConfig>(&mut all, "run")
            .map_err(invalid)?
            .unwrap_or_default();
        run.validate().map_err(|e| invalid(e.to_string()))?;
        let bench = BenchConfig::deserialize(toml::Value::Table(all))
            .map_err(|e| invalid(e.to_string()))?;
        Ok(Self {
            path: path.to_string(),
            bench,
            imu,
            nav,
            run,
        })
    }

    /// The validated plan. In command mode it may be empty (it is what `start` runs).
    pub fn plan(&self) -> Result<Plan, ScenarioError> {
        match self.run.control {
            Control::Plan => self.bench.to_plan(),
            Control::Command => self.bench.to_plan_allow_empty(),
        }
        .map_err(|e| self.error(e))
    }

    /// Every section validated, as `--check` reports it: the plan, the `[imu]` section
    /// when present, the `[nav]` options (`[run]` is validated on load).
    pub fn check(&self) -> Result<(Plan, Option<ImuParams>, NavOptions), ScenarioError> {
        let plan = self.plan()?;
        let imu = match &self.imu {
            Some(_) => Some(self.imu_params()?),
            None => None,
        };
        Ok((plan, imu, self.nav_options()?))
    }

    /// The validated `[imu]` section (which must be present).
    pub fn imu_params(&self) -> Result<ImuParams, ScenarioError> {
        let imu = self.imu.as_ref().ok_or_else(|| ScenarioError::Missing {
            path: self.path.clone(),
            section: "imu",
        })?;
        imu.to_params().map_err(|e| self.section_error("imu", e))
    }

    /// The validated `[nav]` section, with the series decimation of `[run]`.
    pub fn nav_options(&self) -> Result<NavOptions, ScenarioError> {
        let mut opts = self
            .nav
            .to_options()
            .map_err(|e| self.section_error("nav", e))?;
        opts.series_every_s = Some(self.run.series_every_s);
        // The model fit weighs by the IMU's noise: the IMU's own, where the file has
        // it and `[nav.estimate]` names none (the wire does not carry it).
        if let Some(e) = &mut opts.estimate
            && e.noise.is_none()
            && self.imu.is_some()
        {
            e.noise = Some(sinsbench_nav::estimator::WhiteNoise::of(
                &self.imu_params()?.errors,
            ));
        }
        Ok(opts)
    }

    /// How long the IMU and the navigator go on after the plan's end (s): the longer of
    /// `[run] tail_s` and `[nav] tail_s`.
    pub fn tail_s(&self) -> f64 {
        self.run.tail_s.max(self.nav.tail_s)
    }

    /// An error about this file.
    pub fn error(&self, e: impl std::fmt::Display) -> ScenarioError {
        ScenarioError::Invalid {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// An error about section `name` of this file.
    pub fn section_error(&self, name: &str, e: impl std::fmt::Display) -> ScenarioError {
        self.error(format!("[{name}]: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
        [site]
        latitude_deg = 45.0
        longitude_deg = 0.0
        height_m = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [[plan.segment]]
        kind = "roll"
        axis = 1
        turns = 1
        rate_deg_s = 30
        accel_deg_s2 = 60
        [imu]
        rate_hz = 100
    "#;

    #[test]
    fn every_section_is_typed_once() {
        let sc = Scenario::parse("m.toml", MINIMAL).unwrap();
        assert_eq!(sc.imu.as_ref().map(|i| i.rate_hz), Some(100));
        assert_eq!(sc.run, RunConfig::default());
        sc.plan().unwrap();
        sc.imu_params().unwrap();
        sc.nav_options().unwrap();
    }

    #[test]
    fn errors_name_the_file_and_the_section() {
        let e = Scenario::parse("m.toml", &format!("{MINIMAL}\n[navv]\nx = 1\n")).unwrap_err();
        assert!(
            e.to_string().contains("m.toml") && e.to_string().contains("navv"),
            "{e}"
        );
        let e = Scenario::parse(
            "m.toml",
            &MINIMAL.replace("rate_hz = 100", "rate_hz = 100\nbogus = 1"),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("[imu]") && e.to_string().contains("bogus"),
            "{e}"
        );
        let e = Scenario::parse("m.toml", &format!("{MINIMAL}\n[run]\ntail_s = -1\n")).unwrap_err();
        assert!(e.to_string().contains("run.tail_s"), "{e}");
        let no_imu = MINIMAL.replace("[imu]\n        rate_hz = 100", "");
        let sc = Scenario::parse("m.toml", &no_imu).unwrap();
        assert!(matches!(
            sc.imu_params(),
            Err(ScenarioError::Missing { section: "imu", .. })
        ));
    }
}
