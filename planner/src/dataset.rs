//! The capture dataset of §3.2, generated in MuJoCo.
//!
//! For each target type, target poses are drawn uniformly: positions in the box the `random`
//! scenarios start targets in, widened on every side by the distance a target may drift
//! during an episode (`CaptureRange::max_displacement_m`) and kept inside the capture range;
//! attitudes uniform over SO(3). Each pose is annotated with the grasp of its region (Fig. 6,
//! `capture_sim::targets`): the satellite and the plate at the centre of the body away from
//! the panels, approached along the main axis; the rod at its middle, across its axis.
//!
//! **Symmetry.** Of the target's equivalent grasps (rotations about the approach axis), the
//! annotation is the one nearest the hand's attitude at the start of a `random` episode (the
//! hand at `FIG11_EE_START`, pointing horizontally at the target) — the grasp the environment
//! aims at. The training loss is also invariant to the symmetry (see [`crate::train`]), so
//! which equivalent is recorded does not bias the network.
//!
//! **Rejections.** A draw is *accepted* when inverse kinematics (damped least squares on the
//! `grasp_center` site Jacobian, `capture_sim::ik::solve_with_restarts`) reaches the
//! annotated pose and then the pre-grasp pose, and the robot at the pre-grasp solution does not
//! touch the target. Rejected draws stay in the file with their flags, so the rejection rates
//! can be read back; training and evaluation use accepted samples only.
//!
//! **Files.** A dataset is a folder with `manifest.json` ([`Manifest`]: format and generator
//! versions, seed, sampling box, per-target counts) and `samples.jsonl` (one [`Sample`] per
//! line, in draw order, target after target).

use crate::{PlannerError, Result};
use capture_sim::ik::{self, IkOptions};
use capture_sim::physics::{N_ARM, Physics, ready_configuration};
use capture_sim::pose::Pose;
use capture_sim::scene::SceneOptions;
use capture_sim::targets::{GraspRegion, TargetKind};
use capture_sim::task::config::CaptureRange;
use capture_sim::task::scenario::{self, FIG11_EE_START};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::Path;

/// Name of the file format, in every manifest.
pub const FORMAT: &str = "capture-planner-dataset";
/// Version of the file format.
pub const FORMAT_VERSION: u32 = 1;
/// Version of the generator: bumped whenever the same seed would give different samples.
pub const GENERATOR_VERSION: u32 = 1;
pub const MANIFEST_FILE: &str = "manifest.json";
pub const SAMPLES_FILE: &str = "samples.jsonl";

/// Draws allowed per accepted sample before the generator gives up on a target.
const MAX_DRAWS_PER_SAMPLE: usize = 50;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratorOptions {
    pub targets: Vec<TargetKind>,
    /// Accepted samples per target type.
    pub count: usize,
    pub seed: u64,
    /// Threads (one target type per thread at most).
    pub threads: usize,
}

/// One annotated target pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    pub target: TargetKind,
    /// Target position p_t, world frame, m.
    pub p_t: [f64; 3],
    /// Target attitude r_t as a unit quaternion (w, x, y, z).
    pub r_t: [f64; 4],
    /// Grasp point P of g (where `grasp_center` belongs), m.
    pub g_position: [f64; 3],
    /// Grasp attitude R of g, unit quaternion (w, x, y, z).
    pub g_rotation: [f64; 4],
    /// Which equivalent grasp `g` is: R is the region's grasp turned by 2π·k/n about the
    /// approach axis (n = the region's `symmetry_turns`).
    pub symmetry: usize,
    /// Inverse kinematics reached g within `IkOptions::default()` tolerances.
    pub reachable: bool,
    /// The pre-grasp pose is reachable and the robot there does not touch the target.
    pub pre_grasp_clear: bool,
    /// Arm joint angles of the IK solution for g (the best one found when unreachable), rad.
    pub ik_arm: [f64; N_ARM],
    /// Remaining errors of that solution, m and rad.
    pub ik_position_error_m: f64,
    pub ik_orientation_error_rad: f64,
}

impl Sample {
    /// Accepted for training and evaluation.
    pub fn accepted(&self) -> bool {
        self.reachable && self.pre_grasp_clear
    }

    /// The target pose (p_t, r_t).
    pub fn target_pose(&self) -> Result<Pose> {
        pose_from(self.p_t, self.r_t, "target pose")
    }

    /// The annotation g.
    pub fn capture_pose(&self) -> Result<Pose> {
        pose_from(self.g_position, self.g_rotation, "capture pose g")
    }
}

/// Per-target counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetCounts {
    pub target: TargetKind,
    pub drawn: usize,
    pub accepted: usize,
    /// IK did not reach g.
    pub unreachable: usize,
    /// g reached, but the pre-grasp pose is out of reach or touches the target.
    pub pre_grasp_blocked: usize,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    pub format_version: u32,
    pub generator_version: u32,
    /// The `capture-planner` package version that wrote the files.
    pub package_version: String,
    pub seed: u64,
    /// Accepted samples asked for per target.
    pub count_per_target: usize,
    /// Box target positions were drawn from, m.
    pub position_min: [f64; 3],
    pub position_max: [f64; 3],
    /// How attitudes were drawn.
    pub attitude: String,
    /// Which of the equivalent grasps the annotation records.
    pub symmetry_annotation: String,
    /// Stand-off of the pre-grasp pose checked for collisions, m.
    pub pre_grasp_distance_m: f64,
    pub ik_position_tolerance_m: f64,
    pub ik_orientation_tolerance_rad: f64,
    pub targets: Vec<TargetCounts>,
    pub samples_file: String,
}

/// A dataset in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub manifest: Manifest,
    pub samples: Vec<Sample>,
}

impl Dataset {
    /// The accepted samples.
    pub fn accepted(&self) -> impl Iterator<Item = &Sample> {
        self.samples.iter().filter(|s| s.accepted())
    }
}

/// The box target positions are drawn from: the `random` scenarios' start box widened by the
/// drift a target is allowed during an episode, inside the capture range.
pub fn sampling_box() -> ([f64; 3], [f64; 3]) {
    let range = CaptureRange::default();
    let margin = range.max_displacement_m;
    let lo = std::array::from_fn(|k| (scenario::RANDOM_POSITION_MIN[k] - margin).max(range.min[k]));
    let hi = std::array::from_fn(|k| (scenario::RANDOM_POSITION_MAX[k] + margin).min(range.max[k]));
    (lo, hi)
}

/// Generates the dataset: `count` accepted samples per target type, deterministic for a seed
/// (each target type draws from its own seeded stream, so threads do not change the result).
pub fn generate(options: &GeneratorOptions) -> Result<Dataset> {
    if options.targets.is_empty() {
        return Err(PlannerError::Invalid("no target types to generate".into()));
    }
    if options.count == 0 {
        return Err(PlannerError::Invalid("--count must be positive".into()));
    }
    let (lo, hi) = sampling_box();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads.clamp(1, options.targets.len()))
        .build()
        .map_err(|e| PlannerError::Invalid(format!("cannot start generator threads: {e}")))?;
    let per_target: Vec<Result<(Vec<Sample>, TargetCounts)>> = pool.install(|| {
        options
            .targets
            .par_iter()
            .map(|&kind| generate_target(kind, options, lo, hi))
            .collect()
    });
    let mut samples = Vec::new();
    let mut counts = Vec::new();
    for result in per_target {
        let (these, count) = result?;
        samples.extend(these);
        counts.push(count);
    }
    let ik = IkOptions::default();
    Ok(Dataset {
        manifest: Manifest {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            generator_version: GENERATOR_VERSION,
            package_version: env!("CARGO_PKG_VERSION").into(),
            seed: options.seed,
            count_per_target: options.count,
            position_min: lo,
            position_max: hi,
            attitude: "uniform over SO(3) (Shoemake)".into(),
            symmetry_annotation: "the equivalent grasp nearest the hand's attitude at the start of a random episode (at FIG11_EE_START, pointing horizontally at the target)".into(),
            pre_grasp_distance_m: capture_sim::targets::PRE_GRASP_DISTANCE,
            ik_position_tolerance_m: ik.position_tolerance,
            ik_orientation_tolerance_rad: ik.orientation_tolerance,
            targets: counts,
            samples_file: SAMPLES_FILE.into(),
        },
        samples,
    })
}

/// The seed of target `kind`'s stream.
fn target_seed(seed: u64, kind: TargetKind) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((kind.index() as u64 + 1) << 56)
}

fn generate_target(
    kind: TargetKind,
    options: &GeneratorOptions,
    lo: [f64; 3],
    hi: [f64; 3],
) -> Result<(Vec<Sample>, TargetCounts)> {
    let mut rng = ChaCha8Rng::seed_from_u64(target_seed(options.seed, kind));
    let mut physics = Physics::new(&SceneOptions::new(
        kind,
        SceneOptions::default_target_pose(kind),
    ))?;
    let mut samples = Vec::new();
    let mut counts = TargetCounts {
        target: kind,
        drawn: 0,
        accepted: 0,
        unreachable: 0,
        pre_grasp_blocked: 0,
    };
    while counts.accepted < options.count {
        if counts.drawn >= options.count * MAX_DRAWS_PER_SAMPLE {
            return Err(PlannerError::Invalid(format!(
                "{kind}: only {} of {} draws were reachable and clear",
                counts.accepted, counts.drawn
            )));
        }
        let position = Vector3::from_fn(|k, _| rng.random_range(lo[k]..hi[k]));
        let rotation = scenario::uniform_rotation(&mut rng);
        let sample = annotate(&mut physics, kind, &Pose::new(position, rotation))?;
        counts.drawn += 1;
        if !sample.reachable {
            counts.unreachable += 1;
        } else if !sample.pre_grasp_clear {
            counts.pre_grasp_blocked += 1;
        } else {
            counts.accepted += 1;
        }
        samples.push(sample);
    }
    tracing::info!(
        target = %kind,
        drawn = counts.drawn,
        accepted = counts.accepted,
        "target done"
    );
    Ok((samples, counts))
}

/// The grasp of `kind`'s region for a target at `target`, as the generator annotates it: the
/// equivalent grasp nearest the hand's start attitude, and its index.
pub fn annotation(kind: TargetKind, target: &Pose) -> (Pose, usize) {
    let region = kind.grasp_region();
    let hand = scenario::start_attitude(&Vector3::from(FIG11_EE_START), &target.position);
    let candidates = region.equivalent_capture_poses(target);
    let symmetry = (0..candidates.len())
        .min_by(|&a, &b| {
            candidates[a]
                .rotation
                .angle_to(&hand)
                .total_cmp(&candidates[b].rotation.angle_to(&hand))
        })
        .unwrap_or(0);
    (candidates[symmetry], symmetry)
}

/// Annotates one target pose and checks it in `physics` (a scene of `kind`).
pub fn annotate(physics: &mut Physics, kind: TargetKind, target: &Pose) -> Result<Sample> {
    capture_sim::planner::check_finite(target)?;
    let (g, symmetry) = annotation(kind, target);
    let options = IkOptions::default();
    // Kinematics only: the target is out of the way while the arm is placed.
    physics.set_target_pose(&Pose::new(Vector3::new(50.0, 50.0, 50.0), target.rotation));
    physics.reset_robot(&ready_configuration());
    let reach = ik::solve_with_restarts(physics, &g, false, &options)?;
    let mut pre_grasp_clear = false;
    if reach.converged {
        let pre_grasp = GraspRegion::pre_grasp_pose(&g);
        let pre = ik::solve_with_restarts(physics, &pre_grasp, false, &options)?;
        if pre.converged {
            physics.reset_robot(&ik::with_open_hand(&pre.arm));
            physics.set_target_pose(target);
            physics.forward();
            pre_grasp_clear = physics.target_contacts().points == 0;
        }
    }
    Ok(Sample {
        target: kind,
        p_t: target.position.into(),
        r_t: quaternion_wxyz(&target.rotation),
        g_position: g.position.into(),
        g_rotation: quaternion_wxyz(&g.rotation),
        symmetry,
        reachable: reach.converged,
        pre_grasp_clear,
        ik_arm: reach.arm,
        ik_position_error_m: reach.position_error,
        ik_orientation_error_rad: reach.orientation_error,
    })
}

/// Whether inverse kinematics reaches `goal` (from the ready configuration, with restarts).
pub fn reachable(physics: &mut Physics, goal: &Pose) -> Result<bool> {
    physics.reset_robot(&ready_configuration());
    Ok(ik::solve_with_restarts(physics, goal, false, &IkOptions::default())?.converged)
}

fn quaternion_wxyz(rotation: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = rotation.quaternion();
    [q.w, q.i, q.j, q.k]
}

fn pose_from(position: [f64; 3], quaternion: [f64; 4], what: &str) -> Result<Pose> {
    let finite = position.iter().chain(&quaternion).all(|v| v.is_finite());
    let [w, x, y, z] = quaternion;
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if !finite || (norm - 1.0).abs() > 1e-6 {
        return Err(PlannerError::Invalid(format!(
            "{what} ({position:?}, {quaternion:?}) is not finite or its quaternion is not unit"
        )));
    }
    Ok(Pose::new(
        Vector3::from(position),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    ))
}

/// Writes `dataset` into the folder `dir` (created if missing).
pub fn write(dataset: &Dataset, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| PlannerError::io(dir, e))?;
    let manifest_path = dir.join(MANIFEST_FILE);
    let text = serde_json::to_string_pretty(&dataset.manifest)
        .map_err(|e| PlannerError::Invalid(format!("cannot serialise the manifest: {e}")))?;
    std::fs::write(&manifest_path, text + "\n").map_err(|e| PlannerError::io(&manifest_path, e))?;
    let samples_path = dir.join(SAMPLES_FILE);
    let file =
        std::fs::File::create(&samples_path).map_err(|e| PlannerError::io(&samples_path, e))?;
    let mut out = std::io::BufWriter::new(file);
    for sample in &dataset.samples {
        let line = serde_json::to_string(sample)
            .map_err(|e| PlannerError::Invalid(format!("cannot serialise a sample: {e}")))?;
        writeln!(out, "{line}").map_err(|e| PlannerError::io(&samples_path, e))?;
    }
    out.flush().map_err(|e| PlannerError::io(&samples_path, e))
}

/// Reads a dataset folder, checking the format, the version and every sample.
pub fn read(dir: &Path) -> Result<Dataset> {
    let manifest_path = dir.join(MANIFEST_FILE);
    let text =
        std::fs::read_to_string(&manifest_path).map_err(|e| PlannerError::io(&manifest_path, e))?;
    let bad = |path: &Path, why: String| PlannerError::Dataset {
        path: path.to_path_buf(),
        why,
    };
    let manifest: Manifest = serde_json::from_str(&text)
        .map_err(|e| bad(&manifest_path, format!("not a manifest: {e}")))?;
    if manifest.format != FORMAT || manifest.format_version != FORMAT_VERSION {
        return Err(bad(
            &manifest_path,
            format!(
                "format `{}` version {} is not `{FORMAT}` version {FORMAT_VERSION}",
                manifest.format, manifest.format_version
            ),
        ));
    }
    let samples_path = dir.join(&manifest.samples_file);
    let file =
        std::fs::File::open(&samples_path).map_err(|e| PlannerError::io(&samples_path, e))?;
    let mut samples = Vec::new();
    for (number, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| PlannerError::io(&samples_path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let sample: Sample = serde_json::from_str(&line)
            .map_err(|e| bad(&samples_path, format!("line {}: {e}", number + 1)))?;
        sample
            .target_pose()
            .and_then(|_| sample.capture_pose())
            .map_err(|e| bad(&samples_path, format!("line {}: {e}", number + 1)))?;
        samples.push(sample);
    }
    if samples.iter().all(|s| !s.accepted()) {
        return Err(bad(&samples_path, "holds no accepted sample".into()));
    }
    Ok(Dataset { manifest, samples })
}
