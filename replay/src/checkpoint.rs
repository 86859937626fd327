//! Checkpoint files of the replay buffer.
//!
//! Format version 3, every integer and float little-endian. Older versions still restore:
//! version 2 is the same without bytes 136..140 and restores with `extras_dim` 0; version 1
//! is the same without bytes 80..140, restores with `extras_dim` 0, and its sampling stream
//! restarts from the configured seed.
//!
//! | offset | size | field |
//! |-------:|-----:|-------|
//! | 0  | 8 | magic `b"CAPRPLY\0"` |
//! | 8  | 4 | format version (`3`) |
//! | 12 | 4 | transition spec version |
//! | 16 | 4 | `obs_dim` |
//! | 20 | 4 | `act_dim` |
//! | 24 | 8 | capacity |
//! | 32 | 8 | size (filled slots `0..size`) |
//! | 40 | 8 | write cursor (next slot written) |
//! | 48 | 8 | total inserted |
//! | 56 | 8 | total sampled |
//! | 64 | 8 | rate limiter inserted count |
//! | 72 | 8 | rate limiter sampled count |
//! | 80 | 32 | sampling RNG (ChaCha12) seed |
//! | 112 | 8 | sampling RNG stream |
//! | 120 | 16 | sampling RNG word position (u128): the next index drawn |
//! | 136 | 4 | `extras_dim` (0: no extras) |
//! | 140 | … | columns, each `size` rows in slot order, f32: `obs` (`obs_dim` per row), `action` (`act_dim`), `reward` (1), `next_obs` (`obs_dim`), `terminated` (1), `truncated` (1), `extras` (`extras_dim`) |
//! | end − 4 | 4 | CRC-32 (IEEE) of every byte before it |
//!
//! Writing goes to `replay.ckpt.tmp`, which is fsynced and renamed over
//! `replay.ckpt`; the directory is fsynced after the rename, so a crash leaves
//! either the old or the new checkpoint. The writer reads a
//! [`BufferSnapshot`] and holds no lock (see [`crate::buffer`]).

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use capture_proto::TRANSITION_SPEC_VERSION;

use crate::buffer::{BufferSnapshot, RingBuffer, SEGMENT_ROWS, Segment};
use crate::error::ReplayError;

/// First bytes of every checkpoint.
pub const MAGIC: &[u8; 8] = b"CAPRPLY\0";
/// Version of the layout above.
pub const FORMAT_VERSION: u32 = 3;
/// Bytes before the columns.
pub const HEADER_BYTES: u64 = 140;
/// Offset of `extras_dim` in the header (format version 3).
const EXTRAS_DIM_OFFSET: usize = 136;
/// Bytes before the columns in format version 2 (no `extras_dim`).
const HEADER_BYTES_V2: u64 = 136;
/// Bytes before the columns in format version 1 (no RNG state, no `extras_dim`).
const HEADER_BYTES_V1: u64 = 80;
/// Columns of a segment, in file order.
const COLUMNS: usize = 7;
/// File name inside the checkpoint directory.
pub const FILE_NAME: &str = "replay.ckpt";

/// Everything a checkpoint holds.
#[derive(Debug, Clone)]
pub struct CheckpointData {
    /// The buffer contents.
    pub buffer: BufferSnapshot,
    /// Transitions inserted since creation.
    pub total_inserted: u64,
    /// Transitions sampled since creation.
    pub total_sampled: u64,
    /// Inserted count of the rate limiter.
    pub limiter_inserted: u64,
    /// Sampled count of the rate limiter.
    pub limiter_sampled: u64,
    /// The sampling RNG exactly where it stood, so that a restored server draws the indices
    /// the stopped one would have drawn next; `None` from a version-1 file.
    pub rng: Option<RngState>,
}

/// The ChaCha12 sampling stream: seed, stream and the position of its next word.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RngState {
    /// Seed of the generator.
    pub seed: [u8; 32],
    /// Stream number.
    pub stream: u64,
    /// Position of the next 32-bit word.
    pub word_pos: u128,
}

impl RngState {
    /// The state of `rng`.
    pub fn of(rng: &rand_chacha::ChaCha12Rng) -> Self {
        Self {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos(),
        }
    }

    /// A generator in this state.
    pub fn restore(&self) -> rand_chacha::ChaCha12Rng {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha12Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(self.word_pos);
        rng
    }
}

/// Path of the checkpoint in `dir`.
pub fn path_in(dir: &Path) -> PathBuf {
    dir.join(FILE_NAME)
}

/// Expected file length for the given shape (format version 3).
pub fn file_bytes(obs_dim: usize, act_dim: usize, extras_dim: usize, size: usize) -> u64 {
    file_bytes_with_header(HEADER_BYTES, obs_dim, act_dim, extras_dim, size)
}

fn file_bytes_with_header(
    header: u64,
    obs_dim: usize,
    act_dim: usize,
    extras_dim: usize,
    size: usize,
) -> u64 {
    let row_values = 2 * obs_dim as u64 + act_dim as u64 + extras_dim as u64 + 3;
    header + (size as u64) * row_values * 4 + 4
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::CheckpointIo {
        path: path.to_path_buf(),
        source,
    }
}

struct Crc32Writer<W> {
    inner: W,
    hasher: crc32fast::Hasher,
}

impl<W: Write> Write for Crc32Writer<W> {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        let written = self.inner.write(bytes)?;
        self.hasher.update(&bytes[..written]);
        Ok(written)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Writes `data` atomically to `dir/replay.ckpt`; returns the file length.
/// Blocking: call it from a blocking thread.
pub fn write(dir: &Path, data: &CheckpointData) -> Result<u64, ReplayError> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let final_path = path_in(dir);
    let temp_path = dir.join(format!("{FILE_NAME}.tmp"));
    let file = File::create(&temp_path).map_err(io_error(&temp_path))?;
    let mut writer = Crc32Writer {
        inner: BufWriter::with_capacity(1 << 20, file),
        hasher: crc32fast::Hasher::new(),
    };
    write_body(&mut writer, data).map_err(io_error(&temp_path))?;
    let checksum = writer.hasher.clone().finalize();
    let mut buffered = writer.inner;
    buffered
        .write_all(&checksum.to_le_bytes())
        .map_err(io_error(&temp_path))?;
    let file = buffered
        .into_inner()
        .map_err(|error| io_error(&temp_path)(error.into_error()))?;
    file.sync_all().map_err(io_error(&temp_path))?;
    drop(file);
    std::fs::rename(&temp_path, &final_path).map_err(io_error(&final_path))?;
    File::open(dir)
        .and_then(|directory| directory.sync_all())
        .map_err(io_error(dir))?;
    let snapshot = &data.buffer;
    Ok(file_bytes(
        snapshot.obs_dim,
        snapshot.act_dim,
        snapshot.extras_dim,
        snapshot.size,
    ))
}

fn write_body(writer: &mut impl Write, data: &CheckpointData) -> std::io::Result<()> {
    let snapshot = &data.buffer;
    writer.write_all(MAGIC)?;
    for value in [
        FORMAT_VERSION,
        TRANSITION_SPEC_VERSION,
        snapshot.obs_dim as u32,
        snapshot.act_dim as u32,
    ] {
        writer.write_all(&value.to_le_bytes())?;
    }
    for value in [
        snapshot.capacity as u64,
        snapshot.size as u64,
        snapshot.cursor as u64,
        data.total_inserted,
        data.total_sampled,
        data.limiter_inserted,
        data.limiter_sampled,
    ] {
        writer.write_all(&value.to_le_bytes())?;
    }
    // A table always has its generator; `None` only comes from reading a version-1 file.
    let rng = data.rng.unwrap_or(RngState {
        seed: [0; 32],
        stream: 0,
        word_pos: 0,
    });
    writer.write_all(&rng.seed)?;
    writer.write_all(&rng.stream.to_le_bytes())?;
    writer.write_all(&rng.word_pos.to_le_bytes())?;
    writer.write_all(&(snapshot.extras_dim as u32).to_le_bytes())?;
    let mut scratch = Vec::with_capacity(1 << 20);
    for column in 0..COLUMNS {
        for (index, segment) in snapshot.segments.iter().enumerate() {
            let first_slot = index * SEGMENT_ROWS;
            if first_slot >= snapshot.size {
                break;
            }
            let rows = (snapshot.size - first_slot).min(SEGMENT_ROWS);
            let (values, width) =
                segment.columns(snapshot.obs_dim, snapshot.act_dim, snapshot.extras_dim)[column];
            scratch.clear();
            capture_proto::columns::pack_f32_into(&values[..rows * width], &mut scratch);
            writer.write_all(&scratch)?;
        }
    }
    Ok(())
}

struct Crc32Reader<R> {
    inner: R,
    hasher: crc32fast::Hasher,
}

impl<R: Read> Read for Crc32Reader<R> {
    fn read(&mut self, bytes: &mut [u8]) -> std::io::Result<usize> {
        let read = self.inner.read(bytes)?;
        self.hasher.update(&bytes[..read]);
        Ok(read)
    }
}

/// Shape a checkpoint must have to be restored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExpectedShape {
    /// Configured `obs_dim`.
    pub obs_dim: usize,
    /// Configured `act_dim`.
    pub act_dim: usize,
    /// Configured `extras_dim`; version 1 and 2 files hold 0.
    pub extras_dim: usize,
    /// Configured capacity.
    pub capacity: usize,
}

/// Reads and verifies `path`. Blocking.
pub fn read(path: &Path, expected: ExpectedShape) -> Result<CheckpointData, ReplayError> {
    let format_error = |reason: String| ReplayError::CheckpointFormat {
        path: path.to_path_buf(),
        reason,
    };
    let file = File::open(path).map_err(io_error(path))?;
    let file_len = file.metadata().map_err(io_error(path))?.len();
    if file_len < HEADER_BYTES_V1 + 4 {
        return Err(format_error(format!(
            "{file_len} bytes is shorter than a header"
        )));
    }
    let mut reader = Crc32Reader {
        inner: BufReader::with_capacity(1 << 20, file),
        hasher: crc32fast::Hasher::new(),
    };
    let mut header = [0u8; HEADER_BYTES as usize];
    let prefix = HEADER_BYTES_V1 as usize;
    reader
        .read_exact(&mut header[..prefix])
        .map_err(io_error(path))?;
    if &header[0..8] != MAGIC {
        return Err(format_error("bad magic".into()));
    }
    let format_version = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
    let header_bytes = match format_version {
        1 => HEADER_BYTES_V1,
        2 => HEADER_BYTES_V2,
        FORMAT_VERSION => HEADER_BYTES,
        other => {
            return Err(format_error(format!(
                "format version {other}, expected 1 to {FORMAT_VERSION}"
            )));
        }
    };
    if file_len < header_bytes + 4 {
        return Err(format_error(format!(
            "{file_len} bytes is shorter than a version-{format_version} header"
        )));
    }
    reader
        .read_exact(&mut header[prefix..header_bytes as usize])
        .map_err(io_error(path))?;
    let word = |offset: usize| {
        u32::from_le_bytes([
            header[offset],
            header[offset + 1],
            header[offset + 2],
            header[offset + 3],
        ])
    };
    let long = |offset: usize| {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(&header[offset..offset + 8]);
        u64::from_le_bytes(bytes)
    };
    let (spec_version, obs_dim, act_dim) = (word(12), word(16), word(20));
    let extras_dim = if format_version >= 3 {
        word(EXTRAS_DIM_OFFSET)
    } else {
        0
    };
    if spec_version != TRANSITION_SPEC_VERSION {
        return Err(format_error(format!(
            "spec version {spec_version}, expected {TRANSITION_SPEC_VERSION}"
        )));
    }
    if obs_dim as usize != expected.obs_dim
        || act_dim as usize != expected.act_dim
        || extras_dim as usize != expected.extras_dim
    {
        return Err(format_error(format!(
            "dims obs {obs_dim} act {act_dim} extras {extras_dim}, configured obs {} act {} extras {}",
            expected.obs_dim, expected.act_dim, expected.extras_dim
        )));
    }
    let (capacity, size, cursor) = (long(24), long(32), long(40));
    if capacity != expected.capacity as u64 {
        return Err(format_error(format!(
            "capacity {capacity}, configured {}",
            expected.capacity
        )));
    }
    let consistent = size <= capacity && cursor < capacity && (size == capacity || cursor == size);
    if !consistent {
        return Err(format_error(format!(
            "size {size} and cursor {cursor} do not fit capacity {capacity}"
        )));
    }
    let (obs_dim, act_dim, extras_dim, size) = (
        obs_dim as usize,
        act_dim as usize,
        extras_dim as usize,
        size as usize,
    );
    let expected_len = file_bytes_with_header(header_bytes, obs_dim, act_dim, extras_dim, size);
    if file_len != expected_len {
        return Err(format_error(format!(
            "{file_len} bytes, expected {expected_len}"
        )));
    }
    let rng = if format_version == 1 {
        None
    } else {
        let mut seed = [0u8; 32];
        seed.copy_from_slice(&header[80..112]);
        let mut word_pos = [0u8; 16];
        word_pos.copy_from_slice(&header[120..136]);
        Some(RngState {
            seed,
            stream: long(112),
            word_pos: u128::from_le_bytes(word_pos),
        })
    };
    let segment_count = size.div_ceil(SEGMENT_ROWS);
    let mut segments: Vec<Segment> = (0..segment_count)
        .map(|index| {
            let rows = RingBuffer::segment_rows(expected.capacity, index);
            Segment {
                obs: Vec::with_capacity(rows * obs_dim),
                action: Vec::with_capacity(rows * act_dim),
                reward: Vec::with_capacity(rows),
                next_obs: Vec::with_capacity(rows * obs_dim),
                terminated: Vec::with_capacity(rows),
                truncated: Vec::with_capacity(rows),
                extras: Vec::with_capacity(rows * extras_dim),
            }
        })
        .collect();
    let mut scratch = Vec::new();
    for column in 0..COLUMNS {
        for (index, segment) in segments.iter_mut().enumerate() {
            let rows = (size - index * SEGMENT_ROWS).min(SEGMENT_ROWS);
            let rows_here = RingBuffer::segment_rows(expected.capacity, index);
            let (values, width) = match column {
                0 => (&mut segment.obs, obs_dim),
                1 => (&mut segment.action, act_dim),
                2 => (&mut segment.reward, 1),
                3 => (&mut segment.next_obs, obs_dim),
                4 => (&mut segment.terminated, 1),
                5 => (&mut segment.truncated, 1),
                _ => (&mut segment.extras, extras_dim),
            };
            scratch.resize(rows * width * 4, 0);
            reader.read_exact(&mut scratch).map_err(io_error(path))?;
            capture_proto::columns::unpack_f32_into(&scratch, values)
                .map_err(|error| format_error(error.to_string()))?;
            values.resize(rows_here * width, 0.0);
        }
    }
    let computed = reader.hasher.clone().finalize();
    let mut stored = [0u8; 4];
    reader
        .inner
        .read_exact(&mut stored)
        .map_err(io_error(path))?;
    if u32::from_le_bytes(stored) != computed {
        return Err(format_error("checksum mismatch".into()));
    }
    Ok(CheckpointData {
        buffer: BufferSnapshot {
            obs_dim,
            act_dim,
            extras_dim,
            capacity: expected.capacity,
            size,
            cursor: cursor as usize,
            segments: segments.into_iter().map(Arc::new).collect(),
        },
        total_inserted: long(48),
        total_sampled: long(56),
        limiter_inserted: long(64),
        limiter_sampled: long(72),
        rng,
    })
}
