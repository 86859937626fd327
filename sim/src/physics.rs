//! A compiled scene: MuJoCo model and data, the names resolved once, a step that fails loudly,
//! and the dynamic model of §2.2 (eqs. 1–2) read from MuJoCo itself.

use crate::pose::{Pose, mujoco_quat, rotation_from_mujoco_mat, rotation_from_mujoco_quat};
use crate::robot::{self, FINGERS};
use crate::scene::SceneOptions;
use crate::targets::TargetKind;
use crate::{Result, SimError};
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use nalgebra::{DMatrix, DVector, Vector3};
use std::sync::Arc;

pub use crate::robot::{N_ARM, NJ};

/// MuJoCo warning names, indexed like `mjtWarning`.
const WARNING_NAMES: [&str; 8] = [
    "inertia",
    "contact buffer full",
    "constraint buffer full",
    "bad qpos",
    "bad qvel",
    "bad qacc",
    "bad ctrl",
    "unknown",
];

/// What touches the target, per step.
/// Which parts of the robot touch the target (see [`Physics::approach_contacts`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ApproachContacts {
    /// An arm link or the base.
    pub arm: bool,
    /// The palm.
    pub palm: bool,
    /// Any finger segment.
    pub finger: bool,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TargetContacts {
    /// Finger i (0-based) touches the target with either phalanx.
    pub finger: [bool; FINGERS],
    /// The palm touches the target.
    pub palm: bool,
    /// An arm link (1–6) or the base touches the target.
    pub arm: bool,
    /// Number of contact points between the robot and the target.
    pub points: usize,
    /// Deepest penetration among them, m (≥ 0).
    pub max_penetration: f64,
    /// Largest normal force among them, N.
    pub max_normal_force: f64,
}

impl TargetContacts {
    pub fn all_fingers(&self) -> bool {
        self.finger.iter().all(|&touching| touching)
    }
    pub fn fingers_touching(&self) -> usize {
        self.finger.iter().filter(|&&touching| touching).count()
    }
}

/// Model indices resolved once by name.
#[derive(Debug, Clone)]
struct Indices {
    qpos: [usize; NJ],
    dof: [usize; NJ],
    actuator: [usize; NJ],
    ee_site: usize,
    grasp_site: usize,
    target_body: usize,
    target_qpos: usize,
    target_dof: usize,
    /// For every geom: what part of the robot it belongs to.
    geom_role: Vec<GeomRole>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum GeomRole {
    Finger(usize),
    Palm,
    Arm,
    Target,
    Other,
}

/// A running simulation of one scene.
#[derive(Debug)]
pub struct Physics {
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    index: Indices,
    warnings_seen: Vec<i32>,
    options: SceneOptions,
}

fn id(model: &MjModel, kind: MjtObjBase, kind_name: &'static str, name: &str) -> Result<usize> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| SimError::MissingName {
            kind: kind_name,
            name: name.to_string(),
        })
}

/// Scales the compiled model's masses, inertias, target friction and joint damping
/// (`SceneOptions::scales`).
fn scale_model(model: &mut MjModel, scales: &crate::scene::ModelScales) -> Result<()> {
    let target = id(model, MjtObjBase::mjOBJ_BODY, "body", "target")?;
    let mut bodies = vec![(target, scales.target_mass)];
    for (link, &scale) in robot::ARM.iter().zip(&scales.arm_mass) {
        bodies.push((id(model, MjtObjBase::mjOBJ_BODY, "body", link.body)?, scale));
    }
    for &(body, scale) in &bodies {
        model.body_mass_mut()[body] *= scale;
        for value in &mut model.body_inertia_mut()[body] {
            *value *= scale;
        }
    }
    let target_geoms: Vec<usize> = model
        .geom_bodyid()
        .iter()
        .enumerate()
        .filter(|&(_, &body)| body as usize == target)
        .map(|(geom, _)| geom)
        .collect();
    for geom in target_geoms {
        for value in &mut model.geom_friction_mut()[geom] {
            *value *= scales.target_friction;
        }
    }
    for (k, name) in robot::joint_names().iter().enumerate() {
        let joint = id(model, MjtObjBase::mjOBJ_JOINT, "joint", name)?;
        let dof = model.jnt_dofadr()[joint] as usize;
        model.dof_damping_mut()[dof] *= scales.joint_damping[k];
    }
    Ok(())
}

impl Physics {
    /// Compiles the scene and computes the initial kinematics.
    pub fn new(options: &SceneOptions) -> Result<Self> {
        crate::check_mujoco_version()?;
        let mut model = MjModel::from_xml_string(&options.to_mjcf())
            .map_err(|error| SimError::Compile(error.to_string()))?;
        if !options.scales.is_nominal() {
            scale_model(&mut model, &options.scales)?;
            // Derived constants (subtree masses, inverse weights) follow the new masses.
            MjData::new(&mut model).set_const();
        }
        let model = Arc::new(model);
        let index = Self::resolve(&model)?;
        let data = MjData::new(model.clone());
        let warnings_seen = data.warning().iter().map(|w| w.number).collect();
        let mut physics = Self {
            model,
            data,
            index,
            warnings_seen,
            options: options.clone(),
        };
        physics.reset_robot(&ready_configuration());
        physics.forward();
        Ok(physics)
    }

    fn resolve(model: &MjModel) -> Result<Indices> {
        let mut qpos = [0; NJ];
        let mut dof = [0; NJ];
        let mut actuator = [0; NJ];
        for (k, name) in robot::joint_names().iter().enumerate() {
            let joint = id(model, MjtObjBase::mjOBJ_JOINT, "joint", name)?;
            qpos[k] = model.jnt_qposadr()[joint] as usize;
            dof[k] = model.jnt_dofadr()[joint] as usize;
            actuator[k] = id(model, MjtObjBase::mjOBJ_ACTUATOR, "actuator", name)?;
        }
        let target_joint = id(model, MjtObjBase::mjOBJ_JOINT, "joint", "target_free")?;
        let target_body = id(model, MjtObjBase::mjOBJ_BODY, "body", "target")?;
        let mut finger_bodies = Vec::new();
        for i in 1..=FINGERS {
            for j in 1..=2 {
                finger_bodies.push((
                    i - 1,
                    id(
                        model,
                        MjtObjBase::mjOBJ_BODY,
                        "body",
                        &robot::finger_body(i, j),
                    )?,
                ));
            }
        }
        let palm_geom = id(model, MjtObjBase::mjOBJ_GEOM, "geom", "palm")?;
        let base_body = id(model, MjtObjBase::mjOBJ_BODY, "body", "base")?;
        let mut arm_bodies = vec![base_body];
        for link in robot::ARM.iter() {
            arm_bodies.push(id(model, MjtObjBase::mjOBJ_BODY, "body", link.body)?);
        }
        let geom_role = model
            .geom_bodyid()
            .iter()
            .enumerate()
            .map(|(geom, &body)| {
                let body = body as usize;
                if geom == palm_geom {
                    GeomRole::Palm
                } else if body == target_body {
                    GeomRole::Target
                } else if let Some(&(finger, _)) = finger_bodies.iter().find(|(_, b)| *b == body) {
                    GeomRole::Finger(finger)
                } else if arm_bodies.contains(&body) {
                    GeomRole::Arm
                } else {
                    GeomRole::Other
                }
            })
            .collect();
        Ok(Indices {
            qpos,
            dof,
            actuator,
            ee_site: id(model, MjtObjBase::mjOBJ_SITE, "site", "ee")?,
            grasp_site: id(model, MjtObjBase::mjOBJ_SITE, "site", "grasp_center")?,
            target_body,
            target_qpos: model.jnt_qposadr()[target_joint] as usize,
            target_dof: model.jnt_dofadr()[target_joint] as usize,
            geom_role,
        })
    }

    /// A scene with the arm in its ready configuration, the hand open, and the target placed
    /// so that its planned capture pose coincides with the gripper's grasp centre.
    pub fn at_capture_pose(kind: TargetKind) -> Result<Self> {
        let options = SceneOptions::new(kind, SceneOptions::default_target_pose(kind));
        Self::at_capture_pose_with(&options)
    }

    /// As [`Physics::at_capture_pose`], for the given scene options (damping, timestep).
    pub fn at_capture_pose_with(options: &SceneOptions) -> Result<Self> {
        let mut physics = Self::new(options)?;
        let region = options.target.grasp_region();
        let grasp_in_target = Pose::new(region.point, region.rotation());
        let target = physics
            .grasp_center_pose()
            .compose(&grasp_in_target.inverse());
        physics.set_target_pose(&target);
        physics.forward();
        Ok(physics)
    }

    pub fn options(&self) -> &SceneOptions {
        &self.options
    }
    pub fn model(&self) -> &MjModel {
        &self.model
    }
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }
    /// The compiled model, shared (for example with a renderer's copy of the data).
    pub fn shared_model(&self) -> Arc<MjModel> {
        self.model.clone()
    }

    /// Sets the robot's joint angles (rad), zeroes all velocities and controls.
    pub fn reset_robot(&mut self, q: &[f64; NJ]) {
        let qpos = self.data.qpos_mut();
        for (k, &value) in q.iter().enumerate() {
            qpos[self.index.qpos[k]] = value;
        }
        self.data.qvel_mut().fill(0.0);
        self.data.ctrl_mut().fill(0.0);
        self.data.qacc_warmstart_mut().fill(0.0);
    }

    /// Sets simulated time to zero and forgets MuJoCo's warnings of earlier episodes.
    pub fn reset_time(&mut self) {
        self.data.set_time(0.0);
        self.data
            .xfrc_applied_mut()
            .iter_mut()
            .for_each(|f| *f = [0.0; 6]);
        self.warnings_seen = self.data.warning().iter().map(|w| w.number).collect();
    }

    /// Places the target (zero velocity).
    pub fn set_target_pose(&mut self, pose: &Pose) {
        let a = self.index.target_qpos;
        let q = mujoco_quat(&pose.rotation);
        let qpos = self.data.qpos_mut();
        qpos[a..a + 3].copy_from_slice(pose.position.as_slice());
        qpos[a + 3..a + 7].copy_from_slice(&q);
        let d = self.index.target_dof;
        self.data.qvel_mut()[d..d + 6].fill(0.0);
    }

    /// Sets the target's linear (m/s, world) and angular (rad/s, body frame) velocity.
    pub fn set_target_velocity(&mut self, linear: Vector3<f64>, angular: Vector3<f64>) {
        let d = self.index.target_dof;
        let qvel = self.data.qvel_mut();
        qvel[d..d + 3].copy_from_slice(linear.as_slice());
        qvel[d + 3..d + 6].copy_from_slice(angular.as_slice());
    }

    /// A force (N, world frame) on the target's centre of mass until changed.
    pub fn apply_target_force(&mut self, force: Vector3<f64>) {
        let body = self.index.target_body;
        self.data.xfrc_applied_mut()[body] = [force.x, force.y, force.z, 0.0, 0.0, 0.0];
    }

    /// Runs MuJoCo's forward dynamics without advancing time (positions, contacts, qacc).
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Applies joint torques in N·m (actuator order), clipped by MuJoCo to the limits.
    pub fn set_torques(&mut self, tau: &[f64]) -> Result<()> {
        if tau.len() != NJ {
            return Err(SimError::Shape {
                what: "torque vector",
                got: tau.len(),
                expected: NJ,
            });
        }
        if tau.iter().any(|t| !t.is_finite()) {
            return Err(SimError::NonFinite {
                what: "torque command",
                time: self.time(),
            });
        }
        let ctrl = self.data.ctrl_mut();
        for (k, &value) in tau.iter().enumerate() {
            ctrl[self.index.actuator[k]] = value;
        }
        Ok(())
    }

    /// Finger motors at `fraction` of their limit in the closing sense (θ_i1 down, θ_i2 up),
    /// arm motors at zero.
    pub fn set_finger_torques_closing(&mut self, fraction: f64) {
        let mut tau = [0.0; NJ];
        for i in 0..FINGERS {
            tau[N_ARM + 2 * i] = -fraction * robot::SEGMENT1.torque_limit;
            tau[N_ARM + 2 * i + 1] = fraction * robot::SEGMENT2.torque_limit;
        }
        let ctrl = self.data.ctrl_mut();
        for (k, &value) in tau.iter().enumerate() {
            ctrl[self.index.actuator[k]] = value;
        }
    }

    /// One physics step. Fails when MuJoCo raised a warning (MuJoCo resets the state on
    /// instability, so continuing would return garbage) or the state is not finite.
    pub fn step(&mut self) -> Result<()> {
        self.data.step();
        self.check()
    }

    /// `n` physics steps with the current controls.
    pub fn step_n(&mut self, n: usize) -> Result<()> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    fn check(&mut self) -> Result<()> {
        let time = self.time();
        for (k, warning) in self.data.warning().iter().enumerate() {
            if warning.number != self.warnings_seen[k] {
                self.warnings_seen[k] = warning.number;
                return Err(SimError::PhysicsWarning {
                    kind: WARNING_NAMES[k.min(WARNING_NAMES.len() - 1)],
                    info: warning.lastinfo,
                    time,
                });
            }
        }
        if self.data.qpos().iter().any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite { what: "qpos", time });
        }
        if self.data.qvel().iter().any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite { what: "qvel", time });
        }
        Ok(())
    }

    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// Robot joint angles, rad (arm 1–6, then finger i joint 1, joint 2).
    pub fn joint_positions(&self) -> [f64; NJ] {
        let qpos = self.data.qpos();
        std::array::from_fn(|k| qpos[self.index.qpos[k]])
    }

    /// Robot joint velocities, rad/s.
    pub fn joint_velocities(&self) -> [f64; NJ] {
        let qvel = self.data.qvel();
        std::array::from_fn(|k| qvel[self.index.dof[k]])
    }

    fn site_pose(&self, site: usize) -> Pose {
        let p = self.data.site_xpos()[site];
        Pose::new(
            Vector3::new(p[0], p[1], p[2]),
            rotation_from_mujoco_mat(&self.data.site_xmat()[site]),
        )
    }

    /// The end-effector frame {E} (site `ee`): origin on the palm, z along the hand's axis.
    pub fn ee_pose(&self) -> Pose {
        self.site_pose(self.index.ee_site)
    }

    /// The grasp centre (site `grasp_center`), with {E}'s orientation.
    pub fn grasp_center_pose(&self) -> Pose {
        self.site_pose(self.index.grasp_site)
    }

    /// The target's frame Ω_o.
    pub fn target_pose(&self) -> Pose {
        let p = self.data.xpos()[self.index.target_body];
        Pose::new(
            Vector3::new(p[0], p[1], p[2]),
            rotation_from_mujoco_quat(&self.data.xquat()[self.index.target_body]),
        )
    }

    /// Target linear velocity (m/s, world) and angular velocity (rad/s, local).
    pub fn target_velocity(&self) -> (Vector3<f64>, Vector3<f64>) {
        let d = self.index.target_dof;
        let v = &self.data.qvel()[d..d + 6];
        (
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
        )
    }

    /// The translational and rotational site Jacobians of `grasp_center`, 3×14 each, over the
    /// robot's joints.
    pub fn grasp_center_jacobian(&self) -> (DMatrix<f64>, DMatrix<f64>) {
        let nv = self.model.ffi().nv as usize;
        let (jacp, jacr) = self.data.jac_site(true, true, self.index.grasp_site);
        let pick = |full: &[f64]| DMatrix::from_fn(3, NJ, |r, c| full[r * nv + self.index.dof[c]]);
        (pick(&jacp), pick(&jacr))
    }

    /// Whether an arm link or the base, whether the palm, and whether a finger touch the
    /// target: the cheap check run after every physics step of the approach (no contact
    /// forces computed).
    pub fn approach_contacts(&self) -> ApproachContacts {
        let (mut arm, mut palm, mut finger) = (false, false, false);
        for contact in self.data.contact() {
            let a = self.index.geom_role[contact.geom[0] as usize];
            let b = self.index.geom_role[contact.geom[1] as usize];
            match (a, b) {
                (GeomRole::Target, GeomRole::Arm) | (GeomRole::Arm, GeomRole::Target) => arm = true,
                (GeomRole::Target, GeomRole::Palm) | (GeomRole::Palm, GeomRole::Target) => {
                    palm = true
                }
                (GeomRole::Target, GeomRole::Finger(_))
                | (GeomRole::Finger(_), GeomRole::Target) => finger = true,
                _ => {}
            }
        }
        ApproachContacts { arm, palm, finger }
    }

    /// Every robot–target pair the collision pass reported (in a scene built
    /// [`SceneOptions::with_clearance`]`(r)`, every pair nearer than r): its signed distance d,
    /// m (negative: overlap), and ∂d/∂q over the arm joints, from the contact normal and the
    /// robot body's point Jacobian at the contact. Call [`Physics::forward`] first.
    pub fn target_distances(&self) -> Vec<(f64, [f64; N_ARM])> {
        let nv = self.model.ffi().nv as usize;
        let bodies = self.model.geom_bodyid();
        let mut pairs = Vec::new();
        for contact in self.data.contact() {
            let roles = [0, 1].map(|k| self.index.geom_role[contact.geom[k] as usize]);
            let robot = match roles {
                [GeomRole::Target, r] if r != GeomRole::Target && r != GeomRole::Other => 1,
                [r, GeomRole::Target] if r != GeomRole::Target && r != GeomRole::Other => 0,
                _ => continue,
            };
            // The normal points from the first geom to the second: moving the robot's point
            // along it brings the robot nearer when the robot is the first geom.
            let sign = if robot == 0 { -1.0 } else { 1.0 };
            let body = bodies[contact.geom[robot] as usize] as usize;
            let (jacp, _) = self.data.jac(true, false, &contact.pos, body);
            let gradient = std::array::from_fn(|k| {
                let column = self.index.dof[k];
                sign * (0..3)
                    .map(|r| contact.frame[r] * jacp[r * nv + column])
                    .sum::<f64>()
            });
            pairs.push((contact.dist, gradient));
        }
        pairs
    }

    /// Contacts between the robot and the target.
    pub fn target_contacts(&self) -> TargetContacts {
        let mut summary = TargetContacts::default();
        for (k, contact) in self.data.contact().iter().enumerate() {
            let a = self.index.geom_role[contact.geom[0] as usize];
            let b = self.index.geom_role[contact.geom[1] as usize];
            let other = match (a, b) {
                (GeomRole::Target, other) | (other, GeomRole::Target) => other,
                _ => continue,
            };
            match other {
                GeomRole::Finger(i) => summary.finger[i] = true,
                GeomRole::Palm => summary.palm = true,
                GeomRole::Arm => summary.arm = true,
                GeomRole::Target | GeomRole::Other => continue,
            }
            summary.points += 1;
            summary.max_penetration = summary.max_penetration.max(-contact.dist);
            let force = self.data.contact_force(k);
            summary.max_normal_force = summary.max_normal_force.max(force[0].abs());
        }
        summary
    }

    // ---- Dynamics (§2.2): τ = M(q) q̈ + C(q, q̇) q̇, G = 0 in orbit. ----

    /// The full joint-space inertia matrix M(q) over all dofs (robot then target), from
    /// MuJoCo's `mj_fullM` at the current state (call [`Physics::forward`] after changing q).
    pub fn mass_matrix_full(&self) -> DMatrix<f64> {
        let nv = self.model.ffi().nv as usize;
        let mut dense = vec![0.0; nv * nv];
        // full_m only fails for a wrong buffer size, which this is not.
        let _ = self.data.full_m(&mut dense);
        DMatrix::from_row_slice(nv, nv, &dense)
    }

    /// M(q) restricted to the robot's 14 joints (actuator order), kg·m².
    pub fn mass_matrix(&self) -> DMatrix<f64> {
        let full = self.mass_matrix_full();
        DMatrix::from_fn(NJ, NJ, |r, c| full[(self.index.dof[r], self.index.dof[c])])
    }

    /// Bias forces C(q, q̇) q̇ on the robot's joints, N·m (MuJoCo's `qfrc_bias`; no gravity).
    pub fn bias_forces(&self) -> DVector<f64> {
        let bias = self.data.qfrc_bias();
        DVector::from_fn(NJ, |k, _| bias[self.index.dof[k]])
    }

    /// Passive joint forces (damping), N·m.
    pub fn passive_forces(&self) -> DVector<f64> {
        let passive = self.data.qfrc_passive();
        DVector::from_fn(NJ, |k, _| passive[self.index.dof[k]])
    }

    /// The joint accelerations MuJoCo computed in the last forward pass, rad/s².
    pub fn joint_accelerations(&self) -> DVector<f64> {
        let qacc = self.data.qacc();
        DVector::from_fn(NJ, |k, _| qacc[self.index.dof[k]])
    }

    /// Joint torques for accelerations `qacc` at the current state, by the model of eq. 2:
    /// τ = M(q) q̈ + C(q, q̇) q̇ (no contacts, no passive forces).
    pub fn inverse_dynamics(&self, qacc: &DVector<f64>) -> DVector<f64> {
        self.mass_matrix() * qacc + self.bias_forces()
    }

    /// Kinetic energy T = ½ q̇ᵀ M(q) q̇ of the whole system (robot and target), J.
    pub fn kinetic_energy(&self) -> f64 {
        let qvel = DVector::from_column_slice(self.data.qvel());
        0.5 * (qvel.transpose() * self.mass_matrix_full() * &qvel)[(0, 0)]
    }

    /// Sets all robot joint velocities, rad/s.
    pub fn set_joint_velocities(&mut self, qdot: &[f64; NJ]) {
        let qvel = self.data.qvel_mut();
        for (k, &value) in qdot.iter().enumerate() {
            qvel[self.index.dof[k]] = value;
        }
    }
}

/// The arm's ready configuration: elbow up, hand pointing at the workspace in front of the
/// base, fingers open.
pub fn ready_configuration() -> [f64; NJ] {
    let mut q = [0.0; NJ];
    q[..N_ARM].copy_from_slice(&[0.0, 0.6, 1.2, 0.0, 0.8, 0.0]);
    for i in 0..FINGERS {
        q[N_ARM + 2 * i] = robot::OPEN_FINGER[0];
        q[N_ARM + 2 * i + 1] = robot::OPEN_FINGER[1];
    }
    q
}
