//! One builder for one process and many (Acme's pattern).
//!
//! [`Cluster::start`] runs the roles a [`ClusterSpec`] names in this process: the replay
//! server, the learner with its parameters server, and any number of actors. The roles that run
//! here are wired to each other: a learner and actors beside a replay server sample from and
//! insert into it, and actors beside a learner fetch its weights. [`Cluster::join`] stops them
//! in order: the workers (actors, learner) first, once [`Shutdown`] fires, then the servers, so
//! a learner never loses its replay server mid-sample and writes its final checkpoint.
//!
//! `capture train` runs every role on 127.0.0.1 ports the OS picks
//! ([`ClusterSpec::in_process`]); `capture replay`, `capture learner` and `capture actor` each
//! run one, with the others on other machines; the cross-crate tests build theirs the same way.
//!
//! On it, the one training loop of a run in this process ([`training`]: `capture train`
//! runs through it), and the settings such a run is made from ([`train_settings`]). Beside the builder: the named training recipes ([`recipe`]), the metrics
//! record of a training run ([`record`]), what a run directory's `config.json` says about its
//! checkpoints ([`run_config`]) with its JSONL and CSV files ([`metrics_files`]), and
//! the benchmark of a cluster in one process ([`bench`]), what `capture status` reads from
//! running services ([`status`]); and the learning-curve experiments
//! of one process, environment steps and updates in turn ([`experiment`]).

pub mod bench;
mod cluster;
pub mod error;
pub mod experiment;
pub mod metrics_files;
pub mod recipe;
pub mod record;
pub mod run_config;
pub mod shutdown;
pub mod spec;
pub mod status;
pub mod train_settings;
pub mod training;

pub use cluster::Cluster;
pub use error::ClusterError;
pub use recipe::{Recipe, RecipeName};
pub use record::Record;
pub use shutdown::{Shutdown, ShutdownTrigger};
pub use spec::{ClusterSpec, LearnerRole, ReplayRole};
pub use training::{Observer, Outcome, PeriodicEvaluation, Training};
