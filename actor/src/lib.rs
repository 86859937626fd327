//! The actor and evaluator roles.
//!
//! An actor steps K capture environments ([`capture_sim::task::VecEnv`]), each with its own
//! seed, with random actions until the replay buffer holds the warm-up count (§3.1 step 4) and
//! then with the optimistic exploration policy of the latest weights. It streams batched
//! transitions to the replay server with backpressure, reconnects with exponential backoff
//! and keeps collecting into a bounded local buffer while disconnected.
//!
//! An evaluator fetches weights (the latest, or a given version) and scores the
//! deterministic policy tanh(μ_T) on seeded held-out scenarios.
//!
//! - the [`config`] module holds [`ActorConfig`];
//! - the [`weights`] module fetches and watches weight versions over gRPC;
//! - the [`policy`] module wraps the agent's policy as a
//!   [`capture_sim::task::evaluate::Controller`];
//! - the [`dagger`] module clones the scripted controller in DAgger rounds (no RL term), and
//!   [`imitation`] runs such a run with its checks and writes its directory;
//! - [`evaluation`] scores a weights blob on a held-out set, and [`evaluator`] follows a
//!   learner's weights and scores every new version (`capture evaluate --watch`);
//! - the [`hand_over`] module says where a guided roll-in hands over to the policy;
//! - [`run`] is the actor loop.

pub mod config;
pub mod dagger;
mod error;
pub mod evaluation;
pub mod evaluator;
pub mod hand_over;
pub mod imitation;
pub mod metrics;
pub mod policy;
mod run;
pub mod weights;

pub use config::ActorConfig;
pub use error::ActorError;
pub use run::{ActorStatus, EndCounts, run};
