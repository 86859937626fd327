//! [`RingBuffer`]: columnar storage of transitions in copy-on-write segments.
//!
//! Slots `0..capacity` are cut into segments of [`SEGMENT_ROWS`] rows; each
//! segment holds one `Vec<f32>` per column and sits behind an `Arc`. A
//! [`BufferSnapshot`] clones the `Arc`s only (microseconds, under the table
//! lock), so a checkpoint can write the snapshot with no lock held. An insert
//! that lands in a segment a snapshot still holds copies that one segment
//! first (`Arc::make_mut`; about 1.1 MB at obs 60 / act 14, a few hundred µs),
//! and only once per segment per checkpoint. Segments are allocated when
//! first written, so an unfilled buffer costs no memory.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::Rng;

use crate::batch::Transitions;

/// Rows per segment.
pub const SEGMENT_ROWS: usize = 2048;

/// Rows `[k * SEGMENT_ROWS, ...)` of every column.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// `rows * obs_dim` observations.
    pub obs: Vec<f32>,
    /// `rows * act_dim` actions.
    pub action: Vec<f32>,
    /// `rows` rewards.
    pub reward: Vec<f32>,
    /// `rows * obs_dim` next observations.
    pub next_obs: Vec<f32>,
    /// `rows` terminated flags.
    pub terminated: Vec<f32>,
    /// `rows` truncated flags.
    pub truncated: Vec<f32>,
    /// `rows * extras_dim` extras; empty when `extras_dim` is 0.
    pub extras: Vec<f32>,
}

impl Segment {
    fn zeroed(rows: usize, obs_dim: usize, act_dim: usize, extras_dim: usize) -> Self {
        Self {
            obs: vec![0.0; rows * obs_dim],
            action: vec![0.0; rows * act_dim],
            reward: vec![0.0; rows],
            next_obs: vec![0.0; rows * obs_dim],
            terminated: vec![0.0; rows],
            truncated: vec![0.0; rows],
            extras: vec![0.0; rows * extras_dim],
        }
    }

    /// The seven columns with their widths, in checkpoint order.
    pub fn columns(
        &self,
        obs_dim: usize,
        act_dim: usize,
        extras_dim: usize,
    ) -> [(&[f32], usize); 7] {
        [
            (&self.obs, obs_dim),
            (&self.action, act_dim),
            (&self.reward, 1),
            (&self.next_obs, obs_dim),
            (&self.terminated, 1),
            (&self.truncated, 1),
            (&self.extras, extras_dim),
        ]
    }

    fn columns_mut(
        &mut self,
        obs_dim: usize,
        act_dim: usize,
        extras_dim: usize,
    ) -> [(&mut Vec<f32>, usize); 7] {
        [
            (&mut self.obs, obs_dim),
            (&mut self.action, act_dim),
            (&mut self.reward, 1),
            (&mut self.next_obs, obs_dim),
            (&mut self.terminated, 1),
            (&mut self.truncated, 1),
            (&mut self.extras, extras_dim),
        ]
    }
}

/// Copies made because a snapshot still held a segment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CopyOnWriteStats {
    /// Segments copied.
    pub copies: u64,
    /// Total time spent copying.
    pub total: Duration,
    /// Longest single copy.
    pub longest: Duration,
}

/// Ring buffer of transitions, oldest overwritten first.
#[derive(Debug, Clone)]
pub struct RingBuffer {
    obs_dim: usize,
    act_dim: usize,
    extras_dim: usize,
    capacity: usize,
    size: usize,
    cursor: usize,
    segments: Vec<Arc<Segment>>,
    copy_on_write: CopyOnWriteStats,
}

/// The state of a [`RingBuffer`] at one instant, sharing its segments.
#[derive(Debug, Clone)]
pub struct BufferSnapshot {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Extras length; 0 when the rows carry none.
    pub extras_dim: usize,
    /// Slots of the ring.
    pub capacity: usize,
    /// Filled slots, `0..size`.
    pub size: usize,
    /// Next slot written.
    pub cursor: usize,
    /// Segments covering at least `0..size`.
    pub segments: Vec<Arc<Segment>>,
}

impl RingBuffer {
    /// An empty buffer with no extras (`extras_dim` 0).
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        Self::with_extras(obs_dim, act_dim, 0, capacity)
    }

    /// An empty buffer whose rows carry `extras_dim` extras.
    pub fn with_extras(obs_dim: usize, act_dim: usize, extras_dim: usize, capacity: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            extras_dim,
            capacity,
            size: 0,
            cursor: 0,
            segments: Vec::new(),
            copy_on_write: CopyOnWriteStats::default(),
        }
    }

    /// A buffer holding a snapshot's contents.
    pub fn from_snapshot(snapshot: BufferSnapshot) -> Self {
        Self {
            obs_dim: snapshot.obs_dim,
            act_dim: snapshot.act_dim,
            extras_dim: snapshot.extras_dim,
            capacity: snapshot.capacity,
            size: snapshot.size,
            cursor: snapshot.cursor,
            segments: snapshot.segments,
            copy_on_write: CopyOnWriteStats::default(),
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.size
    }

    /// True when nothing is held.
    pub fn is_empty(&self) -> bool {
        self.size == 0
    }

    /// Slots of the ring.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Copies made for snapshots so far.
    pub fn copy_on_write_stats(&self) -> CopyOnWriteStats {
        self.copy_on_write
    }

    /// Rows of segment `index`.
    pub fn segment_rows(capacity: usize, index: usize) -> usize {
        SEGMENT_ROWS.min(capacity - index * SEGMENT_ROWS)
    }

    /// Stores a batch whose dimensions (`extras_dim` included) match the buffer's.
    pub fn push(&mut self, batch: &Transitions) {
        let count = batch.count();
        let mut row = 0;
        while row < count {
            let segment_index = self.cursor / SEGMENT_ROWS;
            let offset = self.cursor % SEGMENT_ROWS;
            let rows_here = Self::segment_rows(self.capacity, segment_index);
            let rows = (rows_here - offset).min(count - row);
            let (obs_dim, act_dim, extras_dim) = (self.obs_dim, self.act_dim, self.extras_dim);
            let segment = self.writable_segment(segment_index, rows_here);
            let sources: [(&[f32], usize); 7] = [
                (&batch.obs, batch.obs_dim),
                (&batch.action, batch.act_dim),
                (&batch.reward, 1),
                (&batch.next_obs, batch.obs_dim),
                (&batch.terminated, 1),
                (&batch.truncated, 1),
                (&batch.extras, batch.extras_dim),
            ];
            for ((target, width), (source, _)) in segment
                .columns_mut(obs_dim, act_dim, extras_dim)
                .into_iter()
                .zip(sources)
            {
                target[offset * width..(offset + rows) * width]
                    .copy_from_slice(&source[row * width..(row + rows) * width]);
            }
            row += rows;
            self.cursor = (self.cursor + rows) % self.capacity;
            self.size = (self.size + rows).min(self.capacity);
        }
    }

    fn writable_segment(&mut self, index: usize, rows: usize) -> &mut Segment {
        if index == self.segments.len() {
            self.segments.push(Arc::new(Segment::zeroed(
                rows,
                self.obs_dim,
                self.act_dim,
                self.extras_dim,
            )));
        }
        let segment = &mut self.segments[index];
        if Arc::strong_count(segment) > 1 {
            let started = Instant::now();
            Arc::make_mut(segment);
            let took = started.elapsed();
            self.copy_on_write.copies += 1;
            self.copy_on_write.total += took;
            self.copy_on_write.longest = self.copy_on_write.longest.max(took);
        }
        Arc::make_mut(segment)
    }

    /// Draws `count` slots uniformly with replacement and copies them out.
    /// The buffer must not be empty.
    pub fn sample(&self, rng: &mut impl Rng, count: usize) -> (Transitions, Vec<u64>) {
        let mut batch =
            Transitions::with_extras(self.obs_dim, self.act_dim, self.extras_dim, count);
        let mut indices = Vec::with_capacity(count);
        for _ in 0..count {
            let slot = rng.random_range(0..self.size);
            indices.push(slot as u64);
            self.copy_row(slot, &mut batch);
        }
        (batch, indices)
    }

    fn copy_row(&self, slot: usize, batch: &mut Transitions) {
        let segment = &self.segments[slot / SEGMENT_ROWS];
        let row = slot % SEGMENT_ROWS;
        let (obs_dim, act_dim, extras_dim) = (self.obs_dim, self.act_dim, self.extras_dim);
        batch
            .obs
            .extend_from_slice(&segment.obs[row * obs_dim..(row + 1) * obs_dim]);
        batch
            .action
            .extend_from_slice(&segment.action[row * act_dim..(row + 1) * act_dim]);
        batch.reward.push(segment.reward[row]);
        batch
            .next_obs
            .extend_from_slice(&segment.next_obs[row * obs_dim..(row + 1) * obs_dim]);
        batch.terminated.push(segment.terminated[row]);
        batch.truncated.push(segment.truncated[row]);
        batch
            .extras
            .extend_from_slice(&segment.extras[row * extras_dim..(row + 1) * extras_dim]);
    }

    /// Slots `0..size` copied out in slot order (tests and tools).
    pub fn to_transitions(&self) -> Transitions {
        let mut batch =
            Transitions::with_extras(self.obs_dim, self.act_dim, self.extras_dim, self.size);
        for slot in 0..self.size {
            self.copy_row(slot, &mut batch);
        }
        batch
    }

    /// Shares the current contents; see the module docs for the cost.
    pub fn snapshot(&self) -> BufferSnapshot {
        BufferSnapshot {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            extras_dim: self.extras_dim,
            capacity: self.capacity,
            size: self.size,
            cursor: self.cursor,
            segments: self.segments.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::Transition;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    fn batch(start: usize, count: usize) -> Transitions {
        let mut batch = Transitions::with_capacity(2, 1, count);
        for index in start..start + count {
            let value = index as f32;
            let pushed = batch.push(Transition {
                obs: &[value, -value],
                action: &[value * 0.5],
                reward: value,
                next_obs: &[value + 1.0, 0.0],
                terminated: index % 3 == 0,
                truncated: index % 5 == 0,
                extras: &[],
            });
            assert!(pushed.is_ok());
        }
        batch
    }

    /// Like [`batch`], with two extras per row: `[value, 10 * value]`.
    fn batch_with_extras(start: usize, count: usize) -> Transitions {
        let mut batch = Transitions::with_extras(2, 1, 2, count);
        for index in start..start + count {
            let value = index as f32;
            let pushed = batch.push(Transition {
                obs: &[value, -value],
                action: &[value * 0.5],
                reward: value,
                next_obs: &[value + 1.0, 0.0],
                terminated: false,
                truncated: false,
                extras: &[value, 10.0 * value],
            });
            assert!(pushed.is_ok());
        }
        batch
    }

    #[test]
    fn wraps_and_keeps_the_newest() {
        let capacity = SEGMENT_ROWS + 10;
        let mut buffer = RingBuffer::new(2, 1, capacity);
        buffer.push(&batch(0, capacity - 5));
        buffer.push(&batch(capacity - 5, 20));
        assert_eq!(buffer.len(), capacity);
        let contents = buffer.to_transitions();
        // Slots 0..15 were overwritten by transitions capacity..capacity+15.
        assert_eq!(contents.reward[0], capacity as f32);
        assert_eq!(contents.reward[14], (capacity + 14) as f32);
        assert_eq!(contents.reward[15], 15.0);
    }

    #[test]
    fn snapshot_is_unchanged_by_later_writes() {
        let mut buffer = RingBuffer::new(2, 1, 8);
        buffer.push(&batch(0, 8));
        let snapshot = buffer.snapshot();
        buffer.push(&batch(100, 3));
        let frozen = RingBuffer::from_snapshot(snapshot).to_transitions();
        assert_eq!(frozen, batch(0, 8));
        assert_eq!(buffer.copy_on_write_stats().copies, 1);
    }

    #[test]
    fn samples_come_from_filled_slots() {
        let mut buffer = RingBuffer::new(2, 1, 100);
        buffer.push(&batch(0, 10));
        let mut rng = StdRng::seed_from_u64(7);
        let (sampled, indices) = buffer.sample(&mut rng, 64);
        assert_eq!(sampled.count(), 64);
        for (row, &slot) in indices.iter().enumerate() {
            assert!(slot < 10);
            assert_eq!(sampled.reward[row], slot as f32);
            assert_eq!(sampled.obs[row * 2 + 1], -(slot as f32));
        }
    }

    #[test]
    fn extras_wrap_and_are_sampled_with_their_rows() {
        let capacity = SEGMENT_ROWS + 10;
        let mut buffer = RingBuffer::with_extras(2, 1, 2, capacity);
        buffer.push(&batch_with_extras(0, capacity - 5));
        buffer.push(&batch_with_extras(capacity - 5, 20));
        let contents = buffer.to_transitions();
        assert_eq!(contents.extras_dim, 2);
        assert_eq!(contents.extras.len(), capacity * 2);
        assert_eq!(
            &contents.extras[0..2],
            &[capacity as f32, 10.0 * capacity as f32]
        );
        assert_eq!(&contents.extras[30..32], &[15.0, 150.0]);
        let mut rng = StdRng::seed_from_u64(3);
        let (sampled, indices) = buffer.sample(&mut rng, 256);
        assert_eq!(sampled.extras.len(), 256 * 2);
        for row in 0..indices.len() {
            assert_eq!(sampled.extras[row * 2], sampled.obs[row * 2]);
            assert_eq!(sampled.extras[row * 2 + 1], 10.0 * sampled.obs[row * 2]);
        }
    }
}
