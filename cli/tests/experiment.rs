//! `capture experiment learn` on the approach stage, as a real process: a few hundred
//! decisions with the action held for four control periods and the progress term, one of two
//! environments demonstrating, one evaluation before and one after, every metric finite and
//! the options recorded.

use std::process::Command;

fn learn(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["experiment", "learn", "--seeds", "0", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("run capture")
}

#[test]
fn the_approach_experiment_runs_with_held_actions_and_the_progress_term() {
    let out = tempfile::tempdir().expect("tempdir");
    let output = learn(
        out.path(),
        &[
            "--task",
            "approach",
            "--algo",
            "oac",
            "--delta",
            "1",
            "--label",
            "smoke",
            "--arm-action",
            "joint-velocity",
            "--action-repeat",
            "4",
            "--progress-reward",
            "20",
            "--corridor",
            "path",
            "--gamma",
            "0.95",
            "--target-entropy",
            "0",
            "--steps",
            "400",
            "--warmup",
            "200",
            "--eval-every",
            "200",
            "--envs",
            "2",
            "--demonstrators",
            "1",
        ],
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let dir = out.path().join("approach/smoke/seed0");
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).expect("config"))
            .expect("JSON");
    assert_eq!(config["action_repeat"], 4);
    assert_eq!(config["progress_reward"], 20.0);
    assert_eq!(config["corridor"], "path");
    assert_eq!(config["finger_contact"], "end");
    assert_eq!(config["demonstrators"], 1);
    assert_eq!(config["agent"]["gamma"], 0.95);
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let evals: Vec<&serde_json::Value> = lines.iter().filter(|l| l["kind"] == "eval").collect();
    assert_eq!(evals.len(), 3, "at 0, 200 and the final one at 400");
    let last = evals.last().expect("final");
    assert_eq!(last["final"], true);
    assert_eq!(last["env_steps"], 400);
    // Updates start once the replay holds a batch of 256: 145 of them by step 400.
    assert!(last["updates"].as_u64().expect("updates") >= 100);
    for key in [
        "eval_return",
        "critic_loss",
        "alpha",
        "mean_q",
        "entropy",
        "eval_end_d_p_m",
        "eval_end_o_p_rad",
    ] {
        let value = last[key].as_f64().unwrap_or(f64::NAN);
        assert!(value.is_finite(), "{key} = {value}");
    }
    // fig11 starts 1.54 m from P, and a barely trained policy's episode ends far from it.
    let d_p = last["eval_end_d_p_m"].as_f64().expect("d_p");
    assert!(d_p > 0.1 && d_p < 5.0, "end d_p {d_p}");
    // A 20 s episode is 400 control periods: at most 100 decisions of four.
    let episodes: Vec<_> = lines.iter().filter(|l| l["kind"] == "episode").collect();
    assert!(
        !episodes.is_empty(),
        "200 decisions hold at least two episodes"
    );
    for episode in episodes {
        assert!(episode["episode_length"].as_u64().expect("length") <= 100);
    }
    // The demonstrator's 200 decisions: scripted approaches, each ending at the switch.
    let demonstrations: Vec<_> = lines
        .iter()
        .filter(|l| l["kind"] == "demonstration")
        .collect();
    assert!(!demonstrations.is_empty(), "no demonstration ended");
    for demonstration in demonstrations {
        assert_eq!(demonstration["success"], true, "{demonstration}");
        assert_eq!(demonstration["terminated"], true);
    }
    assert!(dir.join("learner.safetensors").is_file());
    // The first evaluation is the best so far by definition; the kept learner is the one of
    // the last evaluation that beat every earlier one.
    assert_eq!(evals[0]["best"], true);
    let best = evals
        .iter()
        .filter(|e| e["best"] == true)
        .map(|e| e["eval_return"].as_f64().expect("return"))
        .collect::<Vec<_>>();
    assert!(best.windows(2).all(|w| w[1] > w[0]), "{best:?}");
    let top = evals
        .iter()
        .map(|e| e["eval_return"].as_f64().expect("return"))
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(best.last().copied(), Some(top));
    assert!(dir.join("best.safetensors").is_file());
}

#[test]
fn held_actions_and_the_progress_term_are_refused_where_they_mean_nothing() {
    let out = tempfile::tempdir().expect("tempdir");
    for extra in [
        &["--action-repeat", "2"][..],
        &["--progress-reward", "1"][..],
        &["--corridor", "path"][..],
        &["--finger-contact", "penalty"][..],
    ] {
        let mut args = vec!["--task", "reacher", "--algo", "sac", "--steps", "10"];
        args.extend_from_slice(extra);
        let output = learn(out.path(), &args);
        assert!(!output.status.success(), "{extra:?} accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains("approach task only"), "{stderr}");
    }
    for (flag, value, message) in [
        ("--progress-reward", "-1", "non-negative"),
        ("--action-repeat", "0", "at least 1"),
        ("--corridor", "point", "use goal or path"),
    ] {
        let output = learn(
            out.path(),
            &[
                "--task", "approach", "--algo", "sac", "--steps", "10", flag, value,
            ],
        );
        assert!(!output.status.success(), "{flag} {value} accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(message), "{flag} {value}: {stderr}");
    }
    for (task, envs, message) in [
        ("reacher", "2", "no scripted expert"),
        ("approach", "1", "must be fewer than envs"),
    ] {
        let output = learn(
            out.path(),
            &[
                "--task",
                task,
                "--algo",
                "sac",
                "--steps",
                "10",
                "--envs",
                envs,
                "--demonstrators",
                "1",
            ],
        );
        assert!(!output.status.success(), "{task} with {envs} envs accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(message), "{task}: {stderr}");
    }
}
