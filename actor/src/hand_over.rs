//! Where the scripted controller hands a guided episode over to the policy (Jump-Start RL,
//! Uchendu et al. 2023).
//!
//! A guided episode starts with the scripted controller acting for h decisions; then the
//! policy acts until the episode ends. Without a curriculum h is drawn uniformly from
//! `0..=horizon` for every guided episode. With one ([`RollInCurriculum`]), h is drawn from
//! the band `horizon − step ..= horizon` and the horizon moves back by `step` decisions
//! whenever the policy has captured in at least `threshold` of the last `window` guided
//! episodes handed over in the present band: the policy first learns to finish from late in
//! the task, near the capture pose, and then from ever earlier states, until it starts from
//! the first decision (h = 0), which is how it acts at evaluation.
//!
//! An episode whose target the controller captured during its roll-in, or that ended before
//! the hand-over, tells nothing of the policy and never counts as the policy's capture. It
//! does say that the band lies past where the controller itself finishes, so the horizon also
//! moves back when at least `threshold` of the last `window` episodes drawn in the band were
//! finished by the controller: a starting horizon longer than the controller's own episodes
//! calibrates itself down to where the policy first acts. Both rules look at a sliding window,
//! so a run of luck in the window also moves the horizon: over many episodes a band where the
//! controller finishes a third of the episodes will, by chance, show half of 12 at some point.

use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// How the hand-over point moves back (`ActorConfig::roll_in_curriculum`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RollInCurriculum {
    /// Decisions the horizon moves back by, and the width of the band h is drawn from.
    pub step: usize,
    /// Guided episodes in the present band over which the capture rate is measured.
    pub window: usize,
    /// Capture rate over `window` at which the horizon moves back, in [0, 1].
    pub threshold: f64,
}

impl Default for RollInCurriculum {
    fn default() -> Self {
        Self {
            step: 50,
            window: 12,
            threshold: 0.5,
        }
    }
}

/// How a guided episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuidedEnd {
    /// The controller captured the target during its roll-in, or the episode ended before the
    /// hand-over: nothing the policy did decided it.
    ControllerFinished,
    /// The policy acted after the hand-over and the target was captured.
    Captured,
    /// The policy acted after the hand-over and the target was not captured.
    Failed,
}

/// A move of the horizon back ([`HandOver::record`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Moved {
    /// The new horizon, in decisions.
    pub horizon: usize,
    /// Whether the policy's captures moved it (else the controller finishing in the band).
    pub by_policy: bool,
}

/// The hand-over state of one actor: the horizon and, with a curriculum, the outcomes of the
/// guided episodes drawn in the present band.
#[derive(Debug, Clone)]
pub struct HandOver {
    horizon: usize,
    curriculum: Option<RollInCurriculum>,
    /// Whether the policy captured, for the last episodes handed over in the band.
    handed_over: VecDeque<bool>,
    /// Whether the controller finished the episode, for the last episodes in the band.
    ended_before: VecDeque<bool>,
}

impl HandOver {
    /// Starts at `horizon` decisions (`ActorConfig::roll_in_steps`).
    pub fn new(horizon: usize, curriculum: Option<RollInCurriculum>) -> Self {
        Self {
            horizon,
            curriculum,
            handed_over: VecDeque::new(),
            ended_before: VecDeque::new(),
        }
    }

    /// The present horizon, in decisions.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The roll-in length h of a new guided episode.
    pub fn draw(&self, rng: &mut impl Rng) -> usize {
        let low = match self.curriculum {
            Some(c) => self.horizon.saturating_sub(c.step),
            None => 0,
        };
        rng.random_range(low..=self.horizon)
    }

    /// Counts a finished guided episode whose roll-in was `h` decisions long; says so when the
    /// horizon moved back. Episodes drawn from an earlier band do not count.
    pub fn record(&mut self, h: usize, end: GuidedEnd) -> Option<Moved> {
        let c = self.curriculum?;
        if self.horizon == 0 || h + c.step < self.horizon || h > self.horizon {
            return None;
        }
        let window = c.window.max(1);
        let push = |queue: &mut VecDeque<bool>, x: bool| {
            queue.push_back(x);
            while queue.len() > window {
                queue.pop_front();
            }
        };
        push(&mut self.ended_before, end == GuidedEnd::ControllerFinished);
        if end != GuidedEnd::ControllerFinished {
            push(&mut self.handed_over, end == GuidedEnd::Captured);
        }
        let reached = |queue: &VecDeque<bool>| {
            queue.len() >= window
                && queue.iter().filter(|&&x| x).count() as f64 >= c.threshold * window as f64
        };
        let by_policy = reached(&self.handed_over);
        if by_policy || reached(&self.ended_before) {
            self.horizon = self.horizon.saturating_sub(c.step);
            self.handed_over.clear();
            self.ended_before.clear();
            return Some(Moved {
                horizon: self.horizon,
                by_policy,
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn without_a_curriculum_h_is_uniform_up_to_the_horizon_and_never_moves() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut hand_over = HandOver::new(40, None);
        let draws: Vec<usize> = (0..2000).map(|_| hand_over.draw(&mut rng)).collect();
        assert!(draws.iter().all(|&h| h <= 40));
        assert!(draws.contains(&0) && draws.contains(&40));
        for _ in 0..100 {
            assert_eq!(hand_over.record(40, GuidedEnd::Captured), None);
        }
        assert_eq!(hand_over.horizon(), 40);
    }

    fn end(captured: bool) -> GuidedEnd {
        if captured {
            GuidedEnd::Captured
        } else {
            GuidedEnd::Failed
        }
    }

    #[test]
    fn the_horizon_moves_back_only_after_a_full_window_at_the_threshold() {
        let curriculum = RollInCurriculum {
            step: 10,
            window: 4,
            threshold: 0.5,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut hand_over = HandOver::new(30, Some(curriculum));
        for _ in 0..500 {
            let h = hand_over.draw(&mut rng);
            assert!((20..=30).contains(&h), "{h}");
        }
        // Three failures and one capture: 1/4 < 0.5, nothing moves.
        for captured in [false, false, false, true] {
            assert_eq!(hand_over.record(25, end(captured)), None);
        }
        // The window slides: the next capture makes it 2 of the last 4.
        assert_eq!(
            hand_over.record(22, end(true)),
            Some(Moved {
                horizon: 20,
                by_policy: true
            })
        );
        assert_eq!(hand_over.horizon(), 20);
        // An episode drawn from the old band (h = 30 > 20) no longer counts.
        for _ in 0..10 {
            assert_eq!(hand_over.record(30, end(true)), None);
        }
        for _ in 0..3 {
            assert_eq!(hand_over.record(15, end(true)), None);
        }
        assert_eq!(hand_over.record(15, end(true)).map(|m| m.horizon), Some(10));
        for _ in 0..4 {
            hand_over.record(5, end(true));
        }
        assert_eq!(hand_over.horizon(), 0);
        assert_eq!(hand_over.draw(&mut rng), 0);
        assert_eq!(hand_over.record(0, end(true)), None);
    }

    #[test]
    fn failures_hold_the_horizon() {
        let mut hand_over = HandOver::new(100, Some(RollInCurriculum::default()));
        for _ in 0..1000 {
            assert_eq!(hand_over.record(90, GuidedEnd::Failed), None);
        }
        assert_eq!(hand_over.horizon(), 100);
    }

    #[test]
    fn the_controller_finishing_before_the_hand_over_is_no_capture_of_the_policy() {
        let curriculum = RollInCurriculum {
            step: 10,
            window: 4,
            threshold: 0.5,
        };
        let mut hand_over = HandOver::new(30, Some(curriculum));
        // One in four ends before its hand-over and the policy fails every other: the
        // policy's own rate stays 0 and the share ended before stays under one half.
        for k in 0..300 {
            let end = if k % 4 == 0 {
                GuidedEnd::ControllerFinished
            } else {
                GuidedEnd::Failed
            };
            assert_eq!(hand_over.record(25, end), None);
        }
        assert_eq!(hand_over.horizon(), 30);
        // Half of the band ending before its hand-over says the band is past where the
        // controller itself finishes: the horizon moves back.
        let mut hand_over = HandOver::new(30, Some(curriculum));
        let ends = [
            GuidedEnd::ControllerFinished,
            GuidedEnd::Failed,
            GuidedEnd::Failed,
            GuidedEnd::ControllerFinished,
        ];
        let moved: Vec<_> = ends.iter().map(|&e| hand_over.record(24, e)).collect();
        let controller = Moved {
            horizon: 20,
            by_policy: false,
        };
        assert_eq!(moved, [None, None, None, Some(controller)]);
    }
}
