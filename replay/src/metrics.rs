//! The replay server's Prometheus metrics, described and set to zero before the first insert so
//! that a scrape of an idle server lists every one of them.

/// Describes every metric the replay table reports and sets it to zero.
pub fn describe() {
    let counters = [
        (
            "capture_replay_inserted_transitions_total",
            "Transitions inserted since the start.",
        ),
        (
            "capture_replay_sampled_transitions_total",
            "Transitions sampled since the start.",
        ),
    ];
    for (name, help) in counters {
        metrics::describe_counter!(name, help);
        metrics::counter!(name).absolute(0);
    }
    let gauges = [
        ("capture_replay_size", "Transitions held now."),
        (
            "capture_replay_fill",
            "Share of the capacity held now, 0 to 1.",
        ),
        (
            "capture_replay_rate_limiter_insert_waits",
            "Inserts that waited for the rate limiter.",
        ),
        (
            "capture_replay_rate_limiter_sample_waits",
            "Samples that waited for the rate limiter.",
        ),
    ];
    for (name, help) in gauges {
        metrics::describe_gauge!(name, help);
        metrics::gauge!(name).set(0.0);
    }
}
