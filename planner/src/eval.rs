//! Scoring a planner against a dataset's annotations.
//!
//! Position error: ‖P̂ − P‖ in mm. Orientation error: the angle between R̂ and the nearest of
//! the annotation's equivalent grasps, in degrees (a grasp turned by a symmetry of the target
//! is as good as the annotated one). Reachability: inverse kinematics from the ready
//! configuration (damped least squares with restarts, `IkOptions::default()` tolerances) on
//! the predicted grasp turned to the equivalent nearest the annotation. Statistics over the
//! accepted samples: mean, median, p95 (nearest rank) and max.

use crate::dataset::{self, Dataset, Sample};
use crate::{PlannerError, Result};
use capture_sim::CapturePlanner;
use capture_sim::physics::Physics;
use capture_sim::pose::Pose;
use capture_sim::scene::SceneOptions;
use capture_sim::targets::TargetKind;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::Serialize;

/// The errors of one planner on a set of samples; every field names its unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    pub samples: usize,
    pub mean_position_error_mm: f64,
    pub median_position_error_mm: f64,
    pub p95_position_error_mm: f64,
    pub max_position_error_mm: f64,
    pub mean_orientation_error_deg: f64,
    pub median_orientation_error_deg: f64,
    pub p95_orientation_error_deg: f64,
    pub max_orientation_error_deg: f64,
    /// Share of predicted grasps inverse kinematics reaches (absent when not checked).
    pub reachable_share: Option<f64>,
}

/// One target type's score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetScore {
    pub target: TargetKind,
    #[serde(flatten)]
    pub score: Score,
}

/// One planner's scores.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannerReport {
    pub planner: String,
    pub overall: Score,
    pub per_target: Vec<TargetScore>,
}

/// The errors of one prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionError {
    pub target: TargetKind,
    pub position_mm: f64,
    pub orientation_deg: f64,
    pub reachable: Option<bool>,
}

/// The position and orientation errors of `predicted` against `sample`'s annotation, and
/// the predicted grasp turned to the equivalent nearest the annotation.
pub fn errors(sample: &Sample, predicted: &Pose) -> Result<(f64, f64, Pose)> {
    let g = sample.capture_pose()?;
    let region = sample.target.grasp_region();
    let nearest = region
        .equivalents_of(predicted)
        .into_iter()
        .min_by(|a, b| {
            a.rotation
                .angle_to(&g.rotation)
                .total_cmp(&b.rotation.angle_to(&g.rotation))
        })
        .ok_or_else(|| PlannerError::Invalid("a region without grasps".into()))?;
    Ok((
        (predicted.position - g.position).norm() * 1e3,
        nearest.rotation.angle_to(&g.rotation).to_degrees(),
        nearest,
    ))
}

/// Scores `planner` on the accepted samples of `data`; with `check_reach`, runs inverse
/// kinematics on every prediction (one thread per target type, `threads` at most).
pub fn evaluate(
    planner: &dyn CapturePlanner,
    data: &Dataset,
    check_reach: bool,
    threads: usize,
) -> Result<PlannerReport> {
    let samples: Vec<&Sample> = data.accepted().collect();
    let mut errors_by_sample = Vec::with_capacity(samples.len());
    let mut goals = Vec::with_capacity(samples.len());
    for sample in &samples {
        let predicted = planner.plan(sample.target, &sample.target_pose()?)?;
        let (position_mm, orientation_deg, nearest) = errors(sample, &predicted)?;
        errors_by_sample.push(PredictionError {
            target: sample.target,
            position_mm,
            orientation_deg,
            reachable: None,
        });
        goals.push((sample.target, nearest));
    }
    if check_reach {
        let kinds: Vec<TargetKind> = TargetKind::ALL
            .into_iter()
            .filter(|k| goals.iter().any(|(t, _)| t == k))
            .collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.clamp(1, kinds.len().max(1)))
            .build()
            .map_err(|e| PlannerError::Invalid(format!("cannot start IK threads: {e}")))?;
        let reached: Vec<Result<Vec<(usize, bool)>>> = pool.install(|| {
            kinds
                .par_iter()
                .map(|&kind| {
                    let mut physics = Physics::new(&SceneOptions::new(
                        kind,
                        SceneOptions::default_target_pose(kind),
                    ))?;
                    let mut out = Vec::new();
                    for (i, (_, goal)) in goals.iter().enumerate().filter(|(_, (t, _))| *t == kind)
                    {
                        out.push((i, dataset::reachable(&mut physics, goal)?));
                    }
                    Ok(out)
                })
                .collect()
        });
        for result in reached {
            for (i, ok) in result? {
                errors_by_sample[i].reachable = Some(ok);
            }
        }
    }
    let per_target = TargetKind::ALL
        .into_iter()
        .filter_map(|kind| {
            let these: Vec<PredictionError> = errors_by_sample
                .iter()
                .copied()
                .filter(|e| e.target == kind)
                .collect();
            summarise(&these).map(|score| TargetScore {
                target: kind,
                score,
            })
        })
        .collect();
    let overall = summarise(&errors_by_sample)
        .ok_or_else(|| PlannerError::Invalid("the dataset has no accepted sample".into()))?;
    Ok(PlannerReport {
        planner: planner.name().to_string(),
        overall,
        per_target,
    })
}

/// Mean, median, p95 and max of the errors; `None` for no errors.
pub fn summarise(errors: &[PredictionError]) -> Option<Score> {
    if errors.is_empty() {
        return None;
    }
    let stats = |values: Vec<f64>| -> [f64; 4] {
        let mut v = values;
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let rank = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        [
            v.iter().sum::<f64>() / n as f64,
            rank(0.5),
            rank(0.95),
            v[n - 1],
        ]
    };
    let [mp, medp, p95p, maxp] = stats(errors.iter().map(|e| e.position_mm).collect());
    let [mo, medo, p95o, maxo] = stats(errors.iter().map(|e| e.orientation_deg).collect());
    let checked: Vec<bool> = errors.iter().filter_map(|e| e.reachable).collect();
    Some(Score {
        samples: errors.len(),
        mean_position_error_mm: mp,
        median_position_error_mm: medp,
        p95_position_error_mm: p95p,
        max_position_error_mm: maxp,
        mean_orientation_error_deg: mo,
        median_orientation_error_deg: medo,
        p95_orientation_error_deg: p95o,
        max_orientation_error_deg: maxo,
        reachable_share: (!checked.is_empty())
            .then(|| checked.iter().filter(|&&ok| ok).count() as f64 / checked.len() as f64),
    })
}

/// The constant predictor: the same g for every target, fitted to a dataset (the mean grasp
/// point and the rotation nearest the mean attitude matrix). The floor a trained network must
/// clear.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantPlanner {
    pub pose: Pose,
}

impl ConstantPlanner {
    pub fn fit(data: &Dataset) -> Result<Self> {
        let mut position = Vector3::zeros();
        let mut matrix = Matrix3::zeros();
        let mut n = 0.0;
        for sample in data.accepted() {
            let g = sample.capture_pose()?;
            position += g.position;
            matrix += g.rotation.to_rotation_matrix().into_inner();
            n += 1.0;
        }
        if n == 0.0 {
            return Err(PlannerError::Invalid(
                "the dataset has no accepted sample".into(),
            ));
        }
        let rotation = Rotation3::from_matrix(&(matrix / n));
        Ok(Self {
            pose: Pose::new(
                position / n,
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
        })
    }
}

impl CapturePlanner for ConstantPlanner {
    fn name(&self) -> &str {
        "constant"
    }

    fn plan(&self, _kind: TargetKind, target: &Pose) -> capture_sim::Result<Pose> {
        capture_sim::planner::check_finite(target)?;
        Ok(self.pose)
    }
}
