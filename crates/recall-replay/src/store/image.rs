//! A store as bytes, for the replay server's snapshots: a [`StoreHead`] (everything but the
//! slots) and the slots in [`Piece`]s, oldest first.
//!
//! A [`SlotCopier`] takes the pieces a few at a time while the store keeps taking inserts:
//! the ring overwrites its oldest slot next, which is the one the copier takes next, so
//! copying before an insert that would overwrite an uncopied slot
//! ([`SlotCopier::must_copy_before_insert`]) keeps every piece as it was when the copy
//! began. Only [`EpisodeStore::truncate_episode`] writes an older slot (one flag); a copy
//! may see that flag early, and the replay server's journal replays the cut, which leaves
//! the same store.
//!
//! A piece's bytes, for `n` slots, are each per-slot array in turn, little endian: `obs`
//! (`n × obs_dim` f32), `act`, `rew`, `next_obs`, `ends` (u8), then `links` (uid u64,
//! step u32, prev u32).

use std::io::Read;
use std::ops::Range;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{EpisodeStore, Link, MIN_PRUNE_AT, NONE, OpenEpisode};

#[cfg(target_endian = "big")]
compile_error!("store images are the in-memory arrays as little-endian bytes");

/// Bytes of one link in a piece.
const LINK_BYTES: usize = 16;

/// Everything of a store but its slots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoreHead {
    capacity: u64,
    obs_dim: u32,
    act_dim: u32,
    write: u64,
    len: u64,
    inserted_total: u64,
    last_uid: u64,
    prune_at: u64,
    /// Open episodes: (producer's key, uid, last slot, last step).
    open: Vec<(u64, u64, u32, u32)>,
}

impl StoreHead {
    pub fn capacity(&self) -> usize {
        self.capacity as usize
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim as usize
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim as usize
    }

    /// Transitions the image holds.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn inserted_total(&self) -> u64 {
        self.inserted_total
    }

    /// Bytes of one slot in a [`Piece`].
    pub fn image_bytes_per_slot(&self) -> usize {
        bytes_per_slot(self.obs_dim as usize, self.act_dim as usize)
    }

    /// The slots in the order pieces hold them: oldest first.
    fn order(&self) -> [Range<usize>; 2] {
        slot_order(self.capacity as usize, self.len as usize, self.write as usize)
    }
}

/// Consecutive slots of a store image.
#[derive(Debug, Clone, PartialEq)]
pub struct Piece {
    pub first_slot: usize,
    pub slots: usize,
    pub bytes: Vec<u8>,
}

impl Piece {
    pub fn view(&self) -> PieceView<'_> {
        PieceView { first_slot: self.first_slot, slots: self.slots, bytes: &self.bytes }
    }
}

/// A piece read in place, from a snapshot file for instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PieceView<'a> {
    pub first_slot: usize,
    pub slots: usize,
    pub bytes: &'a [u8],
}

/// Why an image could not become a store.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ImageError {
    #[error("store head is inconsistent: {0}")]
    Head(String),
    #[error("piece of slots {first}..{end} is out of order: slot {expected} comes next")]
    OutOfOrder { first: usize, end: usize, expected: usize },
    #[error("piece of {slots} slots has {actual} bytes, not {expected}")]
    PieceSize { slots: usize, expected: usize, actual: usize },
    #[error("piece of {slots} slots ends early: {reason}")]
    Short { slots: usize, reason: String },
    #[error("slot {slot} links to slot {prev}, beyond the capacity of {capacity}")]
    BadLink { slot: usize, prev: usize, capacity: usize },
    #[error("the image holds {restored} of its {len} transitions")]
    Incomplete { restored: usize, len: usize },
}

/// `obs`, `act`, `rew` and `next_obs` floats, the `ends` byte and the link.
fn bytes_per_slot(obs_dim: usize, act_dim: usize) -> usize {
    4 * (2 * obs_dim + act_dim + 1) + 1 + LINK_BYTES
}

/// Oldest slots first: `0..len` until the ring is full, then `write..capacity, 0..write`.
fn slot_order(capacity: usize, len: usize, write: usize) -> [Range<usize>; 2] {
    if len < capacity { [0..len, 0..0] } else { [write..capacity, 0..write] }
}

/// Copies a store's slots in pieces, oldest first, as of the moment it was made.
#[derive(Debug, Clone)]
pub struct SlotCopier {
    order: [Range<usize>; 2],
    /// Slots copied so far, counted along `order`.
    copied: usize,
    total: usize,
    /// The store's count of inserts and its free slots when the copy began.
    inserted_at_start: u64,
    free_at_start: u64,
}

impl SlotCopier {
    /// The store's head now, and a copier of its slots as they are now.
    pub fn start(store: &EpisodeStore) -> (StoreHead, Self) {
        let head = store.head();
        let copier = Self {
            order: head.order(),
            copied: 0,
            total: store.len,
            inserted_at_start: store.inserted_total,
            free_at_start: (store.capacity - store.len) as u64,
        };
        (head, copier)
    }

    /// Every slot is copied.
    pub fn done(&self) -> bool {
        self.copied == self.total
    }

    /// Slots left to copy.
    pub fn remaining(&self) -> usize {
        self.total - self.copied
    }

    /// The next piece of at most `max_slots` slots, or `None` once every slot is copied.
    pub fn next_piece(&mut self, store: &EpisodeStore, max_slots: usize) -> Option<Piece> {
        let first_len = self.order[0].len();
        let (range, offset) = if self.copied < first_len {
            (&self.order[0], self.copied)
        } else {
            (&self.order[1], self.copied - first_len)
        };
        let first_slot = range.start + offset;
        let slots = (range.end - first_slot).min(max_slots.max(1));
        if slots == 0 {
            return None;
        }
        let mut bytes = Vec::with_capacity(slots * store.image_bytes_per_slot());
        store.write_slots(first_slot..first_slot + slots, &mut bytes);
        self.copied += slots;
        Some(Piece { first_slot, slots, bytes })
    }

    /// Whether the store's next insert would overwrite a slot this copier has yet to copy.
    pub fn must_copy_before_insert(&self, store: &EpisodeStore) -> bool {
        let since = store.inserted_total - self.inserted_at_start;
        // The first `free_at_start` inserts fill slots that were empty.
        let Some(position) = since.checked_sub(self.free_at_start) else { return false };
        (position as usize) < self.total && position as usize >= self.copied
    }
}

impl EpisodeStore {
    /// Bytes of one slot in a [`Piece`].
    pub fn image_bytes_per_slot(&self) -> usize {
        bytes_per_slot(self.obs_dim, self.act_dim)
    }

    fn head(&self) -> StoreHead {
        let mut open: Vec<(u64, u64, u32, u32)> =
            self.open.iter().map(|(key, o)| (*key, o.uid, o.last_slot, o.last_step)).collect();
        open.sort_unstable();
        StoreHead {
            capacity: self.capacity as u64,
            obs_dim: self.obs_dim as u32,
            act_dim: self.act_dim as u32,
            write: self.write as u64,
            len: self.len as u64,
            inserted_total: self.inserted_total,
            last_uid: self.last_uid,
            prune_at: self.prune_at as u64,
            open,
        }
    }

    fn write_slots(&self, slots: Range<usize>, out: &mut Vec<u8>) {
        let (o, a) = (self.obs_dim, self.act_dim);
        out.extend_from_slice(bytemuck::cast_slice(&self.obs[slots.start * o..slots.end * o]));
        out.extend_from_slice(bytemuck::cast_slice(&self.act[slots.start * a..slots.end * a]));
        out.extend_from_slice(bytemuck::cast_slice(&self.rew[slots.clone()]));
        out.extend_from_slice(bytemuck::cast_slice(&self.next_obs[slots.start * o..slots.end * o]));
        out.extend_from_slice(&self.ends[slots.clone()]);
        for link in &self.links[slots] {
            out.extend_from_slice(&link.uid.to_le_bytes());
            out.extend_from_slice(&link.step.to_le_bytes());
            out.extend_from_slice(&link.prev.to_le_bytes());
        }
    }

    /// Rebuilds a store from its head and every piece, in the order a [`SlotCopier`] made them.
    pub fn from_image<'a>(
        head: StoreHead,
        pieces: impl IntoIterator<Item = PieceView<'a>>,
    ) -> Result<Self, ImageError> {
        let mut restoring = Restoring::new(head)?;
        let per_slot = restoring.head.image_bytes_per_slot();
        for piece in pieces {
            let expected = piece.slots * per_slot;
            if piece.bytes.len() != expected {
                return Err(ImageError::PieceSize { slots: piece.slots, expected, actual: piece.bytes.len() });
            }
            restoring.read_piece(piece.first_slot, piece.slots, &mut &piece.bytes[..])?;
        }
        restoring.finish()
    }
}

/// A store being rebuilt from its image, piece by piece, each read straight into its slots.
pub struct Restoring {
    store: EpisodeStore,
    head: StoreHead,
    /// Slots restored so far, counted along the head's order.
    restored: usize,
}

impl Restoring {
    /// An empty store of `head`'s sizes, once the head is found consistent.
    pub fn new(head: StoreHead) -> Result<Self, ImageError> {
        let bad = |reason: String| ImageError::Head(reason);
        if head.len > head.capacity || head.len != head.inserted_total.min(head.capacity) {
            return Err(bad(format!("{} transitions held of {} inserted", head.len, head.inserted_total)));
        }
        if head.write >= head.capacity.max(1) || (head.len < head.capacity && head.write != head.len) {
            return Err(bad(format!("write position {} with {} held", head.write, head.len)));
        }
        if let Some(open) = head.open.iter().find(|o| o.2 as u64 >= head.capacity.max(1)) {
            return Err(bad(format!("open episode {} ends at slot {}", open.0, open.2)));
        }
        let store = EpisodeStore::new(head.capacity as usize, head.obs_dim as usize, head.act_dim as usize)
            .map_err(|e| bad(e.to_string()))?;
        Ok(Self { store, head, restored: 0 })
    }

    /// Reads the piece of `slots` slots from `first_slot` out of `reader`, into the store.
    pub fn read_piece(&mut self, first_slot: usize, slots: usize, reader: &mut impl Read) -> Result<(), ImageError> {
        let order = self.head.order();
        let first = order[0].len();
        let expected =
            if self.restored < first { order[0].start + self.restored } else { order[1].start + self.restored - first };
        let end = first_slot.saturating_add(slots);
        let in_range = order.iter().any(|r| r.start <= first_slot && end <= r.end);
        if first_slot != expected || !in_range || self.restored + slots > self.head.len as usize {
            return Err(ImageError::OutOfOrder { first: first_slot, end, expected });
        }
        let store = &mut self.store;
        let (o, a, range) = (store.obs_dim, store.act_dim, first_slot..end);
        let short = |e: std::io::Error| ImageError::Short { slots, reason: e.to_string() };
        reader.read_exact(bytemuck::cast_slice_mut(&mut store.obs[range.start * o..range.end * o])).map_err(short)?;
        reader.read_exact(bytemuck::cast_slice_mut(&mut store.act[range.start * a..range.end * a])).map_err(short)?;
        reader.read_exact(bytemuck::cast_slice_mut(&mut store.rew[range.clone()])).map_err(short)?;
        reader
            .read_exact(bytemuck::cast_slice_mut(&mut store.next_obs[range.start * o..range.end * o]))
            .map_err(short)?;
        reader.read_exact(&mut store.ends[range.clone()]).map_err(short)?;
        let mut links = vec![0u8; slots * LINK_BYTES];
        reader.read_exact(&mut links).map_err(short)?;
        for (i, raw) in links.chunks_exact(LINK_BYTES).enumerate() {
            let word = |at: usize| u32::from_le_bytes(raw[at..at + 4].try_into().expect("4 bytes"));
            let link =
                Link { uid: u64::from_le_bytes(raw[..8].try_into().expect("8 bytes")), step: word(8), prev: word(12) };
            if link.prev != NONE && link.prev as usize >= store.capacity {
                return Err(ImageError::BadLink {
                    slot: first_slot + i,
                    prev: link.prev as usize,
                    capacity: store.capacity,
                });
            }
            store.links[first_slot + i] = link;
        }
        self.restored += slots;
        Ok(())
    }

    /// The store, once every slot of the head is restored.
    pub fn finish(self) -> Result<EpisodeStore, ImageError> {
        let (mut store, head) = (self.store, self.head);
        if self.restored != head.len as usize {
            return Err(ImageError::Incomplete { restored: self.restored, len: head.len as usize });
        }
        store.write = head.write as usize;
        store.len = head.len as usize;
        store.inserted_total = head.inserted_total;
        store.last_uid = head.last_uid;
        store.prune_at = (head.prune_at as usize).max(MIN_PRUNE_AT);
        store.open = head
            .open
            .iter()
            .map(|&(key, uid, last_slot, last_step)| (key, OpenEpisode { uid, last_slot, last_step }))
            .collect();
        Ok(store)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::{Batch, Transition};

    /// Inserts `n` steps spread over three interleaved episodes whose values name the insert.
    fn fill(store: &mut EpisodeStore, from: u64, n: u64) {
        for i in from..from + n {
            let v = i as f32;
            let (obs, act, next) = ([v, v + 0.5], [v + 0.25], [v + 1.0, v + 1.5]);
            let end = i % 17 == 16;
            let t = Transition { obs: &obs, act: &act, reward: v, next_obs: &next, terminated: end, truncated: false };
            store.insert(i % 3, &t).unwrap();
        }
    }

    fn batches(store: &EpisodeStore, seed: u64) -> Vec<Batch> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..5)
            .map(|_| {
                let mut batch = Batch::new(32, 4, 2, 1);
                store.sample(&mut rng, 4, &mut batch).unwrap();
                batch
            })
            .collect()
    }

    /// Copies `store` in pieces of `piece` slots, inserting `between` steps after each piece.
    fn copy_under_inserts(store: &mut EpisodeStore, piece: usize, between: u64) -> (StoreHead, Vec<Piece>) {
        let (head, mut copier) = SlotCopier::start(store);
        let mut pieces = Vec::new();
        let mut next = store.inserted_total();
        while !copier.done() {
            pieces.extend(copier.next_piece(store, piece));
            for _ in 0..between {
                while copier.must_copy_before_insert(store) {
                    pieces.extend(copier.next_piece(store, piece));
                }
                fill(store, next, 1);
                next += 1;
            }
        }
        (head, pieces)
    }

    #[test]
    fn an_image_copied_under_inserts_is_the_store_as_it_was() {
        for (capacity, stored) in [(100, 60), (100, 100), (100, 250)] {
            let mut store = EpisodeStore::new(capacity, 2, 1).unwrap();
            fill(&mut store, 0, stored);
            let before = store.clone();
            // Inserts outrun the copier: it must copy ahead of the ring's write position.
            let (head, pieces) = copy_under_inserts(&mut store, 7, 20);
            let restored = EpisodeStore::from_image(head, pieces.iter().map(Piece::view)).unwrap();
            assert_eq!(restored.inserted_total(), before.inserted_total());
            assert_eq!(batches(&restored, 9), batches(&before, 9), "capacity {capacity}, {stored} stored");
            let (mut a, mut b) = (restored, before);
            fill(&mut a, stored, 30);
            fill(&mut b, stored, 30);
            assert_eq!(batches(&a, 3), batches(&b, 3), "the restored store goes on like the original");
        }
    }

    #[test]
    fn a_missing_misplaced_or_short_piece_is_refused() {
        let mut store = EpisodeStore::new(50, 2, 1).unwrap();
        fill(&mut store, 0, 40);
        let (head, mut copier) = SlotCopier::start(&store);
        let pieces: Vec<Piece> = std::iter::from_fn(|| copier.next_piece(&store, 10)).collect();
        let without_last = pieces[..3].to_vec();
        assert_eq!(
            EpisodeStore::from_image(head.clone(), without_last.iter().map(Piece::view)).unwrap_err(),
            ImageError::Incomplete { restored: 30, len: 40 }
        );
        let swapped = [pieces[1].clone(), pieces[0].clone()];
        assert!(matches!(
            EpisodeStore::from_image(head.clone(), swapped.iter().map(Piece::view)),
            Err(ImageError::OutOfOrder { first: 10, expected: 0, .. })
        ));
        let mut short = pieces.clone();
        short[2].bytes.pop();
        assert!(matches!(
            EpisodeStore::from_image(head, short.iter().map(Piece::view)),
            Err(ImageError::PieceSize { slots: 10, .. })
        ));
    }
}
