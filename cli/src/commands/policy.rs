//! Choosing who acts in an evaluation, a recording or a rendering: a checkpoint file (the
//! deterministic policy tanh(μ_T)) or the scripted baseline.

use anyhow::Context;
use capture_agent::{Dims, OacConfig};
use capture_sim::task::action::{ActionConfig, ArmAction};
use capture_sim::task::evaluate::{Controller, Scripted};
use capture_sim::task::{ACT_DIM, OBS_DIM, TaskConfig};
use std::path::{Path, PathBuf};

/// The controller and the label that names it in tables, titles and files.
pub struct Chosen {
    pub label: String,
    pub controller: Box<dyn Controller>,
    /// Whether this is the scripted baseline (pages say so).
    pub scripted: bool,
    /// The action space a checkpoint's policy was trained in (its numbers mean nothing in
    /// another); `None` for a controller that acts in any (the scripted baseline) or whose
    /// training run is unknown (published weights).
    pub action: Option<ActionConfig>,
    /// The base joint range (`task.base_range_deg`) of the robot a checkpoint's policy was
    /// trained on; `None` where its run config does not say.
    pub base_range_deg: Option<f64>,
}

impl Chosen {
    /// `task` with the action space this controller acts in, on the robot it was trained on.
    pub fn task_for(&self, task: &TaskConfig) -> TaskConfig {
        let mut task = match &self.action {
            Some(action) => TaskConfig {
                action: action.clone(),
                ..task.clone()
            },
            None => task.clone(),
        };
        if let Some(degrees) = self.base_range_deg {
            task.base_range_deg = degrees;
        }
        task
    }
}

impl std::fmt::Debug for Chosen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Chosen")
            .field("label", &self.label)
            .finish()
    }
}

/// The nearest `config.json` that `capture train` wrote in a directory above `checkpoint` and
/// that has the section `pick` chooses: its path and that section.
fn run_config_section(
    checkpoint: &Path,
    pick: impl Fn(&serde_json::Value) -> Option<&serde_json::Value>,
) -> anyhow::Result<Option<(PathBuf, serde_json::Value)>> {
    for dir in checkpoint.ancestors().skip(1) {
        let path = dir.join("config.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let value: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{} is not JSON", path.display()))?;
        if let Some(section) = pick(&value) {
            let section = section.clone();
            return Ok(Some((path, section)));
        }
    }
    Ok(None)
}

/// The network sizes a checkpoint was trained with: the `oac` section of the `config.json`
/// that `capture train` wrote into the run directory above the checkpoint (`agent` in one
/// that `capture experiment learn` wrote), else the `oac-reference` preset.
pub fn oac_config_for(checkpoint: &Path) -> anyhow::Result<OacConfig> {
    match run_config_section(checkpoint, |v| v.get("oac").or_else(|| v.get("agent")))? {
        Some((path, oac)) => serde_json::from_value(oac).with_context(|| {
            format!(
                "the agent section (`oac` or `agent`) of {} is invalid",
                path.display()
            )
        }),
        None => Ok(OacConfig::oac_reference()),
    }
}

/// The action space a checkpoint was trained in: `train_task.action` of the run's
/// `config.json` above it (a run written before action spaces existed trained with torques),
/// or the `arm_action` of one that `capture experiment learn` wrote (its task is the
/// library's default but for the arm action); `None` without a run config.
pub fn action_config_for(checkpoint: &Path) -> anyhow::Result<Option<ActionConfig>> {
    let Some((path, task)) = run_config_section(checkpoint, |v| {
        v.get("train_task")
            .or_else(|| v.get("task").filter(|t| t.is_object()))
            .or_else(|| v.get("arm_action"))
    })?
    else {
        return Ok(None);
    };
    if !task.is_object() {
        let arm: ArmAction = serde_json::from_value(task)
            .with_context(|| format!("the arm_action of {} is invalid", path.display()))?;
        return Ok(Some(ActionConfig {
            arm,
            ..ActionConfig::default()
        }));
    }
    match task.get("action") {
        Some(action) => serde_json::from_value(action.clone())
            .map(Some)
            .with_context(|| format!("the task action of {} is invalid", path.display())),
        None => Ok(Some(ActionConfig {
            arm: ArmAction::Torque,
            ..ActionConfig::default()
        })),
    }
}

/// The base joint range of the robot a checkpoint was trained on: `train_task.base_range_deg`
/// (or `task.base_range_deg`) of the run's `config.json` above it; `None` where no run config
/// records one (runs written before the range was a setting had ±180°, the default).
pub fn base_range_for(checkpoint: &Path) -> anyhow::Result<Option<f64>> {
    let Some((path, degrees)) = run_config_section(checkpoint, |v| {
        v.get("train_task")
            .or_else(|| v.get("task").filter(|t| t.is_object()))
            .and_then(|task| task.get("base_range_deg"))
    })?
    else {
        return Ok(None);
    };
    degrees.as_f64().map(Some).with_context(|| {
        format!(
            "the base_range_deg of {} is not a number: {degrees}",
            path.display()
        )
    })
}

/// The frozen network a checkpoint's policy was trained as a residual on: `base_policy` of
/// the run's `config.json` above it (`capture train --base-policy`); `None` where it has none.
pub fn base_policy_for(
    checkpoint: &Path,
) -> anyhow::Result<Option<capture_actor::policy::BasePolicyConfig>> {
    // The run config that gives the agent's sizes (`oac_config_for`) says whether it has one.
    let Some((path, run)) = run_config_section(checkpoint, |v| {
        (v.get("oac").is_some() || v.get("agent").is_some()).then_some(v)
    })?
    else {
        return Ok(None);
    };
    match run.get("base_policy") {
        None | Some(serde_json::Value::Null) => Ok(None),
        Some(base) => serde_json::from_value(base.clone())
            .map(Some)
            .with_context(|| format!("the base_policy of {} is invalid", path.display())),
    }
}

/// Loads the deterministic policy of a checkpoint file (on its base network, where it was
/// trained as a residual on one).
pub fn checkpoint(path: &Path) -> anyhow::Result<Chosen> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    let oac = oac_config_for(path)?;
    let dims = Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    let mut policy = capture_actor::policy::DeterministicPolicy::from_bytes(bytes, &oac, dims)
        .with_context(|| format!("{} is not a usable policy checkpoint", path.display()))?;
    if let Some(base) = base_policy_for(path)? {
        policy = policy.on_base(capture_actor::policy::BasePolicy::load(&base)?);
    }
    Ok(Chosen {
        label: path.display().to_string(),
        controller: Box::new(policy),
        scripted: false,
        action: action_config_for(path)?,
        base_range_deg: base_range_for(path)?,
    })
}

/// The scripted baseline.
pub fn scripted() -> Chosen {
    Chosen {
        label: "scripted".into(),
        controller: Box::new(Scripted::default()),
        scripted: true,
        action: None,
        base_range_deg: None,
    }
}

/// `--checkpoint FILE` or `--policy scripted` (exactly one).
pub fn choose(policy: Option<&str>, checkpoint_path: Option<&PathBuf>) -> anyhow::Result<Chosen> {
    match (policy, checkpoint_path) {
        (Some("scripted"), None) => Ok(scripted()),
        (Some(other), None) => {
            anyhow::bail!("unknown policy `{other}`; use `--policy scripted` or --checkpoint FILE")
        }
        (None, Some(path)) => checkpoint(path),
        (Some(_), Some(_)) => anyhow::bail!("give either --checkpoint or --policy, not both"),
        (None, None) => anyhow::bail!("give --checkpoint FILE or --policy scripted"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint of `capture experiment learn` is read in the action space and with the
    /// agent config its `config.json` records (its `task` is a name, not a task section).
    #[test]
    fn an_experiment_checkpoint_keeps_its_action_space_and_agent() {
        let dir = tempfile::tempdir().expect("tempdir");
        let agent = OacConfig {
            gamma: 0.95,
            ..OacConfig::oac_reference()
        };
        let config = serde_json::json!({
            "task": "approach", "algo": "sac", "arm_action": "joint_velocity",
            "action_repeat": 4, "agent": agent,
        });
        std::fs::write(dir.path().join("config.json"), config.to_string()).expect("write");
        let checkpoint = dir.path().join("learner.safetensors");
        let action = action_config_for(&checkpoint)
            .expect("readable")
            .expect("an action space");
        assert_eq!(action.arm, ArmAction::JointVelocity);
        assert_eq!(oac_config_for(&checkpoint).expect("agent"), agent);

        std::fs::write(
            dir.path().join("config.json"),
            serde_json::json!({"task": "approach", "arm_action": "warp_drive"}).to_string(),
        )
        .expect("write");
        let error = action_config_for(&checkpoint).expect_err("an unknown arm action");
        assert!(format!("{error:#}").contains("arm_action"), "{error:#}");
    }

    /// A checkpoint is evaluated on the robot its run trained on: the run's
    /// `train_task.base_range_deg`, none where the run predates the setting, and a clear
    /// error where it is not a number.
    #[test]
    fn the_base_range_comes_from_the_run_config() {
        let dir = tempfile::tempdir().expect("tempdir");
        let checkpoint = dir.path().join("checkpoints/learner/learner.safetensors");
        let write = |config: serde_json::Value| {
            std::fs::write(dir.path().join("config.json"), config.to_string()).expect("write")
        };
        write(serde_json::json!({"train_task": {"base_range_deg": 270.0}}));
        assert_eq!(base_range_for(&checkpoint).expect("readable"), Some(270.0));
        write(serde_json::json!({"train_task": {"action": {}}}));
        assert_eq!(base_range_for(&checkpoint).expect("readable"), None);
        write(serde_json::json!({"task": {"base_range_deg": "wide"}}));
        let error = base_range_for(&checkpoint).expect_err("not a number");
        assert!(format!("{error:#}").contains("base_range_deg"), "{error:#}");
    }
}
