//! One self-contained MJCF document: options, defaults, the robot and one target.

use crate::pose::Pose;
use crate::robot::{self, Damping};
use crate::targets::TargetKind;

/// Physics timestep, s. Small enough for 1 m fingers closing at full torque on a 40 kg body.
pub const TIMESTEP: f64 = 0.002;

/// What goes into a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOptions {
    pub target: TargetKind,
    /// Pose of the target's frame in the world.
    pub target_pose: Pose,
    pub damping: Damping,
    pub timestep: f64,
    pub integrator: Integrator,
    /// Collision margin of the target's geoms, m (0 in every simulated scene). Above 0 MuJoCo
    /// reports robot–target contacts from this distance on, with `gap` equal to it so that
    /// they push nothing: a path checker's copy of the scene sees a near miss as a contact.
    pub clearance: f64,
    /// The simulated model against the nominal one (mass, inertia, friction, damping),
    /// applied to the compiled model (`Physics::new`).
    pub scales: ModelScales,
    /// Range of the base joint (arm joint 1), ±degrees: Table 1 gives none; the arm is built
    /// with ±180° ([`crate::robot::ARM`]), and a wider one (a cable-wrapped joint of ±270°, as on
    /// Canadarm2) lets the arm turn the short way to a target behind the ±180° stop.
    pub base_range_deg: f64,
}

/// Scale factors of the simulated model against the nominal one (all 1: nominal).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModelScales {
    /// The target's mass and inertia.
    pub target_mass: f64,
    /// The friction of the target's geoms.
    pub target_friction: f64,
    /// Each arm link's mass and inertia (links 1…6).
    pub arm_mass: [f64; crate::physics::N_ARM],
    /// Each robot joint's damping (actuator order).
    pub joint_damping: [f64; crate::physics::NJ],
}

impl Default for ModelScales {
    fn default() -> Self {
        Self {
            target_mass: 1.0,
            target_friction: 1.0,
            arm_mass: [1.0; crate::physics::N_ARM],
            joint_damping: [1.0; crate::physics::NJ],
        }
    }
}

impl ModelScales {
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }
}

/// MuJoCo integrator of the scene. The task uses `implicitfast`, as MuJoCo recommends for
/// new models; `rk4` exists for accuracy checks of the dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Integrator {
    #[default]
    ImplicitFast,
    Rk4,
}

impl Integrator {
    fn mjcf(self) -> &'static str {
        match self {
            Integrator::ImplicitFast => "implicitfast",
            Integrator::Rk4 => "RK4",
        }
    }
}

impl SceneOptions {
    pub fn new(target: TargetKind, target_pose: Pose) -> Self {
        Self {
            target,
            target_pose,
            damping: Damping::default(),
            timestep: TIMESTEP,
            integrator: Integrator::default(),
            clearance: 0.0,
            scales: ModelScales::default(),
            base_range_deg: crate::robot::ARM[0].range_deg[1],
        }
    }

    /// The scene with the base joint's range ±`degrees`.
    pub fn with_base_range_deg(mut self, degrees: f64) -> Self {
        self.base_range_deg = degrees;
        self
    }

    /// The arm joints' ranges in this scene, rad.
    pub fn arm_ranges(&self) -> [[f64; 2]; crate::physics::N_ARM] {
        std::array::from_fn(|k| {
            let [lo, hi] = if k == 0 {
                [-self.base_range_deg, self.base_range_deg]
            } else {
                crate::robot::ARM[k].range_deg
            };
            [lo.to_radians(), hi.to_radians()]
        })
    }

    /// No joint damping: the free motion conserves kinetic energy (used by the checks).
    pub fn without_damping(mut self) -> Self {
        self.damping = Damping {
            arm: [0.0; 6],
            finger: 0.0,
        };
        self
    }

    pub fn with_integrator(mut self, integrator: Integrator) -> Self {
        self.integrator = integrator;
        self
    }

    /// The scene with its model scaled by `scales`.
    pub fn with_scales(mut self, scales: ModelScales) -> Self {
        self.scales = scales;
        self
    }

    /// The scene for a path checker: robot–target contacts count from `clearance` metres.
    pub fn with_clearance(mut self, clearance: f64) -> Self {
        self.clearance = clearance;
        self
    }

    /// The default pose of each target: in front of the arm, within its reach.
    pub fn default_target_pose(target: TargetKind) -> Pose {
        let _ = target;
        Pose::from_xyz_euler([-2.0, -1.0, 1.0, 3.053, 1.240, -1.199]).unwrap_or_default()
    }

    /// The MJCF text: stock MuJoCo (for example `python -m mujoco.viewer --mjcf scene.xml`)
    /// opens it unchanged.
    pub fn to_mjcf(&self) -> String {
        format!(
            r#"<mujoco model="capture_{target}">
  <!-- Space robot of Peng & Wang (Aerospace 2024, 11, 706), generated by `capture model export`. -->
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{timestep}" gravity="0 0 0" integrator="{integrator}" cone="elliptic" impratio="10">
    <flag energy="enable"/>
  </option>
  <size memory="8M"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>
  <statistic center="-1 -0.5 1" extent="4"/>
  <default>
{defaults}    <default class="target">
      <geom contype="2" conaffinity="1" friction="0.8 0.01 0.0001" condim="4" solref="0.005 1" solimp="0.95 0.99 0.001"{clearance}/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 10" dir="0 0 -1" directional="true"/>
{worldbody}{target_body}  </worldbody>
{contact}{actuator}</mujoco>
"#,
            target = self.target.name(),
            timestep = self.timestep,
            integrator = self.integrator.mjcf(),
            clearance = if self.clearance > 0.0 {
                format!(" margin=\"{c}\" gap=\"{c}\"", c = self.clearance)
            } else {
                String::new()
            },
            defaults = robot::defaults_xml(self.damping),
            worldbody = robot::worldbody_xml(self.damping, self.base_range_deg),
            target_body = self.target.body_xml(&self.target_pose),
            contact = robot::contact_xml(),
            actuator = robot::actuator_xml(),
        )
    }
}
