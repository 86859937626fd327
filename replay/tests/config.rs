//! A config is refused when it loads, not when a request fails: `max_batch` rows must fit in
//! `max_message_bytes`, or a full `Sample` would consume the rate limiter and the RNG and
//! then fail with OUT_OF_RANGE.
#![allow(clippy::unwrap_used)]

use capture_replay::config::{SAMPLE_FRAMING_BYTES, SAMPLE_INDEX_BYTES};
use capture_replay::{ReplayConfig, ReplayError};

#[tokio::test]
async fn a_max_batch_whose_sample_exceeds_max_message_bytes_is_refused_naming_both() {
    // The defaults: obs 60, act 14, rows of 548 bytes, 8 MiB messages.
    let config = ReplayConfig::from_toml_str("max_batch = 20000\n").unwrap_err();
    let ReplayError::Config(message) = &config else {
        panic!("not a config error: {config}");
    };
    for number in ["20000", "548", &(8u64 << 20).to_string()] {
        assert!(message.contains(number), "{number} missing from: {message}");
    }

    // The server refuses to start on it, before serving anything.
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let config = ReplayConfig {
        max_batch: 20_000,
        ..ReplayConfig::default()
    };
    let refused = capture_replay::serve(listener, config, std::future::pending())
        .await
        .unwrap_err();
    assert!(matches!(refused, ReplayError::Config(_)), "{refused}");
}

#[test]
fn the_largest_max_batch_that_fits_is_accepted_and_one_more_is_not() {
    let config = ReplayConfig::default();
    let per_row = config.transition_bytes() + SAMPLE_INDEX_BYTES;
    let fits = (config.max_message_bytes as u64 - SAMPLE_FRAMING_BYTES) / per_row;
    let at = ReplayConfig {
        max_batch: fits as u32,
        ..ReplayConfig::default()
    };
    assert!(at.validate().is_ok(), "{:?}", at.validate());
    let over = ReplayConfig {
        max_batch: fits as u32 + 1,
        ..ReplayConfig::default()
    };
    assert!(over.validate().is_err());
}
