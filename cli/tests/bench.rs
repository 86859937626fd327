//! `capture bench cluster` and `capture bench learner` through the real binary, tiny, with
//! their JSON reports checked.
//!
//! The cluster bench runs one actor of two environments for two seconds after a short warm-up;
//! its report has positive env steps/s and fetch times. The learner bench runs one round of two
//! updates at batch 32 without torch; its report carries the rate, the update's matmul FLOPs for
//! that batch, the achieved GFLOP/s and the practical peak it is set against.

use std::process::Command;

/// Runs `capture bench ARGS --json` and parses its one JSON object.
fn bench_json(args: &[&str]) -> serde_json::Value {
    let output = Command::new(env!("CARGO_BIN_EXE_capture"))
        .arg("bench")
        .args(args)
        .arg("--json")
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(stdout.trim()).expect("one JSON object")
}

#[test]
fn a_tiny_cluster_bench_reports_positive_rates() {
    let report = bench_json(&[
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
    ]);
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

#[test]
fn a_tiny_learner_bench_reports_its_work_against_the_peak() {
    let report = bench_json(&[
        "learner",
        "--threads",
        "1",
        "--rounds",
        "1",
        "--updates-per-round",
        "2",
        "--batch",
        "32",
        "--no-torch",
    ]);
    let number = |key: &str| report[key].as_f64().unwrap_or(f64::NAN);
    assert!(number("updates_per_s") > 0.0, "{report}");
    // Every product scales with the batch: 683 933 696 FLOPs at 256 rows is 85 491 712 at 32.
    assert_eq!(report["matmul_flops_per_update"], 85_491_712, "{report}");
    let expected = number("updates_per_s") * 85_491_712.0 / 1e9;
    assert!(
        (number("gflops_per_s") - expected).abs() < 1e-9 * expected.max(1.0),
        "{report}"
    );
    assert!(number("peak_matmul_gflops_per_s") > 0.0, "{report}");
    let fraction = number("gflops_per_s") / number("peak_matmul_gflops_per_s");
    assert!(
        (number("fraction_of_peak") - fraction).abs() < 1e-9,
        "{report}"
    );
    assert!(report["cpu_simd"].is_string(), "{report}");
    assert!(report["torch_updates_per_s"].is_null(), "{report}");
    assert_eq!(report["torch_note"], "skipped (--no-torch)", "{report}");
}

#[test]
fn a_tiny_cloning_bench_reports_both_engines_and_their_ratio() {
    let report = bench_json(&[
        "cloning",
        "--threads",
        "1",
        "--rounds",
        "1",
        "--steps-per-round",
        "2",
        "--batch",
        "16",
    ]);
    let engines = report["engines"].as_array().expect("engines");
    let rate = |name: &str| {
        engines
            .iter()
            .find(|row| row["engine"] == name)
            .and_then(|row| row["median_steps_per_s"].as_f64())
            .unwrap_or(f64::NAN)
    };
    assert!(rate("candle") > 0.0 && rate("fused") > 0.0, "{report}");
    let ratio = report["fused_to_candle"].as_f64().expect("ratio");
    assert!(
        (ratio - rate("fused") / rate("candle")).abs() < 1e-9 * ratio,
        "{report}"
    );
    assert_eq!(report["config"]["batch"], 16, "{report}");
    assert!(
        report["cpu_model"].is_string() && report["cpu_simd"].is_string(),
        "{report}"
    );
}
