//! A two-link planar reacher in MJCF, after Gymnasium's `Reacher-v5` (itself after dm_control's
//! `reacher`): the same model (0.1 m links, motors of gear 200, joint armature and damping 1,
//! 10 ms RK4 step), the same 20 ms control period (two physics steps), 50-step episodes, the same
//! 10-entry observation and reward r = −‖fingertip − target‖ − w Σ aᵢ² (w = 1 as there).
//!
//! The target is a point drawn per episode uniformly in the disc of radius 0.2 m; it is not a
//! body of the model (it has no dynamics), so nothing but the arm is simulated.

use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Environment, Transition, check_action};
use crate::{Result, SimError};

/// Observation: cos q (2), sin q (2), target (2), q̇ (2), fingertip − target in the plane (2).
pub const REACHER_OBS_DIM: usize = 10;
/// Action: two normalised joint torques.
pub const REACHER_ACT_DIM: usize = 2;

/// The model (Gymnasium's `reacher.xml` without the arena walls and the target body).
const MJCF: &str = r#"<mujoco model="reacher">
  <compiler angle="radian" inertiafromgeom="true"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom contype="0" conaffinity="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>
  <option gravity="0 0 -9.81" integrator="RK4" timestep="0.01"/>
  <worldbody>
    <geom name="ground" type="plane" pos="0 0 0" size="1 1 10" rgba="0.9 0.9 0.9 1"/>
    <geom name="root" type="cylinder" fromto="0 0 0 0 0 0.02" size=".011"/>
    <body name="body0" pos="0 0 .01">
      <geom name="link0" type="capsule" fromto="0 0 0 0.1 0 0" size=".01"/>
      <joint name="joint0" type="hinge" axis="0 0 1" pos="0 0 0" limited="false"/>
      <body name="body1" pos="0.1 0 0">
        <joint name="joint1" type="hinge" axis="0 0 1" pos="0 0 0" range="-3.0 3.0"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.1 0 0" size=".01"/>
        <site name="fingertip" pos="0.11 0 0" size=".01"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="joint0" ctrllimited="true" ctrlrange="-1.0 1.0" gear="200.0"/>
    <motor joint="joint1" ctrllimited="true" ctrlrange="-1.0 1.0" gear="200.0"/>
  </actuator>
</mujoco>"#;

/// The reacher's settings (the defaults are Gymnasium's).
#[derive(Debug, Clone, PartialEq)]
pub struct ReacherConfig {
    /// Physics steps per control step (10 ms each).
    pub frame_skip: usize,
    /// Control steps per episode; reaching it truncates.
    pub max_steps: usize,
    /// Weight w of the control cost w Σ aᵢ².
    pub control_cost: f64,
    /// Radius of the disc the target is drawn in, m.
    pub target_radius: f64,
}

impl Default for ReacherConfig {
    fn default() -> Self {
        Self {
            frame_skip: 2,
            max_steps: 50,
            control_cost: 1.0,
            target_radius: 0.2,
        }
    }
}

/// The reacher environment.
#[derive(Debug)]
pub struct Reacher {
    config: ReacherConfig,
    data: MjData<Arc<MjModel>>,
    fingertip: usize,
    target: [f64; 2],
    steps: usize,
    /// `None` before the first reset and after the episode ended.
    running: bool,
}

impl Reacher {
    /// Compiles the model.
    pub fn new(config: ReacherConfig) -> Result<Self> {
        if config.frame_skip == 0 || config.max_steps == 0 {
            return Err(SimError::Config(
                "reacher frame_skip and max_steps must be positive".into(),
            ));
        }
        crate::check_mujoco_version()?;
        let model =
            MjModel::from_xml_string(MJCF).map_err(|error| SimError::Compile(error.to_string()))?;
        let fingertip = model
            .name_to_id(MjtObjBase::mjOBJ_SITE, "fingertip")
            .ok_or_else(|| SimError::MissingName {
                kind: "site",
                name: "fingertip".into(),
            })?;
        let data = MjData::new(Arc::new(model));
        Ok(Self {
            config,
            data,
            fingertip,
            target: [0.0; 2],
            steps: 0,
            running: false,
        })
    }

    /// The current episode's target, m.
    pub fn target(&self) -> [f64; 2] {
        self.target
    }

    /// The fingertip's position in the plane, m.
    pub fn fingertip(&self) -> [f64; 2] {
        let p = self.data.site_xpos()[self.fingertip];
        [p[0], p[1]]
    }

    fn observe(&self) -> Vec<f32> {
        let (q, qdot) = (self.data.qpos(), self.data.qvel());
        let tip = self.fingertip();
        let values = [
            q[0].cos(),
            q[1].cos(),
            q[0].sin(),
            q[1].sin(),
            self.target[0],
            self.target[1],
            qdot[0],
            qdot[1],
            tip[0] - self.target[0],
            tip[1] - self.target[1],
        ];
        values.iter().map(|&v| v as f32).collect()
    }

    fn distance(&self) -> f64 {
        let tip = self.fingertip();
        (tip[0] - self.target[0]).hypot(tip[1] - self.target[1])
    }
}

impl Environment for Reacher {
    fn obs_dim(&self) -> usize {
        REACHER_OBS_DIM
    }

    fn act_dim(&self) -> usize {
        REACHER_ACT_DIM
    }

    fn max_steps(&self) -> usize {
        self.config.max_steps
    }

    /// q ~ U(−0.1, 0.1)², q̇ ~ U(−0.005, 0.005)², target uniform in the disc (Gymnasium's draw).
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let radius = self.config.target_radius;
        self.target = loop {
            let x = rng.random_range(-radius..radius);
            let y = rng.random_range(-radius..radius);
            if x.hypot(y) < radius {
                break [x, y];
            }
        };
        for q in self.data.qpos_mut().iter_mut() {
            *q = rng.random_range(-0.1..0.1);
        }
        for v in self.data.qvel_mut().iter_mut() {
            *v = rng.random_range(-0.005..0.005);
        }
        self.data.ctrl_mut().fill(0.0);
        self.data.qacc_warmstart_mut().fill(0.0);
        self.data.set_time(0.0);
        self.data.forward();
        self.steps = 0;
        self.running = true;
        Ok(self.observe())
    }

    fn step(&mut self, action: &[f32]) -> Result<Transition> {
        if !self.running {
            return Err(SimError::EpisodeOver);
        }
        check_action(action, REACHER_ACT_DIM)?;
        let clipped: Vec<f64> = action
            .iter()
            .map(|&a| f64::from(a.clamp(-1.0, 1.0)))
            .collect();
        self.data.ctrl_mut().copy_from_slice(&clipped);
        for _ in 0..self.config.frame_skip {
            self.data.step();
        }
        if self
            .data
            .qpos()
            .iter()
            .chain(self.data.qvel())
            .any(|v| !v.is_finite())
        {
            self.running = false;
            return Err(SimError::NonFinite {
                what: "reacher state",
                time: self.data.time(),
            });
        }
        self.steps += 1;
        let control: f64 = clipped.iter().map(|a| a * a).sum();
        let reward = -self.distance() - self.config.control_cost * control;
        let truncated = self.steps >= self.config.max_steps;
        self.running = !truncated;
        Ok(Transition {
            observation: self.observe(),
            reward,
            terminated: false,
            truncated,
            success: None,
        })
    }
}
