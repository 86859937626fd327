//! The trajectory recorder, the measured Table 3 and the evaluation's JSON, on real MuJoCo.

use capture_sim::task::evaluate::{self, Scripted};
use capture_sim::task::scenario;
use capture_sim::task::strategy;
use capture_sim::task::trajectory::{self, Trajectory};
use capture_sim::task::{CaptureEnv, EndReason, Stage, TaskConfig};

fn record_fig11() -> Trajectory {
    let spec = scenario::find("fig11", &[]).expect("built in");
    let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
    let mut seen = 0;
    let trajectory = trajectory::record(
        &mut env,
        &mut Scripted::default(),
        "scripted",
        &spec,
        0,
        |env, row| {
            // The hook sees the environment in the state of the row it is given.
            let physics = env.physics().expect("an episode");
            assert_eq!(physics.time(), row.time_s);
            assert_eq!(row.step, seen);
            seen += 1;
            Ok(())
        },
    )
    .expect("record");
    assert_eq!(seen, trajectory.steps.len());
    trajectory
}

#[test]
fn recorded_rows_are_the_environment_steps_replayed() {
    let trajectory = record_fig11();
    let steps = &trajectory.steps;
    assert!(steps.len() > 10, "{} rows", steps.len());
    assert_eq!((steps[0].step, steps[0].time_s), (0, 0.0));
    assert_eq!(steps[0].stage, Stage::Approach);

    // Replaying the recorded actions in a fresh environment gives the same rows.
    let spec = scenario::find("fig11", &[]).expect("built in");
    let config = TaskConfig::default();
    let mut env = CaptureEnv::new(config.clone()).expect("env");
    env.reset(0, &spec).expect("reset");
    let mut last_end = None;
    for row in &steps[1..] {
        let result = env.step(&row.action).expect("step");
        let info = &result.info;
        assert_eq!(row.step, info.step);
        assert_eq!(row.time_s, info.time);
        assert_eq!(row.stage, info.stage);
        assert_eq!(row.arm_q_rad[..], info.joint_positions[..6]);
        assert_eq!(row.arm_qdot_rad_per_s[..], info.joint_velocities[..6]);
        for i in 0..4 {
            assert_eq!(row.finger_q_rad[i][0], info.joint_positions[6 + 2 * i]);
            assert_eq!(row.finger_q_rad[i][1], info.joint_positions[7 + 2 * i]);
            assert_eq!(
                row.finger_qdot_rad_per_s[i][1],
                info.joint_velocities[7 + 2 * i]
            );
        }
        assert_eq!(row.ee_pose, info.ee_pose);
        assert_eq!(row.target_pose, info.target_pose);
        assert_eq!(row.planned_pose, info.planned_pose);
        assert_eq!((row.d_p_m, row.o_p_rad), (info.d_p, info.o_p));
        assert_eq!(row.finger_contact, info.contacts.finger);
        assert_eq!(row.contact_points, info.contacts.points);
        assert_eq!(row.max_contact_force_n, info.contacts.max_normal_force);
        assert_eq!(row.reward, result.reward);
        let r = &config.reward;
        let total = r.k_t * row.r_t + r.k_p * row.r_p + r.k_g * row.r_g;
        assert!(
            (total - row.reward).abs() < 1e-9,
            "{total} vs {}",
            row.reward
        );
        let distance = (0..3)
            .map(|k| (row.ee_pose[k] - row.target_pose[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((distance - row.ee_target_distance_m).abs() < 1e-12);
        last_end = info.end;
    }
    assert_eq!(last_end, trajectory.end);

    // One CSV line per row, every line as wide as the header.
    let csv = trajectory.to_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), steps.len() + 1);
    let columns = trajectory::csv_header().len();
    assert!(lines.iter().all(|l| l.split(',').count() == columns));
    assert!(lines[0].starts_with("step,time_s,stage,arm_q1_rad"));
}

#[test]
fn table3_reads_the_scripted_capture_of_fig11() {
    let trajectory = record_fig11();
    // The scripted baseline captures fig11 (README); the measures must say how.
    assert_eq!(trajectory.end, Some(EndReason::Success));
    let measured = strategy::measure(&trajectory);
    let switch = trajectory
        .steps
        .iter()
        .find(|s| s.stage == Stage::Enclose)
        .expect("an enclose stage");
    assert_eq!(measured.approach_time_s, Some(switch.time_s));
    assert_eq!(measured.switch_position_error_mm, Some(switch.d_p_m * 1e3));
    let mut order = measured.finger_contact_order.clone();
    order.sort();
    assert_eq!(order, [1, 2, 3, 4], "all four fingers touched");
    let spread = measured.finger_contact_spread_s.expect("all four touched");
    let firsts: Vec<f64> = measured
        .finger_first_contact_s
        .iter()
        .map(|t| t.expect("touched"))
        .collect();
    let (lo, hi) = firsts.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &t| {
        (lo.min(t), hi.max(t))
    });
    assert!((spread - (hi - lo)).abs() < 1e-12);
    assert!(measured.all_fingers_after_s.expect("all four at once") >= hi - 1e-12);
    assert_eq!(measured.final_fingers_touching, 4);
    assert!(measured.final_contact_points >= 4);
    assert!(measured.drift_in_hand_mm.is_some_and(|d| d.is_finite()));
    let peak = trajectory
        .steps
        .iter()
        .map(|s| s.max_contact_force_n)
        .fold(0.0, f64::max);
    assert_eq!(measured.peak_contact_force_n, peak);
    assert!(measured.max_arm_joint_speed_rad_per_s > 0.0);
}

#[test]
fn evaluation_json_names_its_units() {
    let specs = evaluate::scenario_set("fig11", &[]).expect("set");
    let report = evaluate::evaluate_scenarios(
        &mut Scripted::default(),
        "scripted",
        &TaskConfig::default(),
        std::sync::Arc::new(capture_sim::AnalyticPlanner),
        &specs,
        3,
        0,
    )
    .expect("evaluate");
    // A fixed scenario runs once, however many episodes are asked for.
    assert_eq!(report.episodes.len(), 1);
    let json = serde_json::to_value(&report).expect("json");
    let row = &json["targets"][0];
    assert_eq!(row["scenario"], "fig11");
    assert_eq!(row["target"], "satellite");
    for key in [
        "success_rate",
        "success_wilson95_low",
        "success_wilson95_high",
        "position_error_mm",
        "orientation_error_deg",
        "max_arm_joint_speed_rad_per_s",
        "peak_contact_force_n",
        "time_to_capture_s",
    ] {
        assert!(row.get(key).is_some(), "missing {key}: {row}");
    }
    for key in ["mean", "median", "p95", "max", "n"] {
        assert!(row["max_arm_joint_speed_rad_per_s"].get(key).is_some());
    }
    let low = row["success_wilson95_low"].as_f64().expect("number");
    let high = row["success_wilson95_high"].as_f64().expect("number");
    let rate = row["success_rate"].as_f64().expect("number");
    assert!(low <= rate && rate <= high);
    // What is written can be read back.
    let back: evaluate::EvaluationReport = serde_json::from_value(json).expect("read back");
    assert_eq!(back.targets.len(), 1);
    assert_eq!(back.episodes[0].scenario, "fig11");
    // Where the hand ended: within the enclosing hand's reach of g after a capture.
    let end = back.episodes[0].end_d_p_mm.expect("end distance recorded");
    assert!(back.episodes[0].success && end < 150.0, "{end} mm");
    // A file written before the field existed still reads.
    let mut old = serde_json::to_value(&back.episodes[0]).expect("json");
    old.as_object_mut().expect("object").remove("end_d_p_mm");
    let old: evaluate::EpisodeRecord = serde_json::from_value(old).expect("old record");
    assert_eq!(old.end_d_p_mm, None);
}

#[test]
fn unknown_scenarios_and_empty_evaluations_are_refused() {
    let error = evaluate::scenario_set("all,moon", &[]).expect_err("unknown");
    assert!(error.to_string().contains("moon"), "{error}");
    let specs = evaluate::scenario_set("rod", &[]).expect("set");
    let error = evaluate::evaluate_scenarios(
        &mut Scripted::default(),
        "scripted",
        &TaskConfig::default(),
        std::sync::Arc::new(capture_sim::AnalyticPlanner),
        &specs,
        0,
        0,
    )
    .expect_err("no episodes");
    assert!(
        error.to_string().contains("at least one episode"),
        "{error}"
    );
}
