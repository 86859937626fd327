//! The capture task (paper §2.1, §3.5, §3.6, §4.1): an environment with the shape users know
//! from Gymnasium and dm_control.
//!
//! - [`action`]: what the policy's arm actions command (torques, joint speeds, a twist);
//! - [`config`]: every coefficient and threshold, in one typed struct;
//! - [`scenario`]: named scenarios of the paper and the seeded sampler;
//! - [`observation`]: the state vector and the index of every entry;
//! - [`perturbation`]: spin, drift, unknown masses, a wrong model, noisy and late sensing;
//! - [`reward`]: r = k_t r_t + k_p r_p + k_g r_g as a pure function;
//! - [`env`]: `reset(seed, scenario)` and `step(action)`, two stages, termination vs truncation;
//! - [`vec_env`]: N environments stepped together on worker threads;
//! - [`stage`]: the two stages of §4.1;
//! - [`scripted`]: a classical controller that solves the task without learning, with
//!   [`joint_path`] planning its way around the target and [`detour`] bending a straight
//!   route away from it, and its settings in [`scripted_config`];
//! - [`labelled`]: episodes labelled by the scripted controller, whoever acts (behaviour
//!   cloning, DAgger);
//! - [`evaluate`]: held-out scoring per scenario and target type ([`distribution`] holds the
//!   statistics);
//! - [`trajectory`]: one episode recorded step by step (Figs. 9–13), and [`strategy`]: the
//!   measured Table 3 read from it;
//! - [`rollout`]: one episode of `capture env rollout`, with an optional scripted lead up to
//!   a hand-over distance, and uniform random actions.

pub mod action;
pub mod config;
pub mod detour;
pub mod distribution;
pub mod env;
pub mod evaluate;
pub mod joint_path;
pub mod labelled;
pub mod observation;
pub mod perturbation;
pub mod reward;
pub mod rollout;
pub mod scenario;
pub mod scripted;
pub mod scripted_config;
pub mod stage;
pub mod strategy;
pub mod trajectory;
pub mod vec_env;

pub use config::TaskConfig;
pub use env::{CaptureEnv, EndReason, Stage, StepInfo, StepResult};
pub use observation::{ACT_DIM, OBS_DIM};
pub use scenario::{Scenario, ScenarioSpec};
pub use vec_env::VecEnv;
