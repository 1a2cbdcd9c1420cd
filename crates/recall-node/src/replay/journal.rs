//! The replay server's journal: every change to the store since the last snapshot, written
//! before the change is acknowledged, so a server killed at any moment reloads its snapshot,
//! replays the journal and holds every transition it acknowledged.
//!
//! Files are `journal-<generation>.bin` in the data directory; a snapshot names the
//! generation that continues it. An entry is framed as
//!
//! ```text
//! u32 LE  length of tag + payload
//! u32 LE  CRC-32 of tag + payload
//! u8      tag: 1 a transition chunk as received (the protocol envelope), 2 a cut
//! ...     payload (a cut: the actor id in UTF-8)
//! ```
//!
//! A kill can tear the last entry; reading stops there and says so.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use tracing::warn;

const CHUNK: u8 = 1;
const CUT: u8 = 2;
const FRAME_BYTES: usize = 8;

/// One change to the store.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// A transition chunk, as the envelope bytes it arrived in.
    Chunk(Vec<u8>),
    /// The open episodes of `actor` were cut: the actor is gone.
    Cut { actor: String },
}

/// The journal file being written.
pub struct Journal {
    dir: PathBuf,
    generation: u64,
    file: BufWriter<File>,
}

pub fn path(dir: &Path, generation: u64) -> PathBuf {
    dir.join(format!("journal-{generation:08}.bin"))
}

/// The generations of the journal files in `dir`, oldest first.
pub fn generations(dir: &Path) -> anyhow::Result<Vec<u64>> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let name = entry?.file_name();
        let generation =
            name.to_str().and_then(|n| n.strip_prefix("journal-")?.strip_suffix(".bin")?.parse::<u64>().ok());
        found.extend(generation);
    }
    found.sort_unstable();
    Ok(found)
}

impl Journal {
    /// A new, empty journal of `generation` (an existing file of that name is replaced).
    pub fn create(dir: &Path, generation: u64) -> anyhow::Result<Self> {
        let path = path(dir, generation);
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(&path)
            .with_context(|| format!("creating the journal {}", path.display()))?;
        Ok(Self { dir: dir.to_path_buf(), generation, file: BufWriter::with_capacity(1 << 20, file) })
    }

    pub fn generation(&self) -> u64 {
        self.generation
    }

    pub fn append(&mut self, entry: &Entry) -> anyhow::Result<()> {
        let mut body = Vec::new();
        match entry {
            Entry::Chunk(bytes) => {
                body.push(CHUNK);
                body.extend_from_slice(bytes);
            }
            Entry::Cut { actor } => {
                body.push(CUT);
                body.extend_from_slice(actor.as_bytes());
            }
        }
        let length = u32::try_from(body.len()).context("a journal entry over 4 GiB")?;
        self.file.write_all(&length.to_le_bytes())?;
        self.file.write_all(&crc32fast::hash(&body).to_le_bytes())?;
        self.file.write_all(&body).with_context(|| format!("writing {}", path(&self.dir, self.generation).display()))
    }

    /// Hands what was appended to the operating system: after this, a killed process loses
    /// none of it (a machine that loses power may; snapshots are synced to disk).
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.file.flush().with_context(|| format!("writing {}", path(&self.dir, self.generation).display()))
    }

    /// Ends this journal and starts `generation + 1`.
    pub fn rotate(&mut self) -> anyhow::Result<()> {
        self.flush()?;
        *self = Self::create(&self.dir, self.generation + 1)?;
        Ok(())
    }
}

/// Every whole entry of the journal of `generation` in `dir`.
pub fn read(dir: &Path, generation: u64) -> anyhow::Result<Vec<Entry>> {
    let path = path(dir, generation);
    let bytes = std::fs::read(&path).with_context(|| format!("reading the journal {}", path.display()))?;
    let mut entries = Vec::new();
    let mut rest = bytes.as_slice();
    while !rest.is_empty() {
        let Some(entry) = next_entry(&mut rest) else {
            warn!(
                path = %path.display(),
                entries = entries.len(),
                torn_bytes = rest.len(),
                "the journal ends in a torn entry (the server was killed while writing it); the entries before it are kept"
            );
            break;
        };
        entries.push(entry);
    }
    Ok(entries)
}

fn next_entry(rest: &mut &[u8]) -> Option<Entry> {
    let frame = rest.get(..FRAME_BYTES)?;
    let length = u32::from_le_bytes(frame[..4].try_into().ok()?) as usize;
    let crc = u32::from_le_bytes(frame[4..].try_into().ok()?);
    let body = rest.get(FRAME_BYTES..FRAME_BYTES + length)?;
    if crc32fast::hash(body) != crc {
        return None;
    }
    let entry = match body.split_first()? {
        (&CHUNK, bytes) => Entry::Chunk(bytes.to_vec()),
        (&CUT, actor) => Entry::Cut { actor: String::from_utf8(actor.to_vec()).ok()? },
        _ => return None,
    };
    *rest = &rest[FRAME_BYTES + length..];
    Some(entry)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_read_back_up_to_a_torn_tail() {
        let dir = tempfile::tempdir().unwrap();
        let mut journal = Journal::create(dir.path(), 3).unwrap();
        let entries = [Entry::Chunk(vec![1, 2, 3]), Entry::Cut { actor: "actor-a".into() }];
        for entry in &entries {
            journal.append(entry).unwrap();
        }
        journal.flush().unwrap();
        assert_eq!(read(dir.path(), 3).unwrap(), entries);
        // A kill in the middle of the next entry.
        let mut file = OpenOptions::new().append(true).open(path(dir.path(), 3)).unwrap();
        file.write_all(&[40, 0, 0, 0, 1, 2]).unwrap();
        assert_eq!(read(dir.path(), 3).unwrap(), entries);
        journal.rotate().unwrap();
        assert_eq!(generations(dir.path()).unwrap(), vec![3, 4]);
    }
}
