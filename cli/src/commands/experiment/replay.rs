//! A replay ring buffer of flat f32 columns, sampled uniformly with replacement.

use capture_agent::{Batch, Dims};
use rand::Rng;

/// The most recent `capacity` transitions.
#[derive(Debug)]
pub struct Replay {
    dims: Dims,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
}

impl Replay {
    /// An empty buffer; the columns are allocated in full up front.
    pub fn new(dims: Dims, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            dims,
            capacity,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * dims.obs_dim],
            action: vec![0.0; capacity * dims.act_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * dims.obs_dim],
            terminated: vec![0.0; capacity],
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Stores (s, a, r, s', terminated), overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, next: &[f32], done: bool) {
        let (o, a, k) = (self.dims.obs_dim, self.dims.act_dim, self.next);
        self.obs[k * o..(k + 1) * o].copy_from_slice(obs);
        self.action[k * a..(k + 1) * a].copy_from_slice(action);
        self.reward[k] = reward;
        self.next_obs[k * o..(k + 1) * o].copy_from_slice(next);
        self.terminated[k] = if done { 1.0 } else { 0.0 };
        self.next = (k + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Fills `batch` with `rows` uniformly drawn transitions (the buffer must not be empty).
    pub fn sample_into(&self, rng: &mut impl Rng, rows: usize, batch: &mut Batch) {
        let (o, a) = (self.dims.obs_dim, self.dims.act_dim);
        for column in [
            &mut batch.obs,
            &mut batch.action,
            &mut batch.reward,
            &mut batch.next_obs,
            &mut batch.terminated,
        ] {
            column.clear();
        }
        for _ in 0..rows {
            let k = rng.random_range(0..self.len);
            batch.obs.extend_from_slice(&self.obs[k * o..(k + 1) * o]);
            batch
                .action
                .extend_from_slice(&self.action[k * a..(k + 1) * a]);
            batch.reward.push(self.reward[k]);
            batch
                .next_obs
                .extend_from_slice(&self.next_obs[k * o..(k + 1) * o]);
            batch.terminated.push(self.terminated[k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const DIMS: Dims = Dims {
        obs_dim: 2,
        act_dim: 1,
    };

    #[test]
    fn the_ring_keeps_the_newest_rows_and_samples_whole_transitions() {
        let mut replay = Replay::new(DIMS, 3);
        for k in 0..5 {
            let x = k as f32;
            replay.push(&[x, x], &[x], x, &[x + 0.5, x + 0.5], k == 4);
        }
        assert_eq!(replay.len(), 3);
        let mut batch = Batch::default();
        replay.sample_into(&mut ChaCha8Rng::seed_from_u64(1), 64, &mut batch);
        batch.validate(DIMS).expect("a valid batch");
        for row in 0..64 {
            let r = batch.reward[row];
            assert!((2.0..=4.0).contains(&r), "only the newest three: {r}");
            assert_eq!(batch.obs[2 * row], r);
            assert_eq!(batch.action[row], r);
            assert_eq!(batch.next_obs[2 * row + 1], r + 0.5);
            assert_eq!(batch.terminated[row], if r == 4.0 { 1.0 } else { 0.0 });
        }
    }
}
