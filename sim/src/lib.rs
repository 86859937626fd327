//! MuJoCo simulation of the space robot of Peng & Wang (2024) and the targets it captures.
//!
//! Layout:
//! - [`robot`]: Table 1 parameters and the MJCF of the fixed-base 6-DOF arm with its
//!   four-finger, eight-joint end-effector;
//! - [`targets`]: the satellite, plate, rod and irregular targets, with their grasp regions
//!   (Fig. 6) in their own frames;
//! - [`scene`]: composes robot and target into one self-contained MJCF document;
//! - [`physics`]: a compiled scene with named indices, a checked step and the dynamic model
//!   τ = M(q)q̈ + C(q,q̇)q̇ taken from MuJoCo itself;
//! - [`pose`]: poses and the paper's Euler-angle convention;
//! - [`planner`]: where the capture pose g = f(p_t, r_t) comes from (analytic here, the
//!   planning network in `capture-planner`);
//! - [`bench`]: raw physics throughput;
//! - `render` (feature `render`): pictures from MuJoCo's own renderer, headless through EGL.
//!
//! Nothing here knows about networking; the actors and evaluators drive it.

pub mod bench;
pub mod control;
pub mod error;
pub mod ik;
pub mod physics;
pub mod planner;
pub mod pose;
#[cfg(feature = "render")]
pub mod render;
pub mod robot;
pub mod scene;
pub mod targets;
pub mod task;
mod version;

pub use error::SimError;
pub use physics::Physics;
pub use planner::{AnalyticPlanner, CapturePlanner};
pub use pose::Pose;
pub use scene::SceneOptions;
pub use targets::TargetKind;
pub use version::check_mujoco_version;

/// Result type of this crate.
pub type Result<T, E = SimError> = std::result::Result<T, E>;
