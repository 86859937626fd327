//! [`InsertLog`]: the opt-in durable mode (`[durability] mode = "log"`). An insert is
//! acknowledged only once its batch is on disk, and a restarted server replays the log.
//!
//! **What an acknowledgement means.** In the default mode (`memory`) an `InsertAck` means the
//! rows are in the table's memory: a crash loses what came after the last checkpoint (Reverb
//! has the same limit). With the log, it means the batch was written to an append-only
//! segment file and `fdatasync`ed: a crash, even `kill -9` or a power cut on a disk that
//! honours the flush, loses no acknowledged row.
//!
//! **Group commit.** One writer thread takes every batch waiting for it, writes them in one
//! go, syncs once, and then answers all of them. While a sync runs the next group gathers, so
//! many writers share each sync.
//!
//! **Files.** `dir/inserts-<n>.log`, n = 1, 2, …; a server that starts opens a new segment, and
//! a segment past `segment_bytes` is closed and the next opened. A record is a 24-byte header
//! (magic `CRIL`, payload length u32, first row u64 — the table's `total_inserted` before the
//! batch —, CRC-32 of the first row and the payload, u32 zero) and the `TransitionBatch`
//! protobuf. A segment whose rows the ring buffer has all overwritten (its successor starts
//! `capacity` rows or more before the newest row) is deleted, so the log holds about one buffer
//! of rows plus one segment.
//!
//! **Recovery.** After a checkpoint is restored, the records whose rows it lacks (first row at
//! or after its `total_inserted`) are inserted in row order. A record cut short or failing its
//! CRC at the end of the newest segment is a write that was never acknowledged: the segment is
//! truncated there. One anywhere else is corruption and stops the start with
//! [`ReplayError::CheckpointFormat`] naming the file and offset.
//!
//! The rows are stored in the table before they are logged, so a sampler may draw rows that
//! are not yet durable; an insert whose write fails is refused (not acknowledged) but its rows
//! stay in memory.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use capture_proto::replay::v1::TransitionBatch;
use prost::Message;
use tokio::sync::oneshot;
use tracing::{info, warn};

pub use crate::config::{Durability, DurabilityConfig};
use crate::error::ReplayError;
use crate::table::Table;

/// Magic of every record header.
const MAGIC: &[u8; 4] = b"CRIL";
/// Length of a record header.
const HEADER_BYTES: usize = 24;
/// Most bytes written before one sync.
const MAX_GROUP_BYTES: usize = 64 << 20;

/// One batch waiting for the writer.
struct Append {
    first_row: u64,
    rows: u64,
    payload: Vec<u8>,
    done: oneshot::Sender<Result<(), String>>,
}

/// The writer of the insert log; cheap to share behind an `Arc`.
#[derive(Debug)]
pub struct InsertLog {
    appends: mpsc::Sender<Append>,
    dir: PathBuf,
}

/// What recovery found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Recovered {
    /// Records read.
    pub records: u64,
    /// Rows inserted into the table (the others were in the checkpoint already).
    pub rows: u64,
    /// Bytes cut off the end of the newest segment (a write never acknowledged).
    pub truncated_bytes: u64,
}

fn segment_path(dir: &Path, number: u64) -> PathBuf {
    dir.join(format!("inserts-{number:08}.log"))
}

/// The segments in `dir`, oldest first, with their numbers.
fn segments(dir: &Path) -> Result<Vec<(u64, PathBuf)>, ReplayError> {
    let io = |source| ReplayError::CheckpointIo {
        path: dir.to_path_buf(),
        source,
    };
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let number = path
            .file_name()
            .and_then(|name| name.to_str())
            .and_then(|name| name.strip_prefix("inserts-"))
            .and_then(|name| name.strip_suffix(".log"))
            .and_then(|number| number.parse::<u64>().ok());
        if let Some(number) = number {
            found.push((number, path));
        }
    }
    found.sort();
    Ok(found)
}

fn crc(first_row: u64, payload: &[u8]) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&first_row.to_le_bytes());
    hasher.update(payload);
    hasher.finalize()
}

fn header(first_row: u64, payload: &[u8]) -> [u8; HEADER_BYTES] {
    let mut header = [0u8; HEADER_BYTES];
    header[0..4].copy_from_slice(MAGIC);
    header[4..8].copy_from_slice(&(payload.len() as u32).to_le_bytes());
    header[8..16].copy_from_slice(&first_row.to_le_bytes());
    header[16..20].copy_from_slice(&crc(first_row, payload).to_le_bytes());
    header
}

/// One segment as read: its records (first row, batch), the offset of the first byte that is
/// not a whole, valid record, and the file's length.
struct Segment {
    records: Vec<(u64, TransitionBatch)>,
    valid: u64,
    length: u64,
}

/// Reads the records of one segment, up to the first that is cut short or corrupt.
fn read_segment(path: &Path, max_payload: usize) -> Result<Segment, ReplayError> {
    let io = |source| ReplayError::CheckpointIo {
        path: path.to_path_buf(),
        source,
    };
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut file| file.read_to_end(&mut bytes))
        .map_err(io)?;
    let mut records = Vec::new();
    let mut offset = 0usize;
    while bytes.len() - offset >= HEADER_BYTES {
        let head = &bytes[offset..offset + HEADER_BYTES];
        let length = u32::from_le_bytes([head[4], head[5], head[6], head[7]]) as usize;
        let first_row = u64::from_le_bytes(head[8..16].try_into().unwrap_or([0; 8]));
        let expected = u32::from_le_bytes([head[16], head[17], head[18], head[19]]);
        if &head[0..4] != MAGIC
            || length > max_payload
            || bytes.len() - offset - HEADER_BYTES < length
        {
            break;
        }
        let payload = &bytes[offset + HEADER_BYTES..offset + HEADER_BYTES + length];
        if crc(first_row, payload) != expected {
            break;
        }
        let Ok(batch) = TransitionBatch::decode(payload) else {
            break;
        };
        records.push((first_row, batch));
        offset += HEADER_BYTES + length;
    }
    Ok(Segment {
        records,
        valid: offset as u64,
        length: bytes.len() as u64,
    })
}

impl InsertLog {
    /// Replays the log in `config.durability.dir` into `table` (blocking), then starts the
    /// writer on a new segment. `None` in the default `memory` mode.
    pub fn open(table: &Table) -> Result<Option<(Self, Recovered)>, ReplayError> {
        let config = table.config();
        let durability = &config.durability;
        let (Durability::Log, Some(dir)) = (durability.mode, durability.dir.clone()) else {
            return Ok(None);
        };
        std::fs::create_dir_all(&dir).map_err(|source| ReplayError::CheckpointIo {
            path: dir.clone(),
            source,
        })?;
        let found = segments(&dir)?;
        let mut recovered = Recovered::default();
        let mut records = Vec::new();
        // Each existing segment, with the first row it holds, for the writer's deletions.
        let mut closed = Vec::with_capacity(found.len());
        let max_payload = config.max_message_bytes;
        for (index, (number, path)) in found.iter().enumerate() {
            let Segment {
                records: mut read,
                valid,
                length,
            } = read_segment(path, max_payload)?;
            if valid < length {
                if index + 1 < found.len() {
                    return Err(ReplayError::CheckpointFormat {
                        path: path.clone(),
                        reason: format!(
                            "insert log record at byte {valid} is cut short or corrupt, and \
                             newer segments follow it"
                        ),
                    });
                }
                warn!(path = %path.display(), at = valid, cut = length - valid, "truncating an unacknowledged write at the end of the insert log");
                OpenOptions::new()
                    .write(true)
                    .open(path)
                    .and_then(|file| file.set_len(valid).and_then(|()| file.sync_all()))
                    .map_err(|source| ReplayError::CheckpointIo {
                        path: path.clone(),
                        source,
                    })?;
                recovered.truncated_bytes = length - valid;
            }
            let first_row = read.iter().map(|(row, _)| *row).min();
            closed.push((*number, path.clone(), first_row));
            records.append(&mut read);
        }
        records.sort_by_key(|(first_row, _)| *first_row);
        let restored_up_to = table.info().total_inserted;
        for (first_row, batch) in &records {
            recovered.records += 1;
            if *first_row < restored_up_to {
                continue;
            }
            let transitions =
                table
                    .decode(batch)
                    .map_err(|error| ReplayError::CheckpointFormat {
                        path: dir.clone(),
                        reason: format!(
                            "insert log batch at row {first_row} does not fit the table: {error}"
                        ),
                    })?;
            recovered.rows += transitions.count() as u64;
            table.restore_rows(*first_row, &transitions);
        }
        if recovered.records > 0 {
            info!(
                records = recovered.records,
                rows = recovered.rows,
                total_inserted = table.info().total_inserted,
                "replayed the insert log"
            );
        }
        let next = found.last().map_or(1, |(number, _)| number + 1);
        let (appends, receiver) = mpsc::channel();
        let writer = Writer {
            dir: dir.clone(),
            number: next,
            file: open_segment(&dir, next)?,
            written: 0,
            segment_bytes: durability.segment_bytes,
            capacity: config.capacity,
            closed,
            first_row_of_current: None,
            newest_row: records
                .last()
                .map_or(0, |(first_row, batch)| first_row + u64::from(batch.count)),
        };
        std::thread::Builder::new()
            .name("insert-log".into())
            .spawn(move || writer.run(receiver))
            .map_err(|source| ReplayError::Io {
                context: "starting the insert log writer",
                source,
            })?;
        Ok(Some((Self { appends, dir }, recovered)))
    }

    /// The log's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes `batch`, whose rows start at `first_row`, and returns once it is synced.
    pub async fn append(&self, first_row: u64, batch: &TransitionBatch) -> Result<(), ReplayError> {
        let (done, synced) = oneshot::channel();
        let append = Append {
            first_row,
            rows: u64::from(batch.count),
            payload: batch.encode_to_vec(),
            done,
        };
        let failed = |reason: String| ReplayError::CheckpointIo {
            path: self.dir.clone(),
            source: std::io::Error::other(reason),
        };
        self.appends
            .send(append)
            .map_err(|_| failed("the insert log writer stopped".into()))?;
        synced
            .await
            .map_err(|_| failed("the insert log writer stopped".into()))?
            .map_err(failed)
    }
}

fn open_segment(dir: &Path, number: u64) -> Result<BufWriter<File>, ReplayError> {
    let path = segment_path(dir, number);
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|source| ReplayError::CheckpointIo { path, source })?;
    Ok(BufWriter::with_capacity(1 << 20, file))
}

/// The writer thread's state.
struct Writer {
    dir: PathBuf,
    number: u64,
    file: BufWriter<File>,
    written: u64,
    segment_bytes: u64,
    capacity: u64,
    /// Closed segments: number, path, first row.
    closed: Vec<(u64, PathBuf, Option<u64>)>,
    first_row_of_current: Option<u64>,
    newest_row: u64,
}

impl Writer {
    fn run(mut self, appends: mpsc::Receiver<Append>) {
        while let Ok(first) = appends.recv() {
            let mut group = vec![first];
            let mut bytes = group[0].payload.len();
            while bytes < MAX_GROUP_BYTES {
                let Ok(next) = appends.try_recv() else { break };
                bytes += next.payload.len();
                group.push(next);
            }
            let result = self.write_group(&group).map_err(|error| error.to_string());
            if let Err(error) = &result {
                warn!(%error, "insert log write failed; the inserts are not acknowledged");
            }
            for append in group {
                let _ = append.done.send(result.clone());
            }
            if result.is_ok()
                && self.written >= self.segment_bytes
                && let Err(error) = self.roll()
            {
                warn!(%error, "opening the next insert log segment failed");
            }
        }
    }

    fn write_group(&mut self, group: &[Append]) -> std::io::Result<()> {
        for append in group {
            self.file
                .write_all(&header(append.first_row, &append.payload))?;
            self.file.write_all(&append.payload)?;
            self.written += (HEADER_BYTES + append.payload.len()) as u64;
            self.first_row_of_current = Some(
                self.first_row_of_current
                    .map_or(append.first_row, |row| row.min(append.first_row)),
            );
            self.newest_row = self.newest_row.max(append.first_row + append.rows);
        }
        self.file.flush()?;
        self.file.get_ref().sync_data()
    }

    /// Closes the current segment, opens the next, and deletes the segments whose rows the
    /// ring buffer has all overwritten.
    fn roll(&mut self) -> Result<(), ReplayError> {
        let path = segment_path(&self.dir, self.number);
        self.closed
            .push((self.number, path, self.first_row_of_current.take()));
        self.number += 1;
        self.file = open_segment(&self.dir, self.number)?;
        self.written = 0;
        let oldest_kept = self.newest_row.saturating_sub(self.capacity);
        // A segment may go once the next one starts at or before the oldest row kept.
        while self.closed.len() >= 2 {
            let next_start = self.closed[1].2.unwrap_or(u64::MAX);
            if next_start > oldest_kept {
                break;
            }
            let (_, old, _) = self.closed.remove(0);
            if let Err(error) = std::fs::remove_file(&old) {
                warn!(%error, path = %old.display(), "could not delete an overwritten insert log segment");
            }
        }
        if let Ok(directory) = File::open(&self.dir) {
            let _ = directory.sync_all();
        }
        Ok(())
    }
}

/// Bytes of the log's segments in `dir` (for reports and tests).
pub fn log_bytes(dir: &Path) -> Result<u64, ReplayError> {
    let mut total = 0;
    for (_, path) in segments(dir)? {
        total += std::fs::metadata(&path)
            .map_err(|source| ReplayError::CheckpointIo { path, source })?
            .len();
    }
    Ok(total)
}
