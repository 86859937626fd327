//! Where the capture pose g = (P | R) comes from: the planning function g = f(p_t, r_t) of
//! §3.2, behind one small trait so that the environment does not care whether g is computed
//! from the grasp region (here) or predicted by the planning network (`capture-planner`).

use crate::pose::Pose;
use crate::targets::TargetKind;
use crate::{Result, SimError};

/// Maps a target's type and pose to a capture pose g = (P | R) of the `grasp_center` site.
///
/// The returned g may be any one of the target's equivalent grasps
/// ([`crate::targets::GraspRegion::equivalents_of`] gives the others); the environment picks
/// the one nearest the hand at the start of an episode.
pub trait CapturePlanner: Send + Sync + std::fmt::Debug {
    /// Short name for reports and configs (`analytic`, `network`).
    fn name(&self) -> &str;

    /// g for a `kind` target at `target` (world frame). Fails on a non-finite pose.
    fn plan(&self, kind: TargetKind, target: &Pose) -> Result<Pose>;
}

/// g read off the target's grasp region (Fig. 6): a fixed rigid transform of the target pose.
#[derive(Debug, Clone, Copy, Default)]
pub struct AnalyticPlanner;

impl CapturePlanner for AnalyticPlanner {
    fn name(&self) -> &str {
        "analytic"
    }

    fn plan(&self, kind: TargetKind, target: &Pose) -> Result<Pose> {
        check_finite(target)?;
        Ok(kind.grasp_region().capture_pose(target))
    }
}

/// Refuses a pose with NaN or infinite entries.
pub fn check_finite(pose: &Pose) -> Result<()> {
    let q = pose.rotation.quaternion();
    let finite = pose.position.iter().all(|v| v.is_finite())
        && [q.w, q.i, q.j, q.k].iter().all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(SimError::InvalidPose(format!(
            "target pose {:?} is not finite",
            pose.to_xyz_euler()
        )))
    }
}
