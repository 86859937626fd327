//! [`Recipe`]: the named sets of training choices `capture train --recipe` starts from. Each
//! flag of `capture train` that a recipe sets overrides it; `docs/training/README.md` records
//! why each value is what it is.

use capture_sim::task::action::ResidualBound;
use serde::Serialize;

/// Which recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum RecipeName {
    /// The policy acts alone (no scripted base). One environment demonstrates with the scripted
    /// controller; every transition carries the controller's action in its state as a label,
    /// and a behaviour-cloning term pulls the policy towards it beside the RL losses; half of
    /// the policy's training episodes begin with the controller rolling in for up to 25 s.
    Standalone,
    /// The policy's action is a bounded correction to the scripted controller's command.
    Residual,
}

/// The choices a recipe makes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Recipe {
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
    /// `OacConfig::bc_weight` λ_BC.
    pub bc_weight: f64,
    /// `ActorConfig::roll_in_steps`.
    pub roll_in_steps: usize,
}

impl RecipeName {
    /// The recipe's choices.
    pub fn recipe(self) -> Recipe {
        match self {
            RecipeName::Standalone => Recipe {
                residual_scale: 0.0,
                residual_bound: ResidualBound::Relative,
                initial_log_std: Some(-1.0),
                critic_burn_in_updates: 0,
                action_penalty: 0.0,
                demonstrators: 1,
                expert_labels: true,
                bc_weight: 10.0,
                roll_in_steps: 500,
            },
            RecipeName::Residual => Recipe {
                residual_scale: 0.2,
                residual_bound: ResidualBound::Relative,
                initial_log_std: Some(-1.0),
                critic_burn_in_updates: 20_000,
                action_penalty: 1.0,
                demonstrators: 1,
                expert_labels: false,
                bc_weight: 0.0,
                roll_in_steps: 0,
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
    }
}
