//! What a checkpoint says about itself, or its run directory says about it: the run manifest
//! records the network sizes, the action space, the robot's base range and any frozen base
//! network the policy was trained with. `capture train` and `capture imitate` write it into
//! the checkpoint's own safetensors header (under
//! [`capture_agent::checkpoint_state::RUN_CONFIG_KEY`]), so a file copied anywhere keeps it;
//! the `config.json` a run wrote in a directory above the checkpoint (`capture experiment
//! learn`'s, and every run's from before the header carried it) is read where the header has
//! none. Evaluation, rendering and residual training read them here.

use std::path::{Path, PathBuf};

use capture_actor::policy::BasePolicyConfig;
use capture_agent::OacConfig;
use capture_sim::task::action::{ActionConfig, ArmAction};

use crate::ClusterError;

type Result<T> = std::result::Result<T, ClusterError>;

fn invalid(path: &Path, message: String) -> ClusterError {
    ClusterError::RunConfig {
        path: path.display().to_string(),
        message,
    }
}

/// The largest safetensors header read for its run manifest, bytes (a learner checkpoint's is
/// a few kB; anything far larger is not one of ours).
const MAX_HEADER_BYTES: u64 = 16 << 20;

/// The run manifest in `checkpoint`'s safetensors header, if the file is readable safetensors
/// and has one: `None` for a missing or foreign file (its loader says what is wrong with it),
/// an error for a manifest that is not JSON.
pub fn header_manifest(checkpoint: &Path) -> Result<Option<serde_json::Value>> {
    use std::io::Read;
    let Ok(mut file) = std::fs::File::open(checkpoint) else {
        return Ok(None);
    };
    let mut length = [0u8; 8];
    if file.read_exact(&mut length).is_err() {
        return Ok(None);
    }
    let length = u64::from_le_bytes(length);
    if length > MAX_HEADER_BYTES {
        return Ok(None);
    }
    let mut header = Vec::with_capacity(length as usize);
    if file.take(length).read_to_end(&mut header).is_err() || header.len() as u64 != length {
        return Ok(None);
    }
    let Ok(header) = serde_json::from_slice::<serde_json::Value>(&header) else {
        return Ok(None);
    };
    let key = capture_agent::checkpoint_state::RUN_CONFIG_KEY;
    let Some(text) = header
        .get("__metadata__")
        .and_then(|m| m.get(key))
        .and_then(|v| v.as_str())
    else {
        return Ok(None);
    };
    serde_json::from_str(text).map(Some).map_err(|e| {
        invalid(
            checkpoint,
            format!("the header's {key} record is not JSON: {e}"),
        )
    })
}

/// The section `pick` chooses of the run manifest in `checkpoint`'s own header, else of the
/// nearest `config.json` in a directory above it that has it: where it was read, and that
/// section.
fn run_config_section(
    checkpoint: &Path,
    pick: impl Fn(&serde_json::Value) -> Option<&serde_json::Value>,
) -> Result<Option<(PathBuf, serde_json::Value)>> {
    if let Some(manifest) = header_manifest(checkpoint)?
        && let Some(section) = pick(&manifest)
    {
        return Ok(Some((checkpoint.to_owned(), section.clone())));
    }
    for dir in checkpoint.ancestors().skip(1) {
        let path = dir.join("config.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| invalid(&path, format!("not JSON: {e}")))?;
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
pub fn oac_config_for(checkpoint: &Path) -> Result<OacConfig> {
    match run_config_section(checkpoint, |v| v.get("oac").or_else(|| v.get("agent")))? {
        Some((path, oac)) => serde_json::from_value(oac).map_err(|e| {
            invalid(
                &path,
                format!("the agent section (`oac` or `agent`) is invalid: {e}"),
            )
        }),
        None => Ok(OacConfig::oac_reference()),
    }
}

/// The action space a checkpoint was trained in: `train_task.action` of the run's
/// `config.json` above it (a run written before action spaces existed trained with torques),
/// or the `arm_action` of one that `capture experiment learn` wrote (its task is the
/// library's default but for the arm action); `None` without a run config.
pub fn action_config_for(checkpoint: &Path) -> Result<Option<ActionConfig>> {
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
            .map_err(|e| invalid(&path, format!("the arm_action is invalid: {e}")))?;
        return Ok(Some(ActionConfig {
            arm,
            ..ActionConfig::default()
        }));
    }
    match task.get("action") {
        Some(action) => serde_json::from_value(action.clone())
            .map(Some)
            .map_err(|e| invalid(&path, format!("the task action is invalid: {e}"))),
        None => Ok(Some(ActionConfig {
            arm: ArmAction::Torque,
            ..ActionConfig::default()
        })),
    }
}

/// The base joint range of the robot a checkpoint was trained on: `train_task.base_range_deg`
/// (or `task.base_range_deg`) of the run's `config.json` above it; `None` where no run config
/// records one (runs written before the range was a setting had ±180°, the default).
pub fn base_range_for(checkpoint: &Path) -> Result<Option<f64>> {
    let Some((path, degrees)) = run_config_section(checkpoint, |v| {
        v.get("train_task")
            .or_else(|| v.get("task").filter(|t| t.is_object()))
            .and_then(|task| task.get("base_range_deg"))
    })?
    else {
        return Ok(None);
    };
    degrees.as_f64().map(Some).ok_or_else(|| {
        invalid(
            &path,
            format!("the base_range_deg is not a number: {degrees}"),
        )
    })
}

/// The frozen network a checkpoint's policy was trained as a residual on: `base_policy` of
/// the run's `config.json` above it (`capture train --base-policy`); `None` where it has none.
pub fn base_policy_for(checkpoint: &Path) -> Result<Option<BasePolicyConfig>> {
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
            .map_err(|e| invalid(&path, format!("the base_policy is invalid: {e}"))),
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

    /// A checkpoint file whose header carries the run manifest is read from it wherever it is
    /// copied, ahead of any `config.json` above it; a manifest that is not JSON is an error
    /// naming the file.
    #[test]
    fn the_manifest_in_the_checkpoint_header_comes_first() {
        let dir = tempfile::tempdir().expect("tempdir");
        let agent = OacConfig {
            hidden_sizes: [64, 32],
            ..OacConfig::oac_reference()
        };
        let manifest = serde_json::json!({
            "oac": agent,
            "train_task": {"action": {"arm": "grasp_twist"}, "base_range_deg": 270.0},
            "base_policy": null,
        });
        let write = |record: &str| {
            let header = serde_json::json!({"__metadata__": {
                capture_agent::checkpoint_state::RUN_CONFIG_KEY: record,
            }})
            .to_string();
            let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
            bytes.extend_from_slice(header.as_bytes());
            let path = dir.path().join("copied.safetensors");
            std::fs::write(&path, bytes).expect("write");
            path
        };
        // A config.json beside it that says otherwise is not read.
        std::fs::write(
            dir.path().join("config.json"),
            serde_json::json!({"train_task": {"base_range_deg": 180.0}}).to_string(),
        )
        .expect("write");
        let checkpoint = write(&manifest.to_string());
        assert_eq!(oac_config_for(&checkpoint).expect("agent"), agent);
        assert_eq!(
            action_config_for(&checkpoint)
                .expect("readable")
                .map(|a| a.arm),
            Some(ArmAction::GraspTwist)
        );
        assert_eq!(base_range_for(&checkpoint).expect("readable"), Some(270.0));
        assert_eq!(base_policy_for(&checkpoint).expect("readable"), None);

        let checkpoint = write("{not json");
        let error = oac_config_for(&checkpoint).expect_err("a broken record");
        assert!(
            format!("{error:#}").contains("copied.safetensors"),
            "{error:#}"
        );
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
