//! `capture planner …` and `--planner` as a user meets them: bad input is refused with a
//! message that names it, and the process exits with failure instead of panicking.

use std::process::Command;

fn capture(args: &[&str]) -> (bool, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    (output.status.success(), stderr)
}

#[test]
fn bad_planner_input_is_refused_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("data");
    let out = out.to_str().expect("utf-8 path");

    let (ok, stderr) = capture(&[
        "planner", "dataset", "--target", "asteroid", "--count", "1", "--out", out,
    ]);
    assert!(
        !ok && stderr.contains("unknown target `asteroid`"),
        "{stderr}"
    );

    let (ok, stderr) = capture(&["planner", "eval", "--data", out]);
    assert!(!ok && stderr.contains("manifest.json"), "{stderr}");

    let missing = dir.path().join("missing.safetensors");
    let missing = missing.to_str().expect("utf-8 path");
    let (ok, stderr) = capture(&["env", "rollout", "--planner-weights", missing]);
    assert!(!ok && stderr.contains("missing.safetensors"), "{stderr}");

    let (ok, stderr) = capture(&["env", "rollout", "--planner", "learned"]);
    assert!(!ok && stderr.contains("learned"), "{stderr}");
}

#[test]
fn a_rollout_runs_with_either_planner() {
    for planner in ["network", "analytic"] {
        let output = Command::new(env!("CARGO_BIN_EXE_capture"))
            .args([
                "env",
                "rollout",
                "--scenario",
                "fig11",
                "--json",
                "--planner",
                planner,
            ])
            .env("RUST_LOG", "error")
            .output()
            .expect("run capture");
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let stdout = String::from_utf8_lossy(&output.stdout);
        let summary = stdout.lines().last().expect("a summary line");
        assert!(summary.contains("\"record\":\"summary\""), "{summary}");
    }
}
