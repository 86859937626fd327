//! The OAC agent (paper §3.3–3.4): twin-Q critics with target copies, a tanh-Gaussian policy,
//! automatic temperature and the optimistic exploration shift, in candle. It does not depend on
//! tonic or MuJoCo.
//!
//! Layout:
//! - [`config`]: [`OacConfig`] (every hyperparameter) and its [`Preset`]s; [`Dims`].
//! - [`batch`]: [`Batch`], the named f32 columns of a minibatch.
//! - [`mlp`], [`policy`], [`critic`]: the networks; parameter names are in [`weights`].
//! - [`losses`]: critic target, the three losses, Polyak, gradient norms — pure functions.
//! - [`learner`] and [`update`]: [`Learner`] state and [`Learner::update`] → [`UpdateMetrics`].
//! - [`fused`]: [`FusedLearner`], the same update hand-written over flat CPU buffers (about 2×
//!   faster than [`Learner`] on the CPU; see `agent/PERF.md`), tested against [`Learner`].
//! - [`exploration`]: Q_UB, its gradient and the KL-bounded mean shift μ_E.
//! - [`cloning`]: [`Cloning`](cloning::Cloning), behaviour cloning of the policy alone on
//!   expert-labelled rows (pre-training, DAgger).
//! - [`actor`]: [`Actor`], what an environment worker holds (policy + both critics).
//! - [`backend`]: [`Backend`], fused or candle, wherever a caller can choose.
//! - [`weights`]: names, seeded init, safetensors blobs (actor and learner);
//!   [`checkpoint_state`]: the Adam and RNG record a learner checkpoint carries (either learner).
//! - [`noise`], [`device`], [`error`]; [`bench`](mod@bench): learner and actor throughput;
//!   [`cloning_bench`]: behaviour cloning's steps/s, candle against fused.
//!
//! Shapes: B rows (transitions or observations), `obs_dim`, `act_dim` (|A|); actions are in
//! (−1, 1) after tanh. All parameters are f32.

pub mod actor;
mod adam;
pub mod backend;
pub mod batch;
pub mod bench;
pub mod checkpoint_state;
pub mod cloning;
pub mod cloning_bench;
pub mod config;
pub mod critic;
pub mod device;
pub mod error;
pub mod exploration;
pub mod fused;
pub mod learner;
pub mod losses;
pub mod mlp;
pub mod noise;
pub mod policy;
pub mod update;
pub mod weights;

pub use actor::Actor;
pub use backend::Backend;
pub use batch::{Batch, BatchTensors, expert_extras_dim};
pub use config::{CAPTURE_DIMS, Dims, OacConfig, Preset};
pub use device::default_device;
pub use error::{AgentError, Result};
pub use fused::{FusedActor, FusedLearner};
pub use learner::Learner;
pub use update::UpdateMetrics;
