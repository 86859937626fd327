//! The configuration file of `capture`: one TOML document with a section per part, every key
//! typed and documented where it is defined, unknown keys refused.

use anyhow::Context;
use capture_planner::PlannerKind;
use capture_sim::task::{ScenarioSpec, TaskConfig};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Version of the configuration format.
pub const CONFIG_VERSION: u32 = 1;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// Format version; must be 1.
    pub version: u32,
    /// The capture task (`capture_sim::task::config`).
    pub task: TaskConfig,
    /// Where the environment takes the capture pose g from: `network` (§3.2) or `analytic`.
    pub planner: PlannerKind,
    /// Weights of the planning network (absent: the shipped `planner/planner.safetensors`).
    pub planner_weights: Option<std::path::PathBuf>,
    /// Extra scenarios, usable by name beside the built-in ones.
    pub scenarios: Vec<ScenarioSpec>,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            version: CONFIG_VERSION,
            task: TaskConfig::default(),
            planner: PlannerKind::default(),
            planner_weights: None,
            scenarios: Vec::new(),
        }
    }
}

impl CaptureConfig {
    /// Reads and checks a config file; `None` gives the defaults.
    pub fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config file {}", path.display()))?;
        let config: Self = toml::from_str(&text)
            .with_context(|| format!("invalid config file {}", path.display()))?;
        if config.version != CONFIG_VERSION {
            anyhow::bail!(
                "{}: config version {} is not supported (expected {CONFIG_VERSION})",
                path.display(),
                config.version
            );
        }
        for spec in &config.scenarios {
            spec.validate()?;
        }
        Ok(config)
    }
}
