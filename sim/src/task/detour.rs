//! Smooth detours: a joint-space route from the arm's start to its pre-grasp angles that bends
//! away from the target by as much as the target's nearness asks, found by gradient descent
//! from the straight segment (in the manner of CHOMP, Ratliff et al. 2009, on a few sine
//! bends instead of free waypoints).
//!
//! The route is q(s) = q₀ + s·(q₁ − q₀) + Σₖ sin(kπs)·bₖ, s ∈ [0, 1], k = 1…K. Its cost is
//! C(b) = (1/M) Σᵢ Σ_pairs (ρ − d)² + μ Σₖ k²‖bₖ‖², over M samples sᵢ and every robot–target
//! pair nearer than ρ (the influence distance) at q(sᵢ), d its signed distance. MuJoCo reports
//! those pairs with their distances in a scene whose target geoms carry a margin of ρ, and
//! ∂d/∂q comes from the contact normal and the body's point Jacobian
//! ([`crate::physics::Physics::target_distances`]). A fixed number of steps from b = 0 with a
//! fixed rate makes the route a continuous function of the target's pose wherever the cost is
//! smooth: where the straight segment keeps ρ from the target the route is that segment, and
//! where it comes near it bends away by an amount that grows with the nearness, instead of
//! the unrelated paths RRT-Connect samples for neighbouring poses. A policy that copies the
//! route can then learn it as a function of the pose.

use super::joint_path::{ArmAngles, distance};
use crate::physics::{N_ARM, Physics};
use crate::pose::Pose;
use crate::scene::SceneOptions;

/// Settings of the descent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetourOptions {
    /// ρ: pairs nearer than this push the route away, m.
    pub influence: f64,
    /// K: sine bends of the route.
    pub bends: usize,
    /// M: samples of the route the cost is summed over.
    pub samples: usize,
    /// Gradient steps, all taken (no early stop, so that the result is continuous in the pose).
    pub iterations: usize,
    /// Rate of the steps, rad per unit of gradient.
    pub rate: f64,
    /// Largest change of one bend entry in one step, rad.
    pub max_step: f64,
    /// μ: weight of the bends' size against the nearness.
    pub bending: f64,
    /// Straight pieces of the returned route.
    pub pieces: usize,
}

impl Default for DetourOptions {
    fn default() -> Self {
        Self {
            influence: 0.12,
            bends: 3,
            samples: 40,
            iterations: 60,
            rate: 2.0,
            max_step: 0.05,
            bending: 0.002,
            pieces: 12,
        }
    }
}

/// The target's nearness as a field over arm configurations.
#[derive(Debug)]
pub struct ClearanceField {
    physics: Physics,
    influence: f64,
    /// Configurations evaluated so far (the descent's cost).
    pub evaluations: usize,
}

impl ClearanceField {
    /// The field of the target at `target` in the scene `options`, with influence ρ =
    /// `influence` m.
    pub fn new(options: &SceneOptions, target: &Pose, influence: f64) -> crate::Result<Self> {
        let mut physics = Physics::new(&options.clone().with_clearance(influence))?;
        physics.set_target_pose(target);
        Ok(Self {
            physics,
            influence,
            evaluations: 0,
        })
    }

    /// Σ (ρ − d)² over the robot–target pairs nearer than ρ with the arm at `arm` and the hand
    /// open, and its gradient over the arm joints.
    pub fn penalty(&mut self, arm: &ArmAngles) -> (f64, [f64; N_ARM]) {
        self.evaluations += 1;
        self.physics.reset_robot(&crate::ik::with_open_hand(arm));
        self.physics.forward();
        let mut cost = 0.0;
        let mut gradient = [0.0; N_ARM];
        for (d, dd) in self.physics.target_distances() {
            let gap = self.influence - d;
            if gap <= 0.0 {
                continue;
            }
            cost += gap * gap;
            for k in 0..N_ARM {
                gradient[k] -= 2.0 * gap * dd[k];
            }
        }
        (cost, gradient)
    }
}

/// A bent route q(s), s ∈ [0, 1], as a curve a follower can track without waypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub start: ArmAngles,
    pub end: ArmAngles,
    /// bₖ of the sine bends.
    pub bends: Vec<ArmAngles>,
}

/// Samples [`Curve::closest`] searches before it refines.
const CLOSEST_SAMPLES: usize = 64;

impl Curve {
    /// q(s), s clamped to [0, 1].
    pub fn at(&self, s: f64) -> ArmAngles {
        route_at(&self.start, &self.end, &self.bends, s.clamp(0.0, 1.0))
    }

    /// The s of the curve's point nearest `q` (joint-space distance): the nearest of
    /// [`CLOSEST_SAMPLES`] samples, refined by ternary search on the pieces beside it.
    pub fn closest(&self, q: &ArmAngles) -> f64 {
        let gap = |s: f64| distance(&self.at(s), q);
        let n = CLOSEST_SAMPLES;
        let best = (0..=n)
            .map(|i| i as f64 / n as f64)
            .min_by(|a, b| gap(*a).total_cmp(&gap(*b)))
            .unwrap_or(0.0);
        let (mut lo, mut hi) = (
            (best - 1.0 / n as f64).max(0.0),
            (best + 1.0 / n as f64).min(1.0),
        );
        for _ in 0..30 {
            let (a, b) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
            if gap(a) < gap(b) {
                hi = b;
            } else {
                lo = a;
            }
        }
        (lo + hi) / 2.0
    }

    /// Pure pursuit: the point `lookahead` rad (joint-space distance along the curve,
    /// approximately) beyond the point nearest `q`, or the end.
    pub fn carrot(&self, q: &ArmAngles, lookahead: f64) -> ArmAngles {
        let mut s = self.closest(q);
        // Walk on in small steps until the arc covered reaches the lookahead.
        let step = 1.0 / (4 * CLOSEST_SAMPLES) as f64;
        let mut covered = 0.0;
        let mut here = self.at(s);
        while s < 1.0 && covered < lookahead {
            let next_s = (s + step).min(1.0);
            let next = self.at(next_s);
            covered += distance(&next, &here);
            s = next_s;
            here = next;
        }
        here
    }
}

/// The bent route at s for bends `b`.
fn route_at(start: &ArmAngles, end: &ArmAngles, b: &[[f64; N_ARM]], s: f64) -> ArmAngles {
    std::array::from_fn(|j| {
        start[j]
            + s * (end[j] - start[j])
            + b.iter()
                .enumerate()
                .map(|(k, bk)| ((k + 1) as f64 * std::f64::consts::PI * s).sin() * bk[j])
                .sum::<f64>()
    })
}

/// What [`smooth_detour`] found.
#[derive(Debug, Clone)]
pub struct Detour {
    /// The route itself.
    pub curve: Curve,
    /// Its points after the start, [`DetourOptions::pieces`] of them, the last being the end.
    pub waypoints: Vec<ArmAngles>,
    /// The nearness cost of the straight segment and of the bent route.
    pub straight_cost: f64,
    pub cost: f64,
    /// The largest bend entry, rad.
    pub bend: f64,
}

/// The route from `start` to `end` after the descent of the module docs.
pub fn smooth_detour(
    field: &mut ClearanceField,
    start: &ArmAngles,
    end: &ArmAngles,
    options: &DetourOptions,
) -> Detour {
    let m = options.samples.max(2);
    let mut b = vec![[0.0; N_ARM]; options.bends];
    let evaluate = |field: &mut ClearanceField, b: &[[f64; N_ARM]], grad: bool| {
        let mut cost = 0.0;
        let mut g = vec![[0.0; N_ARM]; b.len()];
        for i in 1..m {
            let s = i as f64 / m as f64;
            let (c, dq) = field.penalty(&route_at(start, end, b, s));
            cost += c / m as f64;
            if grad {
                for (k, gk) in g.iter_mut().enumerate() {
                    let w = ((k + 1) as f64 * std::f64::consts::PI * s).sin() / m as f64;
                    for j in 0..N_ARM {
                        gk[j] += w * dq[j];
                    }
                }
            }
        }
        for (k, (gk, bk)) in g.iter_mut().zip(b).enumerate() {
            let weight = options.bending * ((k + 1) as f64).powi(2);
            for j in 0..N_ARM {
                cost += weight * bk[j] * bk[j];
                gk[j] += 2.0 * weight * bk[j];
            }
        }
        (cost, g)
    };
    let (straight_cost, _) = evaluate(field, &b, false);
    for _ in 0..options.iterations {
        let (_, g) = evaluate(field, &b, true);
        for (bk, gk) in b.iter_mut().zip(&g) {
            for j in 0..N_ARM {
                bk[j] -= (options.rate * gk[j]).clamp(-options.max_step, options.max_step);
            }
        }
    }
    let (cost, _) = evaluate(field, &b, false);
    let pieces = options.pieces.max(1);
    Detour {
        curve: Curve {
            start: *start,
            end: *end,
            bends: b.clone(),
        },
        waypoints: (1..=pieces)
            .map(|i| route_at(start, end, &b, i as f64 / pieces as f64))
            .collect(),
        straight_cost,
        cost,
        bend: b.iter().flatten().fold(0.0f64, |a, x| a.max(x.abs())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bends vanish at both ends: the route starts at the start and ends at the end.
    #[test]
    fn the_bent_route_keeps_its_ends() {
        let start = [0.1, -0.2, 0.3, 0.0, 0.5, -1.0];
        let end = [1.0, 0.2, -0.3, 0.4, 0.0, 1.0];
        let b = vec![[0.3; N_ARM], [-0.2; N_ARM], [0.1; N_ARM]];
        for (s, want) in [(0.0, start), (1.0, end)] {
            let got = route_at(&start, &end, &b, s);
            for j in 0..N_ARM {
                assert!((got[j] - want[j]).abs() < 1e-12, "s = {s}: {got:?}");
            }
        }
        let mid = route_at(&start, &end, &b, 0.5);
        // sin(π/2) = 1, sin(π) = 0, sin(3π/2) = −1.
        assert!((mid[0] - (0.55 + 0.3 - 0.1)).abs() < 1e-12);
    }

    /// The nearest point of a curve to a point on it is that point; the carrot lies ahead
    /// of it by about the lookahead, and is the end near the end.
    #[test]
    fn the_curve_finds_its_nearest_point_and_a_carrot_ahead() {
        let curve = Curve {
            start: [0.0; N_ARM],
            end: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            bends: vec![[0.0, 0.4, 0.0, 0.0, 0.0, 0.0]],
        };
        for s in [0.0, 0.13, 0.5, 0.91, 1.0] {
            let got = curve.closest(&curve.at(s));
            assert!((got - s).abs() < 1e-6, "{s} -> {got}");
        }
        // Off the curve: nearer to its middle than to its ends.
        let off = curve.closest(&[0.5, 0.6, 0.0, 0.0, 0.0, 0.0]);
        assert!((off - 0.5).abs() < 0.05, "{off}");
        let here = curve.at(0.3);
        let carrot = curve.carrot(&here, 0.2);
        let ahead = (0..N_ARM)
            .map(|k| (carrot[k] - here[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((0.15..=0.21).contains(&ahead), "{ahead}");
        assert!(carrot[0] > here[0]);
        let last = curve.carrot(&curve.at(0.99), 0.2);
        assert!(
            (0..N_ARM).all(|k| (last[k] - curve.end[k]).abs() < 1e-12),
            "{last:?}"
        );
    }
}
