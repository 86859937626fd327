//! The replay server of capture.
//!
//! Actors stream columnar transition batches in over gRPC
//! (`capture.replay.v1.Replay`, see `capture-proto`); the learner samples
//! uniform batches out; a samples-per-insert rate limiter paces both.
//!
//! Layout:
//! - [`config`]: [`ReplayConfig`], every setting with typed defaults.
//! - [`error`]: [`ReplayError`] and [`error::to_status`], the one mapping to gRPC codes.
//! - [`batch`]: [`Transitions`], decoding and validation of wire batches.
//! - [`buffer`]: [`buffer::RingBuffer`], columnar copy-on-write segments.
//! - [`rate_limiter`]: the Reverb-style samples-per-insert limiter.
//! - [`table`]: [`Table`], buffer + limiter + RNG behind one short lock.
//! - [`insert_log`]: the opt-in durable mode, an fsynced append-only log replayed on start.
//! - [`checkpoint`]: the file format, atomic writes and restore.
//! - [`listener`]: the bounded accept loop every server takes connections through.
//! - [`auth`]: bearer-token interceptor (write and read-only tokens).
//! - [`server`]: the tonic service and [`serve`], which takes a bound listener.
//! - [`schedule`]: periodic checkpoints.
//! - [`parameters`]: a reusable in-memory `capture.learner.v1.Parameters` server.
//! - [`reflection`]: server reflection, v1 and v1alpha, listing what a server serves.
//! - [`client`]: [`ReplayClient`] for actors and the learner.
//! - [`bench`]: loopback throughput measurement.

pub mod auth;
pub mod batch;
pub mod bench;
pub mod buffer;
pub mod checkpoint;
pub mod client;
pub mod config;
pub mod error;
pub mod insert_log;
pub mod listener;
pub mod metrics;
pub mod parameters;
pub mod rate_limiter;
pub mod reflection;
pub mod schedule;
pub mod server;
pub mod table;
pub mod tls;
pub mod transport;

pub use batch::{BatchLimits, Transition, Transitions};
pub use client::{ClientConfig, ReplayClient};
pub use config::ReplayConfig;
pub use error::ReplayError;
pub use server::serve;
pub use table::Table;
