//! The reward of §3.6 as a pure function of measured quantities, so that anyone can
//! recompute it from the terms `StepInfo` carries.

use super::config::RewardConfig;
use serde::Serialize;

/// Inputs of one step's reward.
#[derive(Debug, Clone, Copy)]
pub struct RewardInputs {
    /// Distance from the grasp centre to the planned grasp point P, m.
    pub d_p: f64,
    /// Angle between the end-effector attitude and the planned attitude R, rad.
    pub o_p: f64,
    /// Finger joint angles θ_i1, θ_i2 for i = 1…4, rad.
    pub finger_q: [[f64; 2]; 4],
    /// All four fingers touch the target within the contact window.
    pub four_finger_contact: bool,
    /// The enclose stage has begun.
    pub enclosing: bool,
}

/// Every term of r = k_t r_t + k_p r_p + k_g r_g.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RewardTerms {
    pub r_t: f64,
    /// r_p = 1/(1 + d_p + o_p).
    pub r_p: f64,
    /// r_g = Σ_i(θ_i2 − θ_i1) + c_t (0 outside the enclose stage unless configured).
    pub r_g: f64,
    /// The c_t part of r_g (0 or c_t).
    pub c_t: f64,
    /// r = k_t r_t + k_p r_p + k_g r_g.
    pub total: f64,
}

pub fn compute(config: &RewardConfig, inputs: &RewardInputs) -> RewardTerms {
    let r_t = config.r_t;
    let r_p = 1.0 / (1.0 + inputs.d_p + inputs.o_p);
    let grasp_active = inputs.enclosing || config.grasp_term_in_approach;
    let enclosing_sum: f64 = inputs
        .finger_q
        .iter()
        .map(|[theta1, theta2]| theta2 - theta1)
        .sum();
    let c_t = if inputs.enclosing && inputs.four_finger_contact {
        config.c_t
    } else {
        0.0
    };
    let r_g = if grasp_active {
        enclosing_sum + c_t
    } else {
        0.0
    };
    let total = config.k_t * r_t + config.k_p * r_p + config.k_g * r_g;
    RewardTerms {
        r_t,
        r_p,
        r_g,
        c_t,
        total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_formula_by_hand() {
        let config = RewardConfig::default();
        let inputs = RewardInputs {
            d_p: 0.5,
            o_p: 0.25,
            finger_q: [[0.2, 1.0], [0.1, 1.2], [0.3, 0.9], [0.0, 1.1]],
            four_finger_contact: true,
            enclosing: true,
        };
        let terms = compute(&config, &inputs);
        let r_p = 1.0 / 1.75;
        let r_g = (0.8 + 1.1 + 0.6 + 1.1) + config.c_t;
        assert!((terms.r_p - r_p).abs() < 1e-12);
        assert!((terms.r_g - r_g).abs() < 1e-12);
        assert!((terms.total - (config.k_t * config.r_t + 0.5 * r_p + 0.5 * r_g)).abs() < 1e-12);
        let approach = compute(
            &config,
            &RewardInputs {
                enclosing: false,
                ..inputs
            },
        );
        assert_eq!(approach.r_g, 0.0);
        assert_eq!(approach.c_t, 0.0);
    }
}
