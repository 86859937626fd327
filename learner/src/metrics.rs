//! The learner's Prometheus metrics, described and set to zero before its first update.

/// Describes every metric the learner reports and sets it to zero.
pub fn describe() {
    metrics::describe_counter!(
        "capture_learner_updates_total",
        "Gradient updates since the start."
    );
    metrics::counter!("capture_learner_updates_total").absolute(0);
    let gauges = [
        (
            "capture_learner_weights_version",
            "Latest published weights version.",
        ),
        (
            "capture_learner_updates_per_second",
            "Gradient updates per second, recent.",
        ),
        (
            "capture_learner_wait_fraction",
            "Share of the time the learner waited for batches, recent.",
        ),
        (
            "capture_learner_critic_loss",
            "Twin-Q loss of the latest update.",
        ),
        ("capture_learner_alpha", "Entropy temperature α."),
    ];
    for (name, help) in gauges {
        metrics::describe_gauge!(name, help);
        metrics::gauge!(name).set(0.0);
    }
}
