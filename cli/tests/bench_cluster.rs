//! `capture bench cluster` through the real binary, tiny: one actor of two environments for two
//! seconds after a short warm-up. The JSON report has positive env steps/s and fetch times.

use std::process::Command;

#[test]
fn a_tiny_cluster_bench_reports_positive_rates() {
    let output = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args([
            "bench",
            "cluster",
            "--actors",
            "1",
            "--envs-per-actor",
            "2",
            "--seconds",
            "2",
            "--warmup",
            "512",
            "--fetches",
            "4",
            "--json",
        ])
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let report: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 1, "{report}");
    let row = &rows[0];
    assert_eq!(row["actors"], 1, "{report}");
    let positive = |key: &str| row[key].as_f64().is_some_and(|value| value > 0.0);
    assert!(positive("env_steps_per_s"), "{report}");
    assert!(positive("inserts_per_s"), "{report}");
    assert!(
        row["weight_fetch"]["median_ms"]
            .as_f64()
            .is_some_and(|ms| ms > 0.0),
        "{report}"
    );
    assert!(report["rate_limiter"]["enabled"] == true, "{report}");
}
