//! Which planner gives the environment its g, as the configs write it:
//! `planner = "network"` (the paper's way, the default) or `"analytic"`, and
//! `planner_weights = "path.safetensors"` (absent: the weights shipped in this crate,
//! `planner/planner.safetensors`, built into the binary).

use crate::{NetworkPlanner, Result};
use capture_sim::{AnalyticPlanner, CapturePlanner};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// The trained planner for the four target types that ships with the repository (how it was
/// made: `planner/README.md`).
pub const SHIPPED_WEIGHTS: &[u8] = include_bytes!("../planner.safetensors");

/// Where g comes from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlannerKind {
    /// The planning network g = f(p_t, r_t) of §3.2.
    #[default]
    Network,
    /// The grasp region of the target (Fig. 6), applied exactly.
    Analytic,
}

impl std::str::FromStr for PlannerKind {
    type Err = crate::PlannerError;
    fn from_str(text: &str) -> Result<Self> {
        match text {
            "network" => Ok(Self::Network),
            "analytic" => Ok(Self::Analytic),
            other => Err(crate::PlannerError::Invalid(format!(
                "unknown planner `{other}`; expected `network` or `analytic`"
            ))),
        }
    }
}

/// The planner of `kind`; `weights` replaces the shipped network (ignored for `analytic`).
pub fn build(kind: PlannerKind, weights: Option<&Path>) -> Result<Arc<dyn CapturePlanner>> {
    Ok(match kind {
        PlannerKind::Analytic => Arc::new(AnalyticPlanner),
        PlannerKind::Network => Arc::new(match weights {
            Some(path) => NetworkPlanner::load(path)?,
            None => NetworkPlanner::from_bytes(SHIPPED_WEIGHTS)?,
        }),
    })
}
