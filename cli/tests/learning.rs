//! Both learner backends learn: a seeded run of `capture experiment learn` on the MuJoCo reacher
//! (OAC with δ = 1, the shipped network sizes and batch) whose deterministic evaluation return
//! must rise from a random policy's, about −10.5, past a stated bar.
//!
//! The bar comes from the recorded curves of `docs/experiments/reacher-40k/`: at 12 000
//! environment steps all six seeds (OAC δ = 1 and SAC, seeds 0–2) scored between −6.2 and
//! −5.0. The test asks for −7.5 or better at the last two evaluations, and a rise of at least 3.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The bar on the best of the last two evaluation returns.
const BAR: f64 = -7.5;
/// The least rise from the first evaluation (the random initial policy).
const RISE: f64 = 3.0;

fn metrics_file(dir: &Path) -> Option<PathBuf> {
    for entry in std::fs::read_dir(dir).ok()?.flatten() {
        let path = entry.path();
        if path.is_dir() {
            if let Some(found) = metrics_file(&path) {
                return Some(found);
            }
        } else if path.file_name().is_some_and(|n| n == "metrics.jsonl") {
            return Some(path);
        }
    }
    None
}

fn learns_the_reacher(backend: &str) {
    let out = tempfile::tempdir().expect("tempdir");
    let output = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args([
            "experiment",
            "learn",
            "--task",
            "reacher",
            "--algo",
            "oac",
            "--delta",
            "1",
            "--seeds",
            "0",
            "--steps",
            "12000",
            "--learner-backend",
            backend,
            "--out",
        ])
        .arg(out.path())
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture experiment learn");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let path = metrics_file(out.path()).expect("a metrics.jsonl");
    let returns: Vec<f64> = std::fs::read_to_string(&path)
        .expect("metrics")
        .lines()
        .map(|line| serde_json::from_str::<serde_json::Value>(line).expect("JSON line"))
        .filter(|line| line["kind"] == "eval")
        .map(|line| line["eval_return"].as_f64().expect("a finite return"))
        .collect();
    assert!(returns.len() >= 10, "{returns:?}");
    let first = returns[0];
    let last = returns[returns.len() - 2..]
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        last >= BAR && last - first >= RISE,
        "{backend}: the evaluation return went from {first:.2} to {last:.2} (bar {BAR}, rise \
         {RISE}): {returns:?}"
    );
}

#[test]
fn the_fused_learner_learns_the_reacher() {
    learns_the_reacher("fused");
}

#[test]
fn the_candle_learner_learns_the_reacher() {
    learns_the_reacher("candle");
}
