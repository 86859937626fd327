//! `[task.scripted]`: the scripted controller's settings, apart from the controller
//! ([`super::scripted`]) so that the task config holds them without depending on it.

use super::detour::DetourOptions;
use serde::{Deserialize, Serialize};

/// The scripted controller's settings in the task config (`[task.scripted]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScriptedConfig {
    /// How the route to the pre-grasp pose is picked.
    pub route: Route,
    /// How the hand goes from the end of that route to g.
    pub final_approach: FinalApproach,
    /// How far every part of the robot keeps from the target on a planned route, m
    /// (default [`PATH_CLEARANCE`]). A wider margin leaves room for a policy that copies the
    /// route with an error; where no route keeps it, the planner falls back as it does when
    /// every route is blocked.
    pub clearance: f64,
    /// In which order [`Route::Detour`] tries the IK branches.
    pub detour_order: DetourOrder,
    /// ρ of [`Route::Detour`]: robot–target pairs nearer than this push the route away, m.
    pub detour_influence: f64,
}

/// The order in which [`Route::Detour`] tries the IK branches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetourOrder {
    /// Nearest first: by the duration of the straight segment to each. Which branch is the
    /// nearest changes from pose to pose; cloned (training seed 0), 136 of 400 held out
    /// against 188 for `Seeded` (docs/training/README.md, "Session 26").
    Nearest,
    /// In the order of the IK seeds: the solution from the arm's start configuration first
    /// (it moves continuously with the pose as long as the solver converges), then from the
    /// ready configuration, then from the base turned in steps.
    #[default]
    Seeded,
}

impl Default for ScriptedConfig {
    fn default() -> Self {
        Self {
            route: Route::default(),
            final_approach: FinalApproach::default(),
            clearance: PATH_CLEARANCE,
            detour_order: DetourOrder::default(),
            detour_influence: DetourOptions::default().influence,
        }
    }
}

impl ScriptedConfig {
    /// Refuses a clearance that is negative, not finite or wider than the arm's reach, and a
    /// detour influence outside (0, 1] m.
    pub fn validate(&self) -> crate::Result<()> {
        if !(self.clearance.is_finite() && (0.0..=0.5).contains(&self.clearance)) {
            return Err(crate::SimError::Config(format!(
                "task.scripted.clearance {} is not a distance in [0, 0.5] m",
                self.clearance
            )));
        }
        if !(self.detour_influence.is_finite()
            && self.detour_influence > 0.0
            && self.detour_influence <= 1.0)
        {
            return Err(crate::SimError::Config(format!(
                "task.scripted.detour_influence {} is not a distance in (0, 1] m",
                self.detour_influence
            )));
        }
        Ok(())
    }
}

/// How the scripted controller moves the hand onto g at the end of its route.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FinalApproach {
    /// To the pre-grasp point on the approach axis, then, once it has come within
    /// 5 cm of it (a latch the state does not show), along the axis to P.
    #[default]
    Latch,
    /// Within [`FUNNEL_RADIUS`](super::scripted::FUNNEL_RADIUS) of P, a memoryless funnel: the hand heads for the point
    /// G = P − u·min(c·l, stand-off) on the approach axis u, l being its distance from the
    /// axis and c = [`FUNNEL_SLOPE`](super::scripted::FUNNEL_SLOPE) (the reward's approach corridor), so that it comes onto
    /// the axis before it moves in. The command is a continuous function of the state
    /// there, where under `Latch` two commands (back to the pre-grasp point, on to P) meet at
    /// nearby states. Cloned in the twist space it scored as `Latch` did (28 of 400 held out;
    /// docs/training/README.md, "Session 21").
    Funnel,
}

/// How the scripted controller picks its route to the pre-grasp angles.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Route {
    /// The quickest free route over every inverse-kinematics branch found (fourteen IK
    /// starting points) and three kinds of route: straight, through the raised arm, and a
    /// shortcut RRT-Connect path. Which branch wins can change between neighbouring poses.
    #[default]
    Quickest,
    /// One IK branch, solved from the ready configuration with its base turned towards P,
    /// reached by the first free route of: straight; through the raised arm; through a via
    /// point out on the approach axis. RRT-Connect to that branch only where all three are
    /// blocked, and the quickest search only where that fails too. Meant as a teacher whose
    /// route changes less between neighbouring poses; on held-out poses RRT-Connect still
    /// plans as many routes as under `Quickest` (docs/training/README.md, "Session 20").
    Consistent,
    /// No joint-space plan: the resolved-rate law from the start, heading for the funnel's
    /// goal (see [`FinalApproach::Funnel`]) at every distance, so off the approach axis for
    /// the pre-grasp point [`PRE_GRASP_DISTANCE`](crate::targets::PRE_GRASP_DISTANCE) out and then in along the axis. The command
    /// is a function of the state alone, a teacher a network can copy. It goes straight in
    /// the hand's space and avoids nothing, so it suits targets whose grasp opens towards the
    /// hand (the `facing` scenarios).
    Cartesian,
    /// The IK branches of `Quickest`, in the order `detour_order` says; to each of the first
    /// [`DETOUR_BRANCHES`] the straight segment bent away from the target by gradient descent
    /// on its nearness ([`super::detour`]); the first bent route that keeps the clearance wins.
    /// Where the straight segment keeps its distance the route is that segment, and elsewhere
    /// it bends by an amount that varies smoothly with the pose. Where no bent route is free,
    /// the search of `Quickest`.
    Detour,
}

/// IK branches [`Route::Detour`] bends a route to before it falls back on the quickest search.
pub const DETOUR_BRANCHES: usize = 3;

/// How far every part of the robot keeps from the target on a planned path, m: room for the
/// tracking error of the computed-torque law between the checked samples.
pub const PATH_CLEARANCE: f64 = 0.03;
