//! The actor's Prometheus metrics, described and set to zero before its first step.

/// Describes every metric an actor reports and sets it to zero.
pub fn describe() {
    metrics::describe_counter!(
        "capture_actor_env_steps_total",
        "Environment steps since the start."
    );
    metrics::counter!("capture_actor_env_steps_total").absolute(0);
    let gauges = [
        (
            "capture_actor_env_steps_per_second",
            "Environment steps per second, recent.",
        ),
        (
            "capture_actor_episode_return",
            "Mean return of recent policy episodes.",
        ),
        (
            "capture_actor_success_rate",
            "Share of recent policy episodes that captured.",
        ),
        (
            "capture_actor_enclose_rate",
            "Share of recent policy episodes that reached the enclose stage.",
        ),
    ];
    for (name, help) in gauges {
        metrics::describe_gauge!(name, help);
        metrics::gauge!(name).set(0.0);
    }
}
