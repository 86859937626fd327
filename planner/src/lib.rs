//! Capture pose planning (Peng & Wang 2024, §3.2): g = (P | R) = f(p_t, r_t).
//!
//! Layout:
//! - [`dataset`]: target poses sampled across the capture range, each annotated in MuJoCo with
//!   the grasp of its region (Fig. 6), checked for reach by inverse kinematics and for a
//!   collision-free pre-grasp; written as `manifest.json` + `samples.jsonl`;
//! - [`network`]: the candle MLP (target type, p_t, r_t) → (P, 6D rotation), orthonormalised
//!   into R, and [`NetworkPlanner`], the [`capture_sim::CapturePlanner`] the environment calls;
//! - [`train`]: fitting the network with a loss invariant to the target's symmetries;
//! - [`eval`]: position and orientation errors against the annotation, and the share of
//!   predicted grasps inverse kinematics reaches, and [`eval_table`]: their text table;
//! - [`choice`]: `planner = "network" | "analytic"` as the configs write it, and the shipped
//!   weights.
//!
//! The crate exists so that `capture-sim` stays free of candle: the simulation defines the
//! planner trait and the analytic planner, and this crate adds the learned one.

pub mod choice;
pub mod dataset;
mod error;
pub mod eval;
pub mod eval_table;
pub mod network;
pub mod train;

pub use choice::{PlannerKind, SHIPPED_WEIGHTS, build};
pub use error::PlannerError;
pub use network::NetworkPlanner;

/// Result type of this crate.
pub type Result<T, E = PlannerError> = std::result::Result<T, E>;
