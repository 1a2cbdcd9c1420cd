//! Replay snapshots: the whole state of a replay server in one file, `snapshot.bin` in its
//! data directory, written beside the last one (`snapshot.bin.tmp`) on a thread of its own
//! and renamed over it once complete and synced, so a kill at any moment leaves a loadable
//! snapshot.
//!
//! ```text
//! offset 0   8 bytes  magic "RCREPLAY"
//! offset 8   u32 LE   format version (FORMAT_VERSION)
//! offset 12  u64 LE   header length H
//! offset 20  H bytes  the header, bincode 2 (little endian, fixed-width integers):
//!                     the run's identity, the journal generation that continues the
//!                     snapshot, the server's state and the store's head
//! then, per piece     u64 LE first slot, u64 LE slots n, n slots of store image
//! then               u64 LE u64::MAX, u64 LE number of pieces
//! last 8 bytes        u32 LE CRC-32 of every byte before it, then "DONE"
//! ```
//!
//! A piece's bytes are described in `recall_replay`'s store image.

use std::fmt;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Sender, channel};
use std::thread::JoinHandle;

use anyhow::Context;
use recall_replay::{EpisodeStore, Piece, Restoring, StoreHead};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::ServerState;

pub const FILE_NAME: &str = "snapshot.bin";
const MAGIC: &[u8; 8] = b"RCREPLAY";
pub const FORMAT_VERSION: u32 = 1;
const TRAILER: &[u8; 4] = b"DONE";
const END_OF_PIECES: u64 = u64::MAX;

/// What a snapshot belongs to: a server refuses one of another run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    pub run: String,
    pub task: String,
    pub seed: u64,
    pub capacity: u64,
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "run `{}` (task {}, seed {}, capacity {})", self.run, self.task, self.seed, self.capacity)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub identity: Identity,
    /// The journal generation whose entries come after this snapshot.
    pub journal: u64,
    pub state: ServerState,
    pub store: StoreHead,
}

/// Why a snapshot file was refused.
#[derive(Debug, Error)]
pub enum SnapshotError {
    #[error("{path}: not a Recall replay snapshot (it does not start with \"RCREPLAY\")")]
    Foreign { path: PathBuf },
    #[error("{path}: snapshot format version {found}; this build reads version {FORMAT_VERSION}")]
    Version { path: PathBuf, found: u32 },
    #[error("{path}: truncated: {len} bytes and no end marker (the file was cut short)")]
    Truncated { path: PathBuf, len: usize },
    #[error("{path}: checksum mismatch: the file is corrupted")]
    Corrupted { path: PathBuf },
    #[error("{path}: a snapshot of {found}, not of this server's {expected}")]
    OtherRun { path: PathBuf, found: Box<Identity>, expected: Box<Identity> },
    #[error("{path}: unreadable: {reason}")]
    Unreadable { path: PathBuf, reason: String },
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding()
}

enum ToWriter {
    Piece(Piece),
    Finish,
}

/// A snapshot being written: pieces go to its thread as they are copied.
pub struct SnapshotWriter {
    pieces: Sender<ToWriter>,
    thread: JoinHandle<anyhow::Result<u64>>,
}

impl SnapshotWriter {
    /// Starts writing `header` to `dir`'s temporary snapshot file.
    pub fn start(dir: &Path, header: &Header) -> anyhow::Result<Self> {
        let header = bincode::serde::encode_to_vec(header, bincode_config()).context("encoding a snapshot header")?;
        let (final_path, temporary) = (dir.join(FILE_NAME), dir.join(format!("{FILE_NAME}.tmp")));
        let file = File::create(&temporary).with_context(|| format!("creating {}", temporary.display()))?;
        let (pieces, inbox) = channel();
        let dir = dir.to_path_buf();
        let thread = std::thread::Builder::new().name("snapshot".into()).spawn(move || {
            let written = write_file(file, &header, inbox.iter());
            match written {
                Ok(Some(bytes)) => {
                    std::fs::rename(&temporary, &final_path)
                        .with_context(|| format!("renaming {} to {}", temporary.display(), final_path.display()))?;
                    File::open(&dir)
                        .and_then(|d| d.sync_all())
                        .with_context(|| format!("syncing {}", dir.display()))?;
                    Ok(bytes)
                }
                Ok(None) => {
                    let _ = std::fs::remove_file(&temporary);
                    anyhow::bail!("the snapshot was abandoned before its last piece")
                }
                Err(error) => {
                    let _ = std::fs::remove_file(&temporary);
                    Err(error.context(format!("writing {}", temporary.display())))
                }
            }
        })?;
        Ok(Self { pieces, thread })
    }

    pub fn send(&self, piece: Piece) {
        // A writer that failed has ended its thread; `finish` reports why.
        let _ = self.pieces.send(ToWriter::Piece(piece));
    }

    /// Every piece is sent: the thread completes the file. Join it for the file's size.
    pub fn finish(self) -> JoinHandle<anyhow::Result<u64>> {
        let _ = self.pieces.send(ToWriter::Finish);
        self.thread
    }
}

/// Writes the whole file; `None` if the pieces stopped without `Finish`.
fn write_file(file: File, header: &[u8], inbox: impl Iterator<Item = ToWriter>) -> anyhow::Result<Option<u64>> {
    let mut out =
        Checksummed { file: BufWriter::with_capacity(4 << 20, file), crc: crc32fast::Hasher::new(), bytes: 0 };
    out.write(MAGIC)?;
    out.write(&FORMAT_VERSION.to_le_bytes())?;
    out.write(&(header.len() as u64).to_le_bytes())?;
    out.write(header)?;
    let mut pieces = 0u64;
    for message in inbox {
        match message {
            ToWriter::Piece(piece) => {
                out.write(&(piece.first_slot as u64).to_le_bytes())?;
                out.write(&(piece.slots as u64).to_le_bytes())?;
                out.write(&piece.bytes)?;
                pieces += 1;
            }
            ToWriter::Finish => {
                out.write(&END_OF_PIECES.to_le_bytes())?;
                out.write(&pieces.to_le_bytes())?;
                let crc = out.crc.clone().finalize();
                out.file.write_all(&crc.to_le_bytes())?;
                out.file.write_all(TRAILER)?;
                let file = out.file.into_inner().map_err(|e| e.into_error())?;
                file.sync_all()?;
                return Ok(Some(out.bytes + 8));
            }
        }
    }
    Ok(None)
}

struct Checksummed {
    file: BufWriter<File>,
    crc: crc32fast::Hasher,
    bytes: u64,
}

impl Checksummed {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.crc.update(bytes);
        self.bytes += bytes.len() as u64;
        self.file.write_all(bytes)
    }
}

/// Reads the snapshot at `path`, checks it is whole and of `expected`'s run, and rebuilds
/// its store. The file is read twice: once for its checksum, then straight into the store's
/// arrays, so nothing of a corrupted file is trusted and no copy of it is held in memory.
pub fn load(path: &Path, expected: &Identity) -> Result<(Header, EpisodeStore), SnapshotError> {
    let unreadable = |reason: String| SnapshotError::Unreadable { path: path.to_path_buf(), reason };
    let io = |e: std::io::Error| unreadable(e.to_string());
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut start = [0u8; 12];
    let got = read_up_to(&mut file, &mut start).map_err(io)?;
    let truncated = || SnapshotError::Truncated { path: path.to_path_buf(), len: len as usize };
    // Fewer than 8 bytes that begin the magic are a cut-short snapshot, below.
    if start[..got.min(8)] != MAGIC[..got.min(8)] {
        return Err(SnapshotError::Foreign { path: path.to_path_buf() });
    }
    if got < 12 {
        return Err(truncated());
    }
    let found = u32::from_le_bytes(start[8..12].try_into().expect("4 bytes"));
    if found != FORMAT_VERSION {
        return Err(SnapshotError::Version { path: path.to_path_buf(), found });
    }
    if len < 20 + 8 {
        return Err(truncated());
    }
    let mut trailer = [0u8; 8];
    file.seek(SeekFrom::End(-8)).map_err(io)?;
    file.read_exact(&mut trailer).map_err(io)?;
    if trailer[4..] != TRAILER[..] {
        return Err(truncated());
    }
    let body_len = len - 8;
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    let mut crc = crc32fast::Hasher::new();
    let mut buffer = vec![0u8; 1 << 20];
    let mut left = body_len;
    while left > 0 {
        let n = (left as usize).min(buffer.len());
        file.read_exact(&mut buffer[..n]).map_err(io)?;
        crc.update(&buffer[..n]);
        left -= n as u64;
    }
    if crc.finalize() != u32::from_le_bytes(trailer[..4].try_into().expect("4 bytes")) {
        return Err(SnapshotError::Corrupted { path: path.to_path_buf() });
    }
    file.seek(SeekFrom::Start(12)).map_err(io)?;
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let header_len = read_u64(&mut reader).map_err(io)?;
    if header_len > body_len {
        return Err(unreadable(format!("a header of {header_len} bytes in a file of {len}")));
    }
    let mut header_bytes = vec![0u8; header_len as usize];
    reader.read_exact(&mut header_bytes).map_err(io)?;
    let (header, _): (Header, usize) = bincode::serde::decode_from_slice(&header_bytes, bincode_config())
        .map_err(|e| unreadable(format!("header: {e}")))?;
    if header.identity != *expected {
        return Err(SnapshotError::OtherRun {
            path: path.to_path_buf(),
            found: Box::new(header.identity),
            expected: Box::new(expected.clone()),
        });
    }
    let mut restoring = Restoring::new(header.store.clone()).map_err(|e| unreadable(e.to_string()))?;
    let mut pieces = 0u64;
    loop {
        let first_slot = read_u64(&mut reader).map_err(io)?;
        let slots = read_u64(&mut reader).map_err(io)?;
        if first_slot == END_OF_PIECES {
            if slots != pieces {
                return Err(unreadable(format!("{pieces} pieces, the end marker counts {slots}")));
            }
            break;
        }
        let (first_slot, slots) = (usize::try_from(first_slot), usize::try_from(slots));
        let (Ok(first_slot), Ok(slots)) = (first_slot, slots) else {
            return Err(unreadable("a piece beyond this machine's memory".into()));
        };
        restoring.read_piece(first_slot, slots, &mut reader).map_err(|e| unreadable(e.to_string()))?;
        pieces += 1;
    }
    let at = reader.stream_position().map_err(io)?;
    if at != body_len {
        return Err(unreadable(format!("{} bytes after the end marker", body_len.saturating_sub(at))));
    }
    let store = restoring.finish().map_err(|e| unreadable(e.to_string()))?;
    Ok((header, store))
}

/// Reads into `buffer` until it is full or the file ends; returns how much it read.
fn read_up_to(file: &mut File, buffer: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buffer.len() {
        match file.read(&mut buffer[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got)
}

fn read_u64(reader: &mut impl Read) -> std::io::Result<u64> {
    let mut bytes = [0u8; 8];
    reader.read_exact(&mut bytes)?;
    Ok(u64::from_le_bytes(bytes))
}
