//! The reward of §3.6 as a pure function of measured quantities, so that anyone can
//! recompute it from the terms `StepInfo` carries.

use super::config::{CorridorMeasure, RewardConfig};
use serde::Serialize;

/// Inputs of one step's reward.
#[derive(Debug, Clone, Copy)]
pub struct RewardInputs {
    /// Distance from the grasp centre to the planned grasp point P, m.
    pub d_p: f64,
    /// Distance from the grasp centre to the approach-corridor goal (see
    /// `RewardConfig::corridor_slope`), m; used for r_p in the approach stage.
    pub d_c: f64,
    /// Angle between the end-effector attitude and the planned attitude R, rad.
    pub o_p: f64,
    /// Finger joint angles θ_i1, θ_i2 for i = 1…4, rad.
    pub finger_q: [[f64; 2]; 4],
    /// All four fingers touch the target within the contact window.
    pub four_finger_contact: bool,
    /// The enclose stage has begun.
    pub enclosing: bool,
    /// A finger touches the target during the approach stage.
    pub approach_finger_contact: bool,
}

/// Every term of r = k_t r_t + k_p r_p + k_g r_g.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RewardTerms {
    pub r_t: f64,
    /// r_p = 1/(1 + d + o_p), with d = d_c in the approach stage and d_p in the enclose stage.
    pub r_p: f64,
    /// r_g = Σ_i(θ_i2 − θ_i1) + c_t (0 outside the enclose stage unless configured).
    pub r_g: f64,
    /// The c_t part of r_g (0 or c_t).
    pub c_t: f64,
    /// −`approach_contact_penalty` on an approach step with a finger on the target, else 0.
    pub r_c: f64,
    /// r = k_t r_t + k_p r_p + k_g r_g + r_c.
    pub total: f64,
}

pub fn compute(config: &RewardConfig, inputs: &RewardInputs) -> RewardTerms {
    let r_t = config.r_t;
    let d = if inputs.enclosing {
        inputs.d_p
    } else {
        inputs.d_c
    };
    let r_p = 1.0 / (1.0 + d + inputs.o_p);
    let grasp_active = inputs.enclosing || config.grasp_term_in_approach;
    let [open1, open2] = crate::robot::OPEN_FINGER;
    let offset = if config.grasp_term_from_open_hand {
        open2 - open1
    } else {
        0.0
    };
    let enclosing_sum: f64 = inputs
        .finger_q
        .iter()
        .map(|[theta1, theta2]| (theta2 - theta1) - offset)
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
    let r_c = if inputs.approach_finger_contact && !inputs.enclosing {
        -config.approach_contact_penalty
    } else {
        0.0
    };
    let total = config.k_t * r_t + config.k_p * r_p + config.k_g * r_g + r_c;
    RewardTerms {
        r_t,
        r_p,
        r_g,
        c_t,
        r_c,
        total,
    }
}

/// The corridor goal G = P − u·min(c·l, `max_back`) for the grasp centre `x_b` and how far it
/// lies before P, where u is the approach axis (unit, into the target) and l the distance of
/// `x_b` from the line through P along u: the reward's corridor and the scripted controller's
/// funnel (`task::scripted::FinalApproach::Funnel`).
pub fn corridor_goal(
    x_b: &nalgebra::Vector3<f64>,
    p: &nalgebra::Vector3<f64>,
    u: &nalgebra::Vector3<f64>,
    slope: f64,
    max_back: f64,
) -> (nalgebra::Vector3<f64>, f64) {
    let e = x_b - p;
    let lateral = (e - u * e.dot(u)).norm();
    let back = (slope * lateral).min(max_back);
    (p - u * back, back)
}

/// The approach-corridor distance d_c of `RewardConfig::corridor_slope` and
/// `RewardConfig::corridor_measure`, from the grasp centre `x_b` with corridor goal
/// G = P − u·min(c·l, `PRE_GRASP_DISTANCE`), where u is the approach axis (unit, into the
/// target) and l the distance of `x_b` from the line through P along u. Slope 0 gives d_p.
pub fn corridor_distance(
    x_b: &nalgebra::Vector3<f64>,
    p: &nalgebra::Vector3<f64>,
    u: &nalgebra::Vector3<f64>,
    config: &RewardConfig,
) -> f64 {
    let (goal, back) = corridor_goal(
        x_b,
        p,
        u,
        config.corridor_slope,
        crate::targets::PRE_GRASP_DISTANCE,
    );
    let to_goal = (x_b - goal).norm();
    match config.corridor_measure {
        CorridorMeasure::Goal => to_goal,
        CorridorMeasure::Path => to_goal + back,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_formula_by_hand() {
        let config = RewardConfig {
            grasp_term_from_open_hand: false,
            ..RewardConfig::default()
        };
        let inputs = RewardInputs {
            d_p: 0.5,
            o_p: 0.25,
            finger_q: [[0.2, 1.0], [0.1, 1.2], [0.3, 0.9], [0.0, 1.1]],
            four_finger_contact: true,
            enclosing: true,
            d_c: 0.9,
            approach_finger_contact: false,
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
        assert!((approach.r_p - 1.0 / (1.0 + 0.9 + 0.25)).abs() < 1e-12);
        let brushing = compute(
            &config,
            &RewardInputs {
                enclosing: false,
                approach_finger_contact: true,
                ..inputs
            },
        );
        assert_eq!(brushing.r_c, -config.approach_contact_penalty);
        assert!((brushing.total - approach.total - brushing.r_c).abs() < 1e-12);
        // Counted from the open hand, r_g is 0 with the hand open and the paper's value plus
        // 4 × 0.9 otherwise.
        let from_open = RewardConfig::default();
        assert!(from_open.grasp_term_from_open_hand);
        let [o1, o2] = crate::robot::OPEN_FINGER;
        let open_hand = RewardInputs {
            finger_q: [[o1, o2]; 4],
            four_finger_contact: false,
            ..inputs
        };
        assert!(compute(&from_open, &open_hand).r_g.abs() < 1e-12);
        let shifted = compute(&from_open, &inputs).r_g;
        assert!((shifted - (r_g + 4.0 * (o1 - o2))).abs() < 1e-12);
    }

    #[test]
    fn the_corridor_leads_through_the_pre_grasp_point() {
        use nalgebra::Vector3;
        let p = Vector3::new(1.0, 2.0, 3.0);
        let u = Vector3::z();
        let pre = crate::targets::PRE_GRASP_DISTANCE;
        let goal = RewardConfig::default();
        // On the axis behind P the goal is P itself.
        let on_axis = p - u * 0.2;
        assert!((corridor_distance(&on_axis, &p, &u, &goal) - 0.2).abs() < 1e-12);
        // Beside P the goal is the pre-grasp point, so d_c exceeds d_p.
        let beside = p + Vector3::x() * 0.3;
        let d_c = corridor_distance(&beside, &p, &u, &goal);
        assert!((d_c - (0.3f64.powi(2) + pre * pre).sqrt()).abs() < 1e-12);
        assert!(d_c > (beside - p).norm());
        // At the pre-grasp point itself, off by less than pre/c, the goal has moved in.
        let near_axis = p - u * pre + Vector3::y() * 0.05;
        let expected = (0.05f64.powi(2) + (pre - 0.15).powi(2)).sqrt();
        assert!((corridor_distance(&near_axis, &p, &u, &goal) - expected).abs() < 1e-12);
        // Slope 0 is the paper's d_p.
        let flat = RewardConfig {
            corridor_slope: 0.0,
            ..goal
        };
        assert!((corridor_distance(&beside, &p, &u, &flat) - 0.3).abs() < 1e-12);
    }

    /// Sliding sideways onto the axis at the pre-grasp point, then in along it: the goal
    /// measure rises on the way (the ridge), the path measure falls at every step, to 0 at P.
    #[test]
    fn the_path_measure_falls_all_the_way_to_p() {
        use nalgebra::Vector3;
        let p = Vector3::new(0.5, -1.0, 2.0);
        let u = Vector3::new(1.0, 1.0, 0.0).normalize();
        let side = Vector3::z();
        let pre = crate::targets::PRE_GRASP_DISTANCE;
        let goal = RewardConfig::default();
        let path = RewardConfig {
            corridor_measure: CorridorMeasure::Path,
            ..goal.clone()
        };
        let mut points: Vec<Vector3<f64>> = (0..=40)
            .map(|i| p - u * pre + side * (0.4 * (1.0 - f64::from(i) / 40.0)))
            .collect();
        points.extend((1..=30).map(|i| p - u * (pre * (1.0 - f64::from(i) / 30.0))));
        let measure = |config: &RewardConfig| -> Vec<f64> {
            points
                .iter()
                .map(|x| corridor_distance(x, &p, &u, config))
                .collect()
        };
        let by_path = measure(&path);
        for (i, pair) in by_path.windows(2).enumerate() {
            assert!(
                pair[1] < pair[0],
                "path measure rose at point {i}: {pair:?}"
            );
        }
        assert!(by_path.last().expect("points").abs() < 1e-12);
        // On the axis at the pre-grasp point both are d_p = 0.3 m; far beside it the path
        // measure is the goal measure plus the 0.3 m still to go.
        assert!((by_path[40] - pre).abs() < 1e-12);
        let by_goal = measure(&goal);
        assert!((by_path[0] - (by_goal[0] + pre)).abs() < 1e-12);
        let lowest = by_goal[..=40].iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            by_goal[40] > lowest + 0.15,
            "the goal measure has its ridge: {lowest} before {}",
            by_goal[40]
        );
    }
}
