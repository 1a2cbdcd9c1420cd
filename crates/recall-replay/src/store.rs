//! The replay store: a bounded ring of transitions that remembers which episode each one came
//! from, so the sampler can rebuild the histories `h_t^l` and `h_{t+1}^l` of any stored step.
//!
//! Several rollout workers insert chunks of different episodes in any interleaving, so an
//! episode is not a contiguous run of slots. Each slot therefore records its episode's uid, its
//! step within the episode and the slot of the step before it; a history is a walk along those
//! `prev` links. A link counts only while the slot it points to still holds the same uid at
//! step `t - 1`: once the ring has overwritten that slot the window is cut there, so a sampled
//! window never reads across the write position (docs/paper.md, "Where Recall
//! deliberately differs from the reference code"). Each episode has its own chain, so a
//! window never crosses an episode boundary, whether the episode ended in a true terminal
//! or at a time limit.
//!
//! Slots are numbered in insertion order: the `n`-th accepted insert (counting from 0) goes to
//! slot `n % capacity`, overwriting whatever was there.

use std::collections::HashMap;

use rand::Rng;
use thiserror::Error;

use crate::Batch;

mod image;
pub use image::{ImageError, Piece, PieceView, Restoring, SlotCopier, StoreHead};

/// `prev` of an episode's first step.
const NONE: u32 = u32::MAX;
/// Bit in `ends`: `o_{t+1}` is a true terminal.
const TERMINATED: u8 = 1;
/// Bit in `ends`: the episode stopped here without a terminal (time limit, lost producer).
const TRUNCATED: u8 = 2;
/// The open-episode map is first swept for forgotten episodes when it grows past this size.
const MIN_PRUNE_AT: usize = 1024;
/// Rows [`EpisodeStore::sample`] draws before copying any of them: the copies of one pass then
/// have no dependency on each other, so their cache misses overlap (on a full 10^6 store this
/// took about 40 % off the time of a batch with `l = 0` when we measured it).
const CHUNK: usize = 16;

/// One environment step as a producer reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    /// `o_t`, `obs_dim` floats.
    pub obs: &'a [f32],
    /// `a_t`, `act_dim` floats.
    pub act: &'a [f32],
    /// `r_t`.
    pub reward: f32,
    /// `o_{t+1}`, `obs_dim` floats.
    pub next_obs: &'a [f32],
    /// `o_{t+1}` is a true terminal: the learner does not bootstrap from it.
    pub terminated: bool,
    /// The episode stopped at a time limit: the learner bootstraps, but the episode is over.
    pub truncated: bool,
}

/// How a stored transition ended its episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// A true terminal: no bootstrap from `o_{t+1}`.
    Terminated,
    /// A time limit, or a producer that stopped: bootstrap from `o_{t+1}`.
    Truncated,
}

/// Why a store could not be built or a transition was not stored.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StoreError {
    /// A store must hold at least one transition.
    #[error("replay capacity must be at least 1 transition")]
    ZeroCapacity,
    /// Slot numbers are `u32`, with one value reserved for "no previous step".
    #[error("replay capacity {capacity} is larger than the maximum of {max} transitions")]
    CapacityTooLarge { capacity: usize, max: usize },
    /// Observations and actions must have at least one entry.
    #[error("`{field}` must be at least 1")]
    ZeroDim { field: &'static str },
    /// A slice in a [`Transition`] has the wrong number of floats.
    #[error("`{field}` has {actual} floats but the store expects {expected}; nothing was stored")]
    WrongLength { field: &'static str, expected: usize, actual: usize },
    /// A slice in a [`Transition`] holds NaN or an infinity.
    #[error("`{field}[{index}]` is {value}, not a finite number; nothing was stored")]
    NonFinite { field: &'static str, index: usize, value: f32 },
    /// The reward is NaN or an infinity.
    #[error("`reward` is {value}, not a finite number; nothing was stored")]
    NonFiniteReward { value: f32 },
    /// Step indices are `u32`.
    #[error("episode {episode} is longer than {max} steps; end it (truncated) and start a new one")]
    EpisodeTooLong { episode: u64, max: u64 },
}

/// Why a batch could not be filled.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SampleError {
    /// There is nothing to sample yet.
    #[error("the replay store is empty; insert transitions before sampling")]
    EmptyStore,
    /// The batch was built for other observation or action sizes.
    #[error("batch `{field}` is {batch} but the store's is {store}; build the batch from the store's sizes")]
    DimMismatch { field: &'static str, batch: usize, store: usize },
    /// The batch was built for another history length.
    #[error("history length {requested} was requested but the batch was built for {batch}")]
    HistoryLengthMismatch { requested: usize, batch: usize },
    /// A batch buffer was resized after [`Batch::new`].
    #[error(
        "batch buffer `{field}` has {actual} elements but its declared sizes need {expected}; rebuild it with Batch::new"
    )]
    BufferMisfit { field: &'static str, expected: usize, actual: usize },
    /// [`EpisodeStore::fill_row`] was asked for a slot that holds nothing.
    #[error("slot {slot} holds no transition; the store holds {len}")]
    SlotOutOfRange { slot: usize, len: usize },
    /// [`EpisodeStore::fill_row`] was asked for a row past the batch.
    #[error("row {row} is outside the batch of {batch_size} rows")]
    RowOutOfRange { row: usize, batch_size: usize },
}

/// Where a slot sits in its episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Link {
    /// The store's own episode id: never reused, so a slot overwritten by a later episode
    /// cannot be mistaken for the step it replaced. 0 marks a slot never written.
    uid: u64,
    /// `t`, the step within the episode.
    step: u32,
    /// The slot of step `t - 1`, or [`NONE`] at step 0.
    prev: u32,
}

impl Link {
    const EMPTY: Self = Self { uid: 0, step: 0, prev: NONE };

    /// Whether this slot still holds step `step` of episode `uid`.
    fn holds(self, uid: u64, step: u32) -> bool {
        self.uid == uid && self.step == step
    }
}

/// An episode whose producer has not ended it yet.
#[derive(Debug, Clone, Copy)]
struct OpenEpisode {
    uid: u64,
    /// The slot of its newest stored step: the next step links back to it.
    last_slot: u32,
    last_step: u32,
}

/// A bounded, episode-aware ring of transitions; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct EpisodeStore {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    /// `[capacity, O]`: `o_t` per slot.
    obs: Vec<f32>,
    /// `[capacity, A]`: `a_t` per slot.
    act: Vec<f32>,
    /// `[capacity]`: `r_t` per slot.
    rew: Vec<f32>,
    /// `[capacity, O]`: `o_{t+1}` per slot. Kept apart from `obs` because the last step of an
    /// episode has no successor slot to read it from.
    next_obs: Vec<f32>,
    /// `[capacity]`: [`TERMINATED`] and [`TRUNCATED`] bits per slot.
    ends: Vec<u8>,
    /// `[capacity]`: the episode chain the windows walk.
    links: Vec<Link>,
    /// The slot the next insert overwrites.
    write: usize,
    /// Slots holding a transition: `min(inserted_total, capacity)`.
    len: usize,
    inserted_total: u64,
    /// The last uid handed out; uids start at 1 so [`Link::EMPTY`] matches no episode.
    last_uid: u64,
    /// The producer's episode key → where its episode continues.
    open: HashMap<u64, OpenEpisode>,
    /// `open` is swept for episodes the ring has forgotten when it grows past this size.
    prune_at: usize,
}

impl EpisodeStore {
    /// The largest capacity: slot numbers are `u32`, with `u32::MAX` reserved for "no previous step".
    pub const MAX_CAPACITY: usize = NONE as usize;

    /// An empty store for `capacity` transitions of `obs_dim`-float observations and
    /// `act_dim`-float actions.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self, StoreError> {
        if capacity == 0 {
            return Err(StoreError::ZeroCapacity);
        }
        if capacity > Self::MAX_CAPACITY {
            return Err(StoreError::CapacityTooLarge { capacity, max: Self::MAX_CAPACITY });
        }
        if obs_dim == 0 {
            return Err(StoreError::ZeroDim { field: "obs_dim" });
        }
        if act_dim == 0 {
            return Err(StoreError::ZeroDim { field: "act_dim" });
        }
        let floats = |dim: usize| {
            capacity.checked_mul(dim).ok_or(StoreError::CapacityTooLarge { capacity, max: usize::MAX / dim })
        };
        Ok(Self {
            capacity,
            obs_dim,
            act_dim,
            obs: vec![0.0; floats(obs_dim)?],
            act: vec![0.0; floats(act_dim)?],
            rew: vec![0.0; capacity],
            next_obs: vec![0.0; floats(obs_dim)?],
            ends: vec![0; capacity],
            links: vec![Link::EMPTY; capacity],
            write: 0,
            len: 0,
            inserted_total: 0,
            last_uid: 0,
            open: HashMap::new(),
            prune_at: MIN_PRUNE_AT,
        })
    }

    /// Stores one step of the producer's episode `episode`.
    ///
    /// The first insert under a key opens an episode at step 0; a transition that is
    /// terminated or truncated closes it, after which the key may open a new episode. Each
    /// episode's own steps must arrive in order; different episodes may interleave freely.
    /// A transition with a wrong slice length or a non-finite value is rejected and nothing is
    /// stored.
    pub fn insert(&mut self, episode: u64, t: &Transition<'_>) -> Result<(), StoreError> {
        self.check(t)?;
        let (uid, step, prev) = match self.open.get(&episode) {
            Some(open) => {
                let step = open
                    .last_step
                    .checked_add(1)
                    .ok_or(StoreError::EpisodeTooLong { episode, max: u64::from(u32::MAX) + 1 })?;
                (open.uid, step, open.last_slot)
            }
            None => {
                self.last_uid += 1;
                (self.last_uid, 0, NONE)
            }
        };

        let slot = self.write;
        let (o, a) = (self.obs_dim, self.act_dim);
        self.obs[slot * o..][..o].copy_from_slice(t.obs);
        self.act[slot * a..][..a].copy_from_slice(t.act);
        self.rew[slot] = t.reward;
        self.next_obs[slot * o..][..o].copy_from_slice(t.next_obs);
        self.ends[slot] = if t.terminated { TERMINATED } else { 0 } | if t.truncated { TRUNCATED } else { 0 };
        self.links[slot] = Link { uid, step, prev };

        if t.terminated || t.truncated {
            self.open.remove(&episode);
        } else {
            // `slot < capacity <= MAX_CAPACITY`, so it fits in a u32.
            self.open.insert(episode, OpenEpisode { uid, last_slot: slot as u32, last_step: step });
        }
        self.write = if slot + 1 == self.capacity { 0 } else { slot + 1 };
        self.len = (self.len + 1).min(self.capacity);
        self.inserted_total += 1;
        self.prune_forgotten();
        Ok(())
    }

    /// Ends an open episode whose producer stopped (a worker died): its newest stored step is
    /// marked truncated, not terminal, so the learner still bootstraps from it, and the key is
    /// closed. Returns whether a stored step was marked: `false` for a key with no open episode
    /// or one whose steps the ring has all overwritten.
    pub fn truncate_episode(&mut self, episode: u64) -> bool {
        let Some(open) = self.open.remove(&episode) else {
            return false;
        };
        let slot = open.last_slot as usize;
        let held = self.links[slot].holds(open.uid, open.last_step);
        if held {
            self.ends[slot] |= TRUNCATED;
        }
        held
    }

    /// Transitions currently stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing has been stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transitions the ring holds before it overwrites the oldest.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions accepted since the store was built, overwritten ones included.
    pub fn inserted_total(&self) -> u64 {
        self.inserted_total
    }

    /// Bytes held by the per-slot arrays (all allocated up front); the small map of open
    /// episodes is not counted.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        (self.obs.capacity() + self.act.capacity() + self.rew.capacity() + self.next_obs.capacity()) * size_of::<f32>()
            + self.ends.capacity() * size_of::<u8>()
            + self.links.capacity() * size_of::<Link>()
    }

    /// How the transition in `slot` ended its episode, if it did; `None` also for a slot that
    /// holds nothing.
    pub fn episode_end(&self, slot: usize) -> Option<EpisodeEnd> {
        let ends = *self.ends.get(slot).filter(|_| slot < self.len)?;
        if ends & TERMINATED != 0 {
            Some(EpisodeEnd::Terminated)
        } else if ends & TRUNCATED != 0 {
            Some(EpisodeEnd::Truncated)
        } else {
            None
        }
    }

    /// Fills every row of `batch` with a stored transition drawn uniformly at random, and its
    /// histories `h_t^l` and `h_{t+1}^l` for `l = history_length`.
    ///
    /// `batch` must come from `Batch::new(_, history_length, obs_dim, act_dim)` with the
    /// store's sizes. Nothing is allocated. The rows are drawn in order, so a seeded `rng`
    /// gives the same batch every time.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        history_length: usize,
        batch: &mut Batch,
    ) -> Result<(), SampleError> {
        self.sample_among(rng, history_length, batch, self.len)
    }

    /// Like [`sample`](Self::sample), as the store was when it had taken `inserted`
    /// transitions: the rows come from those first transitions only (their histories cannot
    /// reach later ones). Exact until the ring wraps; after that every slot is drawn from.
    pub fn sample_as_of<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        history_length: usize,
        batch: &mut Batch,
        inserted: u64,
    ) -> Result<(), SampleError> {
        let wrapped = self.inserted_total > self.capacity as u64;
        let len = if wrapped { self.len } else { self.len.min(inserted as usize) };
        self.sample_among(rng, history_length, batch, len)
    }

    fn sample_among<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        history_length: usize,
        batch: &mut Batch,
        len: usize,
    ) -> Result<(), SampleError> {
        self.check_batch(history_length, batch)?;
        if len == 0 {
            return Err(SampleError::EmptyStore);
        }
        let mut slots = [0usize; CHUNK];
        for first in (0..batch.batch_size).step_by(CHUNK) {
            let slots = &mut slots[..CHUNK.min(batch.batch_size - first)];
            slots.fill_with(|| rng.random_range(0..len));
            for (row, &slot) in (first..).zip(slots.iter()) {
                self.write_transition(slot, row, batch);
            }
            for (row, &slot) in (first..).zip(slots.iter()) {
                self.write_histories(slot, row, history_length, batch);
            }
        }
        Ok(())
    }

    /// Fills row `row` of `batch` from the transition in `slot`, exactly as [`sample`] would
    /// had it drawn that slot: the deterministic half of sampling, for tests and diagnostics.
    ///
    /// [`sample`]: Self::sample
    pub fn fill_row(
        &self,
        slot: usize,
        row: usize,
        history_length: usize,
        batch: &mut Batch,
    ) -> Result<(), SampleError> {
        self.check_batch(history_length, batch)?;
        if slot >= self.len {
            return Err(SampleError::SlotOutOfRange { slot, len: self.len });
        }
        if row >= batch.batch_size {
            return Err(SampleError::RowOutOfRange { row, batch_size: batch.batch_size });
        }
        self.write_transition(slot, row, batch);
        self.write_histories(slot, row, history_length, batch);
        Ok(())
    }

    fn check(&self, t: &Transition<'_>) -> Result<(), StoreError> {
        check_floats("obs", t.obs, self.obs_dim)?;
        check_floats("act", t.act, self.act_dim)?;
        check_floats("next_obs", t.next_obs, self.obs_dim)?;
        if !t.reward.is_finite() {
            return Err(StoreError::NonFiniteReward { value: t.reward });
        }
        Ok(())
    }

    fn check_batch(&self, history_length: usize, batch: &Batch) -> Result<(), SampleError> {
        if batch.obs_dim != self.obs_dim {
            return Err(SampleError::DimMismatch { field: "obs_dim", batch: batch.obs_dim, store: self.obs_dim });
        }
        if batch.act_dim != self.act_dim {
            return Err(SampleError::DimMismatch { field: "act_dim", batch: batch.act_dim, store: self.act_dim });
        }
        if batch.history_length != history_length {
            return Err(SampleError::HistoryLengthMismatch { requested: history_length, batch: batch.history_length });
        }
        match batch.misfit() {
            Some((field, expected, actual)) => Err(SampleError::BufferMisfit { field, expected, actual }),
            None => Ok(()),
        }
    }

    /// Forgets open episodes whose newest step the ring has overwritten (and so all their
    /// steps). Continuing such an episode later opens a fresh chain, which yields the same
    /// windows: its link back would have been cut anyway. Amortised O(1) per insert; keeps the
    /// map at most about `max(2 * capacity, MIN_PRUNE_AT)` entries.
    fn prune_forgotten(&mut self) {
        if self.open.len() <= self.prune_at {
            return;
        }
        let links = &self.links;
        self.open.retain(|_, open| links[open.last_slot as usize].holds(open.uid, open.last_step));
        self.prune_at = (2 * self.open.len()).max(MIN_PRUNE_AT);
    }

    /// The slot of the step before the one in `slot`, while the ring still holds it.
    fn prev_of(&self, slot: usize) -> Option<usize> {
        let link = self.links[slot];
        if link.prev == NONE {
            return None;
        }
        let prev = link.prev as usize;
        let step = link.step.checked_sub(1)?;
        self.links[prev].holds(link.uid, step).then_some(prev)
    }

    /// Steps reachable backwards from `slot`, itself included, counting at most `max`.
    fn chain_len(&self, slot: usize, max: usize) -> usize {
        let (mut n, mut cur) = (1, slot);
        while n < max {
            match self.prev_of(cur) {
                Some(prev) => (n, cur) = (n + 1, prev),
                None => break,
            }
        }
        n
    }

    /// Writes `o_t, a_t, r_t, o_{t+1}` and `terminated` of the step in `slot` into row `row`;
    /// like every `write_` helper, it relies on `slot`, `row` and the batch's sizes being checked.
    fn write_transition(&self, slot: usize, row: usize, batch: &mut Batch) {
        let (o, a) = (self.obs_dim, self.act_dim);
        batch.obs[row * o..][..o].copy_from_slice(&self.obs[slot * o..][..o]);
        batch.act[row * a..][..a].copy_from_slice(&self.act[slot * a..][..a]);
        batch.rew[row] = self.rew[slot];
        batch.next_obs[row * o..][..o].copy_from_slice(&self.next_obs[slot * o..][..o]);
        batch.terminated[row] = if self.ends[slot] & TERMINATED != 0 { 1.0 } else { 0.0 };
    }

    /// Writes `h_t^l` and `h_{t+1}^l` of the step in `slot` into row `row`.
    fn write_histories(&self, slot: usize, row: usize, l: usize, batch: &mut Batch) {
        let (o, a, w) = (self.obs_dim, self.act_dim, l.max(1));
        let mut rows = HistoryRows {
            hist_obs: &mut batch.hist_obs[row * w * o..][..w * o],
            hist_act: &mut batch.hist_act[row * w * a..][..w * a],
            next_obs: &mut batch.next_hist_obs[row * w * o..][..w * o],
            next_act: &mut batch.next_hist_act[row * w * a..][..w * a],
        };
        if l > 0 && self.is_run(slot, l) {
            // Both windows are full: one block copy each and no padding. `l <= t` fits a u32.
            self.copy_run(slot, l, &mut rows);
            (batch.hist_len[row], batch.next_hist_len[row]) = (l as u32, l as u32);
            return;
        }
        let (hist_len, next_len) = if l == 0 { (0, 0) } else { self.copy_chain(slot, l, &mut rows) };
        rows.hist_obs[hist_len * o..].fill(0.0);
        rows.hist_act[hist_len * a..].fill(0.0);
        rows.next_obs[next_len * o..].fill(0.0);
        rows.next_act[next_len * a..].fill(0.0);
        // Both lengths are below the chain length, itself at most `capacity <= u32::MAX`.
        batch.hist_len[row] = hist_len as u32;
        batch.next_hist_len[row] = next_len as u32;
    }

    /// Whether the `l` steps before the one in `slot` sit, in order, in the `l` slots just
    /// before it. That is the usual case, since a producer's steps arrive in chunks, and it
    /// lets [`copy_run`](Self::copy_run) copy each window as one block. (Each (uid, step) is
    /// written once, so a slot holding the right one is the one its chain links to.)
    fn is_run(&self, slot: usize, l: usize) -> bool {
        let top = self.links[slot];
        slot >= l && top.step as usize >= l && (1..=l).all(|k| self.links[slot - k].holds(top.uid, top.step - k as u32))
    }

    /// Both windows full: `h_t^l` is slots `slot - l .. slot`, `h_{t+1}^l` is one slot later.
    fn copy_run(&self, slot: usize, l: usize, rows: &mut HistoryRows<'_>) {
        let (o, a, first) = (self.obs_dim, self.act_dim, slot - l);
        rows.hist_obs.copy_from_slice(&self.obs[first * o..slot * o]);
        rows.hist_act.copy_from_slice(&self.act[first * a..slot * a]);
        rows.next_obs.copy_from_slice(&self.obs[(first + 1) * o..(slot + 1) * o]);
        rows.next_act.copy_from_slice(&self.act[(first + 1) * a..(slot + 1) * a]);
    }

    /// Any other window, step by step; returns the lengths of `h_t^l` and `h_{t+1}^l`.
    ///
    /// Walking back from `slot` gives the chain `c[0] = slot, c[1], ...` of `n <= l + 1` steps
    /// the ring still holds. `h_{t+1}^l` is `c[min(n, l) - 1] .. c[0]` (ending with
    /// `(o_t, a_t)`, so length 1 at an episode's first step, where the reference code gives
    /// zeros) and `h_t^l` is `c[min(n - 1, l)] .. c[1]`, both oldest first.
    fn copy_chain(&self, slot: usize, l: usize, rows: &mut HistoryRows<'_>) -> (usize, usize) {
        let (o, a) = (self.obs_dim, self.act_dim);
        let n = self.chain_len(slot, l + 1);
        let (hist_len, next_len) = ((n - 1).min(l), n.min(l));
        let mut cur = slot;
        for i in 0..n {
            let (src_obs, src_act) = (&self.obs[cur * o..][..o], &self.act[cur * a..][..a]);
            if i < next_len {
                let pos = next_len - 1 - i;
                rows.next_obs[pos * o..][..o].copy_from_slice(src_obs);
                rows.next_act[pos * a..][..a].copy_from_slice(src_act);
            }
            if i > 0 {
                let pos = hist_len - i;
                rows.hist_obs[pos * o..][..o].copy_from_slice(src_obs);
                rows.hist_act[pos * a..][..a].copy_from_slice(src_act);
            }
            // `chain_len` checked every link up to `c[n - 1]`.
            cur = self.links[cur].prev as usize;
        }
        (hist_len, next_len)
    }
}

/// One batch row of the four history buffers.
struct HistoryRows<'b> {
    hist_obs: &'b mut [f32],
    hist_act: &'b mut [f32],
    next_obs: &'b mut [f32],
    next_act: &'b mut [f32],
}

fn check_floats(field: &'static str, values: &[f32], expected: usize) -> Result<(), StoreError> {
    if values.len() != expected {
        return Err(StoreError::WrongLength { field, expected, actual: values.len() });
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(StoreError::NonFinite { field, index, value: values[index] }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests;
