//! Collision-free joint-space paths of the arm around a target, for the scripted controller's
//! way to the pre-grasp pose: a checker on a copy of the scene whose target is inflated by a
//! clearance, RRT-Connect (Kuffner & LaValle 2000) between two arm configurations, and a greedy
//! shortcut of what it finds. The hand is held open along every checked path, as it is during
//! the approach.

use crate::ik::with_open_hand;
use crate::physics::{N_ARM, Physics};
use crate::pose::Pose;
use crate::scene::SceneOptions;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An arm configuration, rad.
pub type ArmAngles = [f64; N_ARM];

/// Tests arm configurations and straight joint-space segments against one target pose.
#[derive(Debug)]
pub struct PathChecker {
    physics: Physics,
    /// Largest joint change between two checked samples of a segment, rad.
    resolution: f64,
    /// Configurations tested so far (the planner's cost).
    pub checks: usize,
}

impl PathChecker {
    /// A checker for the scene `options` with the target at `target`, counting every robot part
    /// closer than `clearance` metres to the target as touching it.
    pub fn new(options: &SceneOptions, target: &Pose, clearance: f64) -> crate::Result<Self> {
        let mut physics = Physics::new(&options.clone().with_clearance(clearance))?;
        physics.set_target_pose(target);
        Ok(Self {
            physics,
            resolution: 0.02,
            checks: 0,
        })
    }

    /// Whether the arm at `arm` with the hand open keeps its clearance from the target.
    pub fn is_free(&mut self, arm: &ArmAngles) -> bool {
        self.checks += 1;
        self.physics.reset_robot(&with_open_hand(arm));
        self.physics.forward();
        self.physics.target_contacts().points == 0
    }

    /// Whether the straight joint-space segment from `from` to `to` (both ends included) is free.
    pub fn segment_free(&mut self, from: &ArmAngles, to: &ArmAngles) -> bool {
        let span = (0..N_ARM)
            .map(|k| (to[k] - from[k]).abs())
            .fold(0.0, f64::max);
        let samples = (span / self.resolution).ceil().max(1.0) as usize;
        // Ends first: a blocked end is the commonest failure and costs one check.
        if !self.is_free(to) || !self.is_free(from) {
            return false;
        }
        (1..samples).all(|i| {
            let s = i as f64 / samples as f64;
            self.is_free(&lerp(from, to, s))
        })
    }

    /// Whether the piecewise straight path through `path`'s points, in order, is free (each
    /// segment as [`PathChecker::segment_free`], stopping at the first blocked one; a path of
    /// one point is that point).
    pub fn path_free(&mut self, path: &[ArmAngles]) -> bool {
        match path {
            [only] => self.is_free(only),
            _ => path.windows(2).all(|w| self.segment_free(&w[0], &w[1])),
        }
    }
}

fn lerp(from: &ArmAngles, to: &ArmAngles, s: f64) -> ArmAngles {
    std::array::from_fn(|k| from[k] + s * (to[k] - from[k]))
}

/// The joint-space (Euclidean) distance between two arm configurations, rad.
pub(crate) fn distance(a: &ArmAngles, b: &ArmAngles) -> f64 {
    (0..N_ARM)
        .map(|k| (a[k] - b[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Limits of the search.
#[derive(Debug, Clone, Copy)]
pub struct RrtOptions {
    /// Samples drawn before giving up.
    pub max_iterations: usize,
    /// Longest edge of the trees (Euclidean in joint space), rad.
    pub step: f64,
    /// Seed of the sampler: the same seed, start, goal and scene give the same path.
    pub seed: u64,
}

impl Default for RrtOptions {
    fn default() -> Self {
        Self {
            max_iterations: 3000,
            step: 0.3,
            seed: 0,
        }
    }
}

struct Tree {
    nodes: Vec<ArmAngles>,
    parent: Vec<usize>,
}

enum Extend {
    Trapped,
    Advanced(usize),
    Reached(usize),
}

impl Tree {
    fn new(root: ArmAngles) -> Self {
        Self {
            nodes: vec![root],
            parent: vec![0],
        }
    }

    fn nearest(&self, q: &ArmAngles) -> usize {
        let mut best = (0, f64::INFINITY);
        for (i, node) in self.nodes.iter().enumerate() {
            let d = distance(node, q);
            if d < best.1 {
                best = (i, d);
            }
        }
        best.0
    }

    fn extend(&mut self, checker: &mut PathChecker, q: &ArmAngles, step: f64) -> Extend {
        let near = self.nearest(q);
        let from = self.nodes[near];
        let d = distance(&from, q);
        let (to, reached) = if d <= step {
            (*q, true)
        } else {
            (lerp(&from, q, step / d), false)
        };
        if !checker.segment_free(&from, &to) {
            return Extend::Trapped;
        }
        self.nodes.push(to);
        self.parent.push(near);
        let index = self.nodes.len() - 1;
        if reached {
            Extend::Reached(index)
        } else {
            Extend::Advanced(index)
        }
    }

    fn connect(&mut self, checker: &mut PathChecker, q: &ArmAngles, step: f64) -> Option<usize> {
        loop {
            match self.extend(checker, q, step) {
                Extend::Trapped => return None,
                Extend::Reached(index) => return Some(index),
                Extend::Advanced(_) => {}
            }
        }
    }

    /// The nodes from the root to `index`.
    fn path_to(&self, mut index: usize) -> Vec<ArmAngles> {
        let mut path = vec![self.nodes[index]];
        while index != 0 {
            index = self.parent[index];
            path.push(self.nodes[index]);
        }
        path.reverse();
        path
    }
}

/// A uniformly drawn configuration within the arm's joint ranges `ranges`, rad.
fn sample(rng: &mut ChaCha8Rng, ranges: &[[f64; 2]; N_ARM]) -> ArmAngles {
    std::array::from_fn(|k| {
        let [lo, hi] = ranges[k];
        rng.random_range(lo..hi)
    })
}

/// A free piecewise straight path from `start` to `goal` (both included), or `None` when
/// either end is blocked or none was found within `options.max_iterations`.
pub fn rrt_connect(
    checker: &mut PathChecker,
    start: &ArmAngles,
    goal: &ArmAngles,
    options: &RrtOptions,
) -> Option<Vec<ArmAngles>> {
    if !checker.is_free(start) || !checker.is_free(goal) {
        return None;
    }
    if checker.segment_free(start, goal) {
        return Some(vec![*start, *goal]);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut from_start = Tree::new(*start);
    let mut from_goal = Tree::new(*goal);
    let mut start_side = true;
    let ranges = checker.physics.options().arm_ranges();
    for _ in 0..options.max_iterations {
        let q = sample(&mut rng, &ranges);
        let (grow, other) = if start_side {
            (&mut from_start, &mut from_goal)
        } else {
            (&mut from_goal, &mut from_start)
        };
        let new = match grow.extend(checker, &q, options.step) {
            Extend::Trapped => None,
            Extend::Advanced(index) | Extend::Reached(index) => Some(index),
        };
        if let Some(new) = new {
            let q_new = grow.nodes[new];
            if let Some(met) = other.connect(checker, &q_new, options.step) {
                let (start_index, goal_index) = if start_side { (new, met) } else { (met, new) };
                let mut path = from_start.path_to(start_index);
                let mut back = from_goal.path_to(goal_index);
                back.reverse();
                path.extend(back.into_iter().skip(1));
                return Some(path);
            }
        }
        start_side = !start_side;
    }
    None
}

/// `path` with every waypoint dropped that a free straight segment can skip: from each kept
/// waypoint, the farthest later one it sees directly comes next.
pub fn shortcut(checker: &mut PathChecker, path: &[ArmAngles]) -> Vec<ArmAngles> {
    let Some(first) = path.first() else {
        return Vec::new();
    };
    let mut kept = vec![*first];
    let mut i = 0;
    while i + 1 < path.len() {
        let mut next = i + 1;
        for j in (i + 2..path.len()).rev() {
            if checker.segment_free(&path[i], &path[j]) {
                next = j;
                break;
            }
        }
        kept.push(path[next]);
        i = next;
    }
    kept
}

/// `path` shortened by `attempts` random shortcuts: two points drawn along the path (by joint
/// distance travelled) are joined by a straight segment wherever that segment is free, then
/// the waypoints a free segment can skip are dropped ([`shortcut`]). Ends are kept.
pub fn smooth(
    checker: &mut PathChecker,
    path: &[ArmAngles],
    attempts: usize,
    seed: u64,
) -> Vec<ArmAngles> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut path = path.to_vec();
    for _ in 0..attempts {
        if path.len() < 3 {
            break;
        }
        let lengths: Vec<f64> = path.windows(2).map(|w| distance(&w[0], &w[1])).collect();
        let total: f64 = lengths.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut a = rng.random_range(0.0..total);
        let mut b = rng.random_range(0.0..total);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        let (i, qa) = point_along(&path, &lengths, a);
        let (j, qb) = point_along(&path, &lengths, b);
        // Only worth it when a corner lies between the two points.
        if j <= i || !checker.segment_free(&qa, &qb) {
            continue;
        }
        let mut shorter = path[..=i].to_vec();
        shorter.push(qa);
        shorter.push(qb);
        shorter.extend_from_slice(&path[j + 1..]);
        path = shorter;
    }
    shortcut(checker, &path)
}

/// The point at distance `at` along `path` and the index of the segment's first waypoint.
fn point_along(path: &[ArmAngles], lengths: &[f64], at: f64) -> (usize, ArmAngles) {
    let mut left = at;
    for (i, &length) in lengths.iter().enumerate() {
        if left <= length || i + 1 == lengths.len() {
            let s = if length > 0.0 {
                (left / length).min(1.0)
            } else {
                0.0
            };
            return (i, lerp(&path[i], &path[i + 1], s));
        }
        left -= length;
    }
    (0, path[0])
}

/// Time to run `path` with every joint capped at `max_joint_speed`, s: the sum over its
/// segments of the largest joint change over the cap.
pub fn duration(path: &[ArmAngles], max_joint_speed: f64) -> f64 {
    path.windows(2)
        .map(|w| {
            (0..N_ARM)
                .map(|k| (w[1][k] - w[0][k]).abs())
                .fold(0.0, f64::max)
                / max_joint_speed
        })
        .sum()
}
