//! Scenarios: where the target is, how it is turned, and where the hand starts.
//!
//! Named scenarios from the paper (`capture env scenarios` lists them):
//! - `fig11`: the satellite at [−2, −1, 1] with attitude (3.053, 1.240, −1.199); the grasp
//!   centre starts at [−0.852, 0.503, 0.293] (Fig. 11), with the hand pointing horizontally at the
//!   target, reached by inverse kinematics from the ready configuration.
//! - `a1`, `a2`, `a3` (Fig. 15): the satellite at the same place with attitudes A1, A2, A3.
//!   A3 = (0.5, 0, 0). The text lost the signs of A1 and A2, which both read (0.79, 0.79, 0.57);
//!   this project takes A1 = (0.79, 0.79, 0.57) and A2 = (−0.79, −0.79, 0.57), the one sign variant
//!   besides A1 whose capture pose the arm reaches.
//! - `plate`, `rod`, `irregular` (Figs. 16–18): each target at [−2, −1, 1] in a fixed attitude.
//! - `random`: a seeded draw of target type, position in the sampling box and a uniformly
//!   random attitude, kept only when the capture pose is reachable and nothing touches.
//! - `random-<target>`: the same for one target type.
//! - `facing`, `facing-<target>`: as `random`, with the target's capture face turned towards
//!   the hand: the open side of the grasp (from P back along the approach axis) lies within
//!   [`FACING_CONE_DEG`] of the line from the target to where the hand starts. This is the
//!   paper's setting (§2: the servicer "maneuvers to within a capturable range of the target
//!   and maintains a stable hover" before the arm moves; in Fig. 11 the hand comes in from its
//!   own side), where `random` also draws targets whose grasp faces away, so that the arm must
//!   reach round the body. For the plate and the rod, whose far side is the same grasp turned
//!   over, `facing` loses no target attitude; it picks the near one of the two grasps.
//!
//! Users add scenarios in the config file as [`ScenarioSpec`] entries.

use crate::ik::{self, IkOptions};
use crate::physics::{N_ARM, Physics};
use crate::pose::{Pose, rotation_from_euler_xyz};
use crate::targets::TargetKind;
use crate::{Result, SimError};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Where the grasp centre starts in the paper's Fig. 11, m.
pub const FIG11_EE_START: [f64; 3] = [-0.852, 0.503, 0.293];
/// Where the paper's targets sit, m.
pub const PAPER_TARGET_POSITION: [f64; 3] = [-2.0, -1.0, 1.0];
/// The box the `random` scenarios draw target positions from, m.
pub const RANDOM_POSITION_MIN: [f64; 3] = [-2.3, -1.3, 0.7];
pub const RANDOM_POSITION_MAX: [f64; 3] = [-1.7, -0.5, 1.3];
/// The `facing` scenarios' cone: the largest angle between the grasp's open side and the
/// line from the target's centre to the hand's start point, degrees.
pub const FACING_CONE_DEG: f64 = 60.0;

/// How a target's attitude is drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum AttitudeSpec {
    /// Exactly these Euler angles (φ, θ, ψ), rad, R = Rx·Ry·Rz.
    Fixed([f64; 3]),
    /// Uniformly random rotations (Shoemake's method).
    Uniform,
    /// Each Euler angle uniform in [min, max], rad.
    Ranges { min: [f64; 3], max: [f64; 3] },
}

/// A scenario as written in the config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    pub name: String,
    /// Target types to draw from (one for a fixed scenario).
    pub targets: Vec<TargetKind>,
    /// Target position: fixed when min == max, else uniform in the box, m.
    pub position_min: [f64; 3],
    pub position_max: [f64; 3],
    pub attitude: AttitudeSpec,
    /// Where the grasp centre starts, m; `None` starts from the ready configuration.
    #[serde(default)]
    pub ee_start: Option<[f64; 3]>,
    /// Share of draws that start with the hand on the approach axis instead, at the planned
    /// attitude and open, a uniformly drawn 0–100 % of the pre-grasp distance (0.3 m) back
    /// from P: a reverse start-state curriculum for training, so that the final approach and
    /// the enclose stage (about a quarter of these starts are inside the 8 cm switch radius)
    /// are met from the first episodes on while the rest of the draws teach the way there.
    /// 0 (the default, and every evaluation set) leaves the draws exactly as without it.
    #[serde(default)]
    pub pre_grasp_start: f64,
    /// Keep only attitudes whose grasp opens towards the hand: the angle between the open side
    /// of the capture pose (−R·approach, from P back towards the pre-grasp point) and the line
    /// from the target's centre to the hand's start point is at most this, degrees. `None`
    /// (the default) keeps every attitude.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub facing_cone_deg: Option<f64>,
}

/// A drawn scenario: everything `reset` needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    pub name: String,
    pub target: TargetKind,
    pub target_pose: Pose,
    /// Arm joint angles at the start, rad (the hand starts open).
    pub start_arm: [f64; N_ARM],
}

fn fixed(name: &str, target: TargetKind, attitude: [f64; 3]) -> ScenarioSpec {
    ScenarioSpec {
        name: name.to_string(),
        targets: vec![target],
        position_min: PAPER_TARGET_POSITION,
        position_max: PAPER_TARGET_POSITION,
        attitude: AttitudeSpec::Fixed(attitude),
        ee_start: Some(FIG11_EE_START),
        pre_grasp_start: 0.0,
        facing_cone_deg: None,
    }
}

fn random(name: &str, targets: Vec<TargetKind>) -> ScenarioSpec {
    ScenarioSpec {
        name: name.to_string(),
        targets,
        position_min: RANDOM_POSITION_MIN,
        position_max: RANDOM_POSITION_MAX,
        attitude: AttitudeSpec::Uniform,
        ee_start: Some(FIG11_EE_START),
        pre_grasp_start: 0.0,
        facing_cone_deg: None,
    }
}

fn facing(name: &str, targets: Vec<TargetKind>) -> ScenarioSpec {
    ScenarioSpec {
        facing_cone_deg: Some(FACING_CONE_DEG),
        ..random(name, targets)
    }
}

/// The built-in scenarios.
pub fn builtin() -> Vec<ScenarioSpec> {
    let mut specs = vec![
        fixed("fig11", TargetKind::Satellite, [3.053, 1.240, -1.199]),
        fixed("a1", TargetKind::Satellite, [0.79, 0.79, 0.57]),
        fixed("a2", TargetKind::Satellite, [-0.79, -0.79, 0.57]),
        fixed("a3", TargetKind::Satellite, [0.5, 0.0, 0.0]),
        fixed("plate", TargetKind::Plate, [2.8, 1.2, -1.0]),
        fixed("rod", TargetKind::Rod, [2.0, 0.3, 0.3]),
        fixed("irregular", TargetKind::Irregular, [3.053, 1.240, -1.199]),
        random("random", TargetKind::ALL.to_vec()),
        ScenarioSpec {
            pre_grasp_start: 0.5,
            ..random("random-curriculum", TargetKind::ALL.to_vec())
        },
    ];
    for kind in TargetKind::ALL {
        specs.push(random(&format!("random-{kind}"), vec![kind]));
    }
    specs.push(facing("facing", TargetKind::ALL.to_vec()));
    for kind in TargetKind::ALL {
        specs.push(facing(&format!("facing-{kind}"), vec![kind]));
    }
    specs
}

/// Finds a scenario by name among the built-in ones and `extra` (from the config file; an
/// extra scenario with a built-in name replaces it).
pub fn find(name: &str, extra: &[ScenarioSpec]) -> Result<ScenarioSpec> {
    extra
        .iter()
        .find(|spec| spec.name == name)
        .cloned()
        .or_else(|| builtin().into_iter().find(|spec| spec.name == name))
        .ok_or_else(|| {
            let mut known: Vec<String> = builtin().into_iter().map(|s| s.name).collect();
            for spec in extra {
                if !known.contains(&spec.name) {
                    known.push(spec.name.clone());
                }
            }
            SimError::UnknownScenario {
                name: name.to_string(),
                known,
            }
        })
}

/// A uniformly random rotation (Shoemake 1992).
pub fn uniform_rotation(rng: &mut impl Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let q = nalgebra::Quaternion::new(
        (u1.sqrt()) * (tau * u3).cos(),
        (1.0 - u1).sqrt() * (tau * u2).sin(),
        (1.0 - u1).sqrt() * (tau * u2).cos(),
        (u1.sqrt()) * (tau * u3).sin(),
    );
    UnitQuaternion::from_quaternion(q)
}

impl ScenarioSpec {
    /// Checks the spec for values that cannot work.
    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| {
            Err(SimError::InvalidPose(format!(
                "scenario `{}`: {why}",
                self.name
            )))
        };
        if self.targets.is_empty() {
            return bad("lists no target types".into());
        }
        let all = self.position_min.iter().chain(&self.position_max);
        if all.clone().any(|v| !v.is_finite()) {
            return bad("position bounds must be finite".into());
        }
        if self
            .position_min
            .iter()
            .zip(&self.position_max)
            .any(|(lo, hi)| lo > hi)
        {
            return bad("position_min exceeds position_max".into());
        }
        match &self.attitude {
            AttitudeSpec::Fixed(a) if a.iter().any(|v| !v.is_finite()) => {
                bad("attitude must be finite".into())
            }
            AttitudeSpec::Ranges { min, max }
                if min.iter().zip(max).any(|(lo, hi)| {
                    !matches!(
                        lo.partial_cmp(hi),
                        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
                    )
                }) =>
            {
                bad("attitude ranges are empty or not finite".into())
            }
            _ => Ok(()),
        }?;
        if let Some(cone) = self.facing_cone_deg
            && !(cone > 0.0 && cone <= 180.0)
        {
            return bad(format!(
                "facing_cone_deg {cone} is not an angle in (0, 180]"
            ));
        }
        if !(0.0..=1.0).contains(&self.pre_grasp_start) {
            return bad(format!(
                "pre_grasp_start {} is not a share in [0, 1]",
                self.pre_grasp_start
            ));
        }
        Ok(())
    }

    /// One target type in one fixed pose: every seed draws the same scenario.
    pub fn is_fixed(&self) -> bool {
        matches!(self.attitude, AttitudeSpec::Fixed(_))
            && self.position_min == self.position_max
            && self.targets.len() == 1
    }

    /// Draws a concrete scenario for `seed`. `simulations` holds one simulation per target type
    /// (the environment's, created on demand); they are used for inverse kinematics and to
    /// reject draws whose capture pose is out of reach or whose target touches the robot.
    pub fn draw(
        &self,
        seed: u64,
        simulations: &mut BTreeMap<TargetKind, Physics>,
    ) -> Result<Scenario> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        const MAX_TRIES: usize = 200;
        for _ in 0..MAX_TRIES {
            let target = self.targets[rng.random_range(0..self.targets.len())];
            let position = Vector3::from_fn(|k, _| {
                let (lo, hi) = (self.position_min[k], self.position_max[k]);
                if lo == hi {
                    lo
                } else {
                    rng.random_range(lo..hi)
                }
            });
            let rotation = match &self.attitude {
                AttitudeSpec::Fixed([a, b, c]) => rotation_from_euler_xyz(*a, *b, *c),
                AttitudeSpec::Uniform => uniform_rotation(&mut rng),
                AttitudeSpec::Ranges { min, max } => {
                    let mut angle = |k: usize| {
                        if min[k] == max[k] {
                            min[k]
                        } else {
                            rng.random_range(min[k]..max[k])
                        }
                    };
                    rotation_from_euler_xyz(angle(0), angle(1), angle(2))
                }
            };
            let target_pose = Pose::new(position, rotation);
            if let Some(cone) = self.facing_cone_deg {
                let physics = simulation(simulations, target)?;
                let hand = hand_start_point(physics, self.ee_start);
                if open_side_angle_deg(target, &target_pose, &hand) > cone {
                    continue;
                }
            }
            // Drawn only when asked for, so that the other draws stay as they were.
            let at_pre_grasp = self.pre_grasp_start > 0.0 && rng.random_bool(self.pre_grasp_start);
            let back = if at_pre_grasp {
                rng.random_range(0.0..=1.0)
            } else {
                1.0
            };
            let physics = simulation(simulations, target)?;
            let start = if at_pre_grasp {
                Start::OnAxis { back }
            } else {
                Start::At(self.ee_start)
            };
            if let Some(start_arm) = feasible_start(physics, &target_pose, start)? {
                return Ok(Scenario {
                    name: self.name.clone(),
                    target,
                    target_pose,
                    start_arm,
                });
            }
            if self.is_fixed() {
                break;
            }
        }
        Err(SimError::InvalidPose(format!(
            "scenario `{}` drew no reachable, collision-free pose for seed {seed}",
            self.name
        )))
    }
}

/// Where the grasp centre starts: `ee_start`, or in the ready configuration.
fn hand_start_point(physics: &mut Physics, ee_start: Option<[f64; 3]>) -> Vector3<f64> {
    match ee_start {
        Some(point) => Vector3::from(point),
        None => {
            physics.reset_robot(&crate::physics::ready_configuration());
            physics.forward();
            physics.grasp_center_pose().position
        }
    }
}

/// The angle between the open side of the grasp of a `kind` target at `target_pose` (−R·z of
/// its capture pose: from P back towards the pre-grasp point) and the line from the target's
/// centre to `hand`, degrees.
pub fn open_side_angle_deg(kind: TargetKind, target_pose: &Pose, hand: &Vector3<f64>) -> f64 {
    let capture = kind.grasp_region().capture_pose(target_pose);
    let open_side = -(capture.rotation * Vector3::z());
    let towards_hand = hand - target_pose.position;
    if towards_hand.norm() < 1e-9 {
        return 0.0;
    }
    open_side.angle(&towards_hand).to_degrees()
}

/// The attitude of the hand at a scenario's `ee_start` point: {E} z horizontal, pointing at
/// the target's position, {E} x up.
pub fn start_attitude(start: &Vector3<f64>, target_position: &Vector3<f64>) -> UnitQuaternion<f64> {
    let mut away = start - target_position;
    away.z = 0.0;
    let away = if away.norm() > 1e-6 {
        away.normalize()
    } else {
        Vector3::x()
    };
    crate::pose::rotation_from_x_z(Vector3::z(), -away)
}

/// Where a drawn episode starts the hand.
#[derive(Debug, Clone, Copy)]
enum Start {
    /// At this grasp-centre point (`None`: the ready configuration).
    At(Option<[f64; 3]>),
    /// On the approach axis at the planned attitude, `back` × the pre-grasp distance from P.
    OnAxis { back: f64 },
}

/// The start configuration for a target at `target_pose`, or `None` when the capture pose is
/// out of reach or the target overlaps the robot at the start.
fn feasible_start(
    physics: &mut Physics,
    target_pose: &Pose,
    start: Start,
) -> Result<Option<[f64; N_ARM]>> {
    let region = physics.options().target.grasp_region();
    // The capture pose must be reachable with the planned attitude …
    physics.set_target_pose(&Pose::new(
        Vector3::new(50.0, 50.0, 50.0),
        target_pose.rotation,
    ));
    physics.reset_robot(&crate::physics::ready_configuration());
    let goal = region.capture_pose(target_pose);
    let reach = ik::solve_with_restarts(physics, &goal, false, &IkOptions::default())?;
    if !reach.converged {
        tracing::debug!(
            position_error = reach.position_error,
            orientation_error = reach.orientation_error,
            "capture pose out of reach"
        );
        return Ok(None);
    }
    let pre_grasp = crate::targets::GraspRegion::pre_grasp_pose(&goal);
    let pre = ik::solve_with_restarts(physics, &pre_grasp, false, &IkOptions::default())?;
    if !pre.converged {
        tracing::debug!("pre-grasp pose out of reach");
        return Ok(None);
    }
    // … and the start must put the grasp centre where the scenario says.
    physics.reset_robot(&crate::physics::ready_configuration());
    let start_arm = match start {
        Start::OnAxis { back } => {
            let pose = crate::targets::GraspRegion::backed_off(
                &goal,
                back * crate::targets::PRE_GRASP_DISTANCE,
            );
            let start = ik::solve_with_restarts(physics, &pose, false, &IkOptions::default())?;
            if !start.converged {
                return Ok(None);
            }
            start.arm
        }
        Start::At(Some(point)) => {
            // The hand starts at the given point pointing horizontally at the target (the draw
            // is rejected below if the open fingers would touch it).
            let start = Vector3::from(point);
            let goal = Pose::new(start, start_attitude(&start, &target_pose.position));
            let start = ik::solve_with_restarts(physics, &goal, false, &IkOptions::default())?;
            if !start.converged {
                tracing::debug!(
                    position_error = start.position_error,
                    orientation_error = start.orientation_error,
                    "start pose out of reach"
                );
                return Ok(None);
            }
            start.arm
        }
        Start::At(None) => {
            let q = crate::physics::ready_configuration();
            std::array::from_fn(|k| q[k])
        }
    };
    physics.reset_robot(&ik::with_open_hand(&start_arm));
    physics.set_target_pose(target_pose);
    physics.forward();
    if physics.target_contacts().points > 0 {
        tracing::debug!(contacts = ?physics.target_contacts(), arm = ?start_arm, "target touches the robot at the start");
        return Ok(None);
    }
    Ok(Some(start_arm))
}

/// The simulation of `kind` in `simulations`, compiled on first use (with the arm as built).
pub(crate) fn simulation(
    simulations: &mut BTreeMap<TargetKind, Physics>,
    kind: TargetKind,
) -> Result<&mut Physics> {
    simulation_with(simulations, kind, crate::robot::BASE_RANGE_DEG)
}

/// The simulation of `kind` in `simulations`, compiled on first use with the base joint's
/// range ±`base_range_deg`.
pub(crate) fn simulation_with(
    simulations: &mut BTreeMap<TargetKind, Physics>,
    kind: TargetKind,
    base_range_deg: f64,
) -> Result<&mut Physics> {
    if let std::collections::btree_map::Entry::Vacant(slot) = simulations.entry(kind) {
        let options = crate::scene::SceneOptions::new(
            kind,
            crate::scene::SceneOptions::default_target_pose(kind),
        )
        .with_base_range_deg(base_range_deg);
        slot.insert(Physics::new(&options)?);
    }
    simulations
        .get_mut(&kind)
        .ok_or_else(|| SimError::Config(format!("no simulation of {kind}")))
}
