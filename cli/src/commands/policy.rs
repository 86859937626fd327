//! Choosing who acts in an evaluation, a recording or a rendering: a checkpoint file (the
//! deterministic policy tanh(μ_T)) or the scripted baseline.

use anyhow::Context;
use capture_agent::Dims;
use capture_cluster::run_config::{
    action_config_for, base_policy_for, base_range_for, oac_config_for,
};
use capture_sim::task::action::ActionConfig;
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

/// The deterministic policy of a checkpoint file (on its base network, where it was trained
/// as a residual on one), with the action space and base range of its run.
fn load(
    path: &Path,
) -> anyhow::Result<(
    capture_actor::policy::DeterministicPolicy,
    Option<ActionConfig>,
    Option<f64>,
)> {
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
    Ok((policy, action_config_for(path)?, base_range_for(path)?))
}

/// Loads the deterministic policy of a checkpoint file (on its base network, where it was
/// trained as a residual on one).
pub fn checkpoint(path: &Path) -> anyhow::Result<Chosen> {
    let (policy, action, base_range_deg) = load(path)?;
    Ok(Chosen {
        label: path.display().to_string(),
        controller: Box::new(policy),
        scripted: false,
        action,
        base_range_deg,
    })
}

/// One checkpoint's policy, or the ensemble of several (the mean of their actions). The
/// members must have been trained in the same action space on the same robot.
pub fn checkpoints(paths: &[PathBuf]) -> anyhow::Result<Chosen> {
    let [first, rest @ ..] = paths else {
        anyhow::bail!("give --checkpoint FILE or --policy scripted");
    };
    if rest.is_empty() {
        return checkpoint(first);
    }
    let (policy, action, base_range_deg) = load(first)?;
    let mut members = vec![policy];
    for path in rest {
        let (policy, member_action, member_range) = load(path)?;
        if member_action != action || member_range != base_range_deg {
            anyhow::bail!(
                "{} was trained in the action space {member_action:?} with the base range \
                 {member_range:?}, but {} in {action:?} with {base_range_deg:?}: an ensemble's \
                 members must act alike",
                path.display(),
                first.display()
            );
        }
        members.push(policy);
    }
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    Ok(Chosen {
        label: format!("ensemble of {} ({})", paths.len(), names.join(", ")),
        controller: Box::new(capture_actor::policy::EnsemblePolicy::new(members)?),
        scripted: false,
        action,
        base_range_deg,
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

/// `--checkpoint FILE` (one or more: an ensemble) or `--policy scripted` (exactly one of
/// the two).
pub fn choose(policy: Option<&str>, checkpoint_paths: &[PathBuf]) -> anyhow::Result<Chosen> {
    match (policy, checkpoint_paths.is_empty()) {
        (Some("scripted"), true) => Ok(scripted()),
        (Some(other), true) => {
            anyhow::bail!("unknown policy `{other}`; use `--policy scripted` or --checkpoint FILE")
        }
        (None, false) => checkpoints(checkpoint_paths),
        (Some(_), false) => anyhow::bail!("give either --checkpoint or --policy, not both"),
        (None, true) => anyhow::bail!("give --checkpoint FILE or --policy scripted"),
    }
}
