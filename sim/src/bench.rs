//! Raw physics throughput: `capture bench physics`.

use crate::physics::Physics;
use crate::targets::TargetKind;
use crate::Result;
use serde::Serialize;
use std::time::Instant;

/// Steps per second of one target's scene.
#[derive(Debug, Clone, Serialize)]
pub struct PhysicsRow {
    pub target: String,
    pub min_steps_per_s: f64,
    pub median_steps_per_s: f64,
    pub max_steps_per_s: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct PhysicsReport {
    pub benchmark: &'static str,
    pub timestep_s: f64,
    pub steps_per_round: usize,
    pub rounds: usize,
    pub targets: Vec<PhysicsRow>,
}

/// Steps each target's scene with the hand closing on the target from the capture pose (so
/// contacts are part of the cost), on the calling thread.
pub fn physics(steps: usize, rounds: usize) -> Result<PhysicsReport> {
    let mut rows = Vec::new();
    for kind in TargetKind::ALL {
        let mut rates = Vec::with_capacity(rounds);
        for _ in 0..rounds.max(1) {
            let mut physics = Physics::at_capture_pose(kind)?;
            physics.set_finger_torques_closing(1.0);
            let start = Instant::now();
            physics.step_n(steps)?;
            rates.push(steps as f64 / start.elapsed().as_secs_f64());
        }
        rates.sort_by(f64::total_cmp);
        rows.push(PhysicsRow {
            target: kind.name().to_string(),
            min_steps_per_s: rates[0],
            median_steps_per_s: rates[rates.len() / 2],
            max_steps_per_s: rates[rates.len() - 1],
        });
    }
    Ok(PhysicsReport { benchmark: "physics", timestep_s: crate::scene::TIMESTEP, steps_per_round: steps, rounds, targets: rows })
}
