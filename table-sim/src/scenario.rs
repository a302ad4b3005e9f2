//! A scenario file as every process loads it: the table's sections parsed strictly,
//! the `[run]` section validated, and the other sections kept as raw TOML for their
//! owners (`[imu]` for imu-emu, `[nav]` for nav-client).

use crate::config::BenchConfig;
use crate::plan::Plan;
use sinsbench_bus::{Control, RunConfig};
use std::path::Path;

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

/// A loaded scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file, as given (names it in errors and reports).
    pub path: String,
    pub bench: BenchConfig,
    pub run: RunConfig,
    others: toml::Table,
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
        let (bench, others) =
            BenchConfig::from_scenario_toml(text).map_err(|e| invalid(e.to_string()))?;
        let run = sinsbench_bus::run_config(&others).map_err(|e| invalid(e.to_string()))?;
        Ok(Self {
            path: path.to_string(),
            bench,
            run,
            others,
        })
    }

    /// The validated plan. In command mode it may be empty (it is what `start` runs).
    pub fn plan(&self) -> Result<Plan, ScenarioError> {
        match self.run.control {
            Control::Plan => self.bench.to_plan(),
            Control::Command => self.bench.to_plan_allow_empty(),
        }
        .map_err(|e| ScenarioError::Invalid {
            path: self.path.clone(),
            message: e.to_string(),
        })
    }

    /// The raw TOML text of section `name` (empty when absent).
    pub fn section_text(&self, name: &str) -> String {
        self.others
            .get(name)
            .and_then(|v| toml::to_string(v).ok())
            .unwrap_or_default()
    }

    /// The raw TOML text of a section that must be present.
    pub fn required_section_text(&self, name: &'static str) -> Result<String, ScenarioError> {
        if self.others.contains_key(name) {
            Ok(self.section_text(name))
        } else {
            Err(ScenarioError::Missing {
                path: self.path.clone(),
                section: name,
            })
        }
    }

    /// An error about section `name` of this file.
    pub fn section_error(&self, name: &str, e: impl std::fmt::Display) -> ScenarioError {
        ScenarioError::Invalid {
            path: self.path.clone(),
            message: format!("[{name}]: {e}"),
        }
    }
}
