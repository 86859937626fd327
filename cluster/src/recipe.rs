//! [`Recipe`]: the named sets of training choices a training run starts from
//! (`capture train --recipe`). Every choice a recipe makes can be overridden one by one; with
//! no override, `capture train` trains exactly [`RecipeName::Standalone`].
//! `docs/training/README.md` records why each value is what it is.

use capture_actor::config::LabelRows;
use capture_actor::hand_over::RollInCurriculum;
use capture_sim::task::action::{ArmAction, ResidualBound};
use serde::{Deserialize, Serialize};

/// Which recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecipeName {
    /// The policy acts alone (no scripted base). One environment demonstrates with the scripted
    /// controller; every transition carries the controller's action in its state as a label,
    /// and a behaviour-cloning term pulls the policy towards it beside the RL losses; half of
    /// the policy's training episodes begin with the controller rolling in for up to 25 s.
    #[default]
    Standalone,
    /// `standalone` with the hand-over point of the roll-ins moving back (Jump-Start RL):
    /// three quarters of the policy's episodes begin with the controller acting for about
    /// 30 s, and that roll-in shortens by 50 decisions (2.5 s) each time the policy captures in
    /// half of the last 12 episodes handed over at the present length, or the controller itself
    /// finished half of the last 12 drawn there before handing over, down to none.
    JumpStart,
    /// The policy's action is a bounded correction to the scripted controller's command.
    Residual,
}

impl RecipeName {
    /// Every recipe, in the order `--help` lists them.
    pub const ALL: [RecipeName; 3] = [Self::Standalone, Self::JumpStart, Self::Residual];

    /// The name `--recipe` takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Standalone => "standalone",
            Self::JumpStart => "jump-start",
            Self::Residual => "residual",
        }
    }
}

impl std::fmt::Display for RecipeName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for RecipeName {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|recipe| recipe.name() == text)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|r| r.name()).collect();
                format!("unknown recipe `{text}`: use {}", names.join(", "))
            })
    }
}

/// The choices a recipe makes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Recipe {
    /// What the arm part of the action commands (`ActionConfig::arm`).
    pub arm_action: ArmAction,
    /// δ of OAC's optimistic shift (`OacConfig::delta`; β_UB comes from the preset). SAC
    /// sets both to 0.
    pub delta: f64,
    /// Target entropy of the temperature loss (`OacConfig::target_entropy`).
    pub target_entropy: f64,
    /// `ActionConfig::residual_scale` k (0: the policy acts alone).
    pub residual_scale: f64,
    /// `ActionConfig::residual_bound`.
    pub residual_bound: ResidualBound,
    /// `OacConfig::initial_log_std` (`None`: the output layer is drawn like the others).
    pub initial_log_std: Option<f64>,
    /// `OacConfig::critic_burn_in_updates`.
    pub critic_burn_in_updates: u64,
    /// `OacConfig::action_penalty` λ_a.
    pub action_penalty: f64,
    /// `ActorConfig::demonstrators`.
    pub demonstrators: usize,
    /// `ActorConfig::expert_labels`.
    pub expert_labels: bool,
    /// `ActorConfig::label_rows`.
    #[serde(default)]
    pub label_rows: LabelRows,
    /// `OacConfig::bc_weight` λ_BC.
    pub bc_weight: f64,
    /// `ActorConfig::roll_in_steps`.
    pub roll_in_steps: usize,
    /// `ActorConfig::roll_in_fraction`.
    pub roll_in_fraction: f64,
    /// `ActorConfig::roll_in_curriculum`.
    pub roll_in_curriculum: Option<RollInCurriculum>,
}

impl RecipeName {
    /// The recipe's choices.
    pub fn recipe(self) -> Recipe {
        match self {
            RecipeName::Standalone => Recipe {
                arm_action: ArmAction::JointVelocity,
                delta: 1.0,
                target_entropy: 0.0,
                residual_scale: 0.0,
                residual_bound: ResidualBound::Relative,
                initial_log_std: Some(-1.0),
                critic_burn_in_updates: 0,
                action_penalty: 0.0,
                demonstrators: 1,
                expert_labels: true,
                label_rows: LabelRows::All,
                bc_weight: 10.0,
                roll_in_steps: 500,
                roll_in_fraction: 0.5,
                roll_in_curriculum: None,
            },
            RecipeName::JumpStart => Recipe {
                roll_in_steps: 600,
                roll_in_fraction: 0.75,
                roll_in_curriculum: Some(RollInCurriculum::default()),
                ..RecipeName::Standalone.recipe()
            },
            RecipeName::Residual => Recipe {
                residual_scale: 0.2,
                critic_burn_in_updates: 20_000,
                action_penalty: 1.0,
                expert_labels: false,
                bc_weight: 0.0,
                roll_in_steps: 0,
                ..RecipeName::Standalone.recipe()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_standalone_recipe_has_no_scripted_base() {
        let recipe = RecipeName::Standalone.recipe();
        assert_eq!(recipe.residual_scale, 0.0);
        assert!(recipe.expert_labels && recipe.bc_weight > 0.0);
        let residual = RecipeName::Residual.recipe();
        assert!(residual.residual_scale > 0.0 && !residual.expert_labels);
        let jump_start = RecipeName::JumpStart.recipe();
        assert_eq!(jump_start.residual_scale, 0.0);
        assert!(jump_start.roll_in_curriculum.is_some() && jump_start.roll_in_steps > 0);
    }

    #[test]
    fn names_parse_back_and_unknown_ones_list_the_choices() {
        for recipe in RecipeName::ALL {
            assert_eq!(recipe.name().parse::<RecipeName>(), Ok(recipe));
            assert_eq!(
                serde_json::to_value(recipe).expect("serialise"),
                serde_json::Value::String(recipe.name().into())
            );
        }
        let error = "paper".parse::<RecipeName>().expect_err("no such recipe");
        assert!(
            error.contains("standalone, jump-start, residual"),
            "{error}"
        );
    }
}
