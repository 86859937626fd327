//! The learner role (paper §3.1 steps 6–7): it samples the replay server with prefetch, so the
//! next batch is in flight while the current OAC update runs, publishes weights every
//! `publish_every` updates into a [`ParameterStore`] (served over `capture.learner.v1`), and
//! checkpoints its weights, Adam moments, α, counters and noise RNG so that a restart resumes
//! exactly where it stopped.
//!
//! - the [`config`] module holds [`LearnerConfig`];
//! - the [`engine`] module runs the updates on the configured [`Backend`](config::Backend): the
//!   fused CPU kernels, or candle's autograd, on CUDA with the `cuda` feature;
//! - the [`checkpoint`] module puts weights and counters on disk;
//! - the [`versions`] module hands out weights versions that a restart never reissues;
//! - [`run`] is the loop and [`serve_parameters`] the weights server.

pub mod checkpoint;
pub mod config;
pub mod engine;
mod error;
pub mod metrics;
mod run;
mod serve;
pub mod versions;

pub use capture_replay::parameters::ParameterStore;
pub use config::{Backend, LearnerConfig};
pub use error::LearnerError;
pub use run::{LearnerStatus, run};
pub use serve::{PUBLISHING_REFUSED, serve_parameters};
