//! Which of the chunks that come the replay server stores now, and which it holds back
//! (unstored and unacknowledged, their actors told to wait), so that no actor can starve
//! the others:
//!
//! - the rate limiter's ratio: while the learner is more than the tolerance behind,
//!   every chunk is held (the caller says so);
//! - each actor's rate: an actor id may store at most `replay.max_actor_rate` transitions
//!   per second (a token bucket holding a second's worth), so one that floods waits while
//!   the others go on; 0 turns it off;
//! - a bound on what waits: at most [`HELD_BYTES_PER_ACTOR`] of one actor's chunks and
//!   [`HELD_BYTES`] in all are held; beyond, a chunk is turned away unacknowledged (its
//!   actor sends it again).
//!
//! An actor's chunks are stored in the order they came: while one of its chunks is held,
//! the next ones are held behind it. Chunks of different actors need no order.

use std::collections::{HashMap, HashSet, VecDeque};
use std::time::Instant;

use recall_proto::TransitionChunk;
use tracing::warn;

/// What one actor's held chunks may take, in encoded bytes (about 1 300 chunks of 50
/// HalfCheetah transitions).
pub const HELD_BYTES_PER_ACTOR: usize = 16 << 20;
/// What all held chunks may take.
pub const HELD_BYTES: usize = 512 << 20;

/// What becomes of a chunk that came.
// Matched as soon as it is returned: boxing the chunk would only add an allocation per chunk.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Admitted {
    /// Store it now.
    Store(TransitionChunk, Vec<u8>),
    /// Held back: its actor waits.
    Held,
    /// Already held: the actor sent it again.
    AlreadyHeld,
    /// Too much is waiting: not kept, not acknowledged.
    TurnedAway,
}

pub struct Admission {
    held: VecDeque<(TransitionChunk, Vec<u8>)>,
    ids: HashSet<(String, u64, u64)>,
    /// Chunks and bytes held, by actor.
    by_actor: HashMap<String, (usize, usize)>,
    held_bytes: usize,
    rates: Option<ActorRates>,
    /// Chunks held for their actor's rate, so far.
    pub rate_held: u64,
    /// Chunks turned away, so far.
    pub turned_away: u64,
}

impl Admission {
    /// `max_actor_rate` transitions per second and actor, or none when 0.
    pub fn new(max_actor_rate: f64) -> Self {
        Self {
            held: VecDeque::new(),
            ids: HashSet::new(),
            by_actor: HashMap::new(),
            held_bytes: 0,
            rates: (max_actor_rate > 0.0).then(|| ActorRates::new(max_actor_rate)),
            rate_held: 0,
            turned_away: 0,
        }
    }

    /// Chunks held.
    pub fn len(&self) -> usize {
        self.held.len()
    }

    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// `actor` has chunks held, so it must wait.
    pub fn holds(&self, actor: &str) -> bool {
        self.by_actor.contains_key(actor)
    }

    /// Decides on a chunk that came; `ratio_holds` says the learner is too far behind.
    pub fn admit(&mut self, chunk: TransitionChunk, bytes: Vec<u8>, ratio_holds: bool, now: Instant) -> Admitted {
        let id = (chunk.actor.clone(), chunk.life, chunk.seq);
        if self.ids.contains(&id) {
            return Admitted::AlreadyHeld;
        }
        if !ratio_holds && !self.holds(&chunk.actor) {
            let Some(rates) = &mut self.rates else { return Admitted::Store(chunk, bytes) };
            if rates.take(&chunk.actor, chunk.len(), now) {
                return Admitted::Store(chunk, bytes);
            }
            self.rate_held += 1;
            if rates.warned.insert(chunk.actor.clone()) {
                warn!(
                    actor = chunk.actor,
                    max_actor_rate = rates.per_sec,
                    "an actor sends faster than replay.max_actor_rate: its chunks wait"
                );
            }
        }
        let (_, actor_bytes) = self.by_actor.get(&chunk.actor).copied().unwrap_or_default();
        let over = |held: usize, limit: usize| held > 0 && held + bytes.len() > limit;
        if over(actor_bytes, HELD_BYTES_PER_ACTOR) || over(self.held_bytes, HELD_BYTES) {
            self.turned_away += 1;
            if self.turned_away.is_power_of_two() {
                warn!(actor = chunk.actor, turned_away = self.turned_away, "too many chunks wait: turning chunks away");
            }
            return Admitted::TurnedAway;
        }
        let entry = self.by_actor.entry(chunk.actor.clone()).or_default();
        (entry.0, entry.1) = (entry.0 + 1, entry.1 + bytes.len());
        self.held_bytes += bytes.len();
        self.ids.insert(id);
        self.held.push_back((chunk, bytes));
        Admitted::Held
    }

    /// The oldest held chunk whose actor's rate lets it be stored now, taken out; the
    /// caller asks only while the ratio allows storing.
    pub fn release(&mut self, now: Instant) -> Option<(TransitionChunk, Vec<u8>)> {
        let mut passed: HashSet<&str> = HashSet::new();
        let mut found = None;
        for (i, (chunk, _)) in self.held.iter().enumerate() {
            // An actor whose oldest held chunk must wait waits with all of its chunks.
            if passed.contains(chunk.actor.as_str()) {
                continue;
            }
            let allowed = self.rates.as_mut().is_none_or(|rates| rates.take(&chunk.actor, chunk.len(), now));
            if allowed {
                found = Some(i);
                break;
            }
            passed.insert(&chunk.actor);
        }
        let (chunk, bytes) = self.held.remove(found?)?;
        self.ids.remove(&(chunk.actor.clone(), chunk.life, chunk.seq));
        self.held_bytes -= bytes.len();
        let entry = self.by_actor.get_mut(&chunk.actor).expect("counted when held");
        (entry.0, entry.1) = (entry.0 - 1, entry.1 - bytes.len());
        if entry.0 == 0 {
            self.by_actor.remove(&chunk.actor);
        }
        Some((chunk, bytes))
    }
}

/// A token bucket per actor id, refilled at `per_sec` transitions a second up to a
/// second's worth (or one chunk, if larger).
struct ActorRates {
    per_sec: f64,
    buckets: HashMap<String, (f64, Instant)>,
    /// Actors already warned about.
    warned: HashSet<String>,
}

impl ActorRates {
    fn new(per_sec: f64) -> Self {
        Self { per_sec, buckets: HashMap::new(), warned: HashSet::new() }
    }

    /// Takes `transitions` tokens from `actor`'s bucket if it has them.
    fn take(&mut self, actor: &str, transitions: usize, now: Instant) -> bool {
        let (per_sec, want) = (self.per_sec, transitions as f64);
        let capacity = per_sec.max(want);
        let (tokens, at) = self.buckets.entry(actor.to_string()).or_insert((capacity, now));
        *tokens = (*tokens + now.saturating_duration_since(*at).as_secs_f64() * per_sec).min(capacity);
        *at = now;
        if *tokens >= want {
            *tokens -= want;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    fn chunk(actor: &str, seq: u64, transitions: usize) -> (TransitionChunk, Vec<u8>) {
        let mut chunk = TransitionChunk::empty(actor, 0, 0, 3, 1);
        chunk.seq = seq;
        chunk.reward = vec![0.0; transitions];
        (chunk, vec![0; 100])
    }

    fn admit(admission: &mut Admission, actor: &str, seq: u64, now: Instant) -> &'static str {
        let (chunk, bytes) = chunk(actor, seq, 50);
        match admission.admit(chunk, bytes, false, now) {
            Admitted::Store(..) => "stored",
            Admitted::Held => "held",
            Admitted::AlreadyHeld => "already held",
            Admitted::TurnedAway => "turned away",
        }
    }

    #[test]
    fn an_actor_past_its_rate_waits_and_the_others_do_not() {
        let start = Instant::now();
        let mut admission = Admission::new(100.0);
        // A second's worth at once, then the flood waits.
        assert_eq!(admit(&mut admission, "flood", 0, start), "stored");
        assert_eq!(admit(&mut admission, "flood", 1, start), "stored");
        assert_eq!(admit(&mut admission, "flood", 2, start), "held");
        assert_eq!(admit(&mut admission, "flood", 2, start), "already held");
        assert_eq!(admit(&mut admission, "flood", 3, start), "held", "behind its held chunk");
        assert_eq!(admit(&mut admission, "calm", 0, start), "stored", "another actor has its own rate");
        assert!(admission.holds("flood") && !admission.holds("calm"));
        assert_eq!(admission.rate_held, 1);
        // Half a second refills one chunk: the flood's oldest goes first, then it waits again.
        let later = start + Duration::from_millis(500);
        assert_eq!(admission.release(later).map(|(c, _)| c.seq), Some(2));
        assert!(admission.release(later).is_none());
        assert_eq!(admission.release(later + Duration::from_millis(500)).map(|(c, _)| c.seq), Some(3));
        assert!(admission.is_empty() && !admission.holds("flood"));
    }

    #[test]
    fn held_chunks_are_bounded_per_actor_and_in_all() {
        let now = Instant::now();
        let mut admission = Admission::new(0.0);
        let big = |actor: &str, seq: u64| {
            let (chunk, _) = chunk(actor, seq, 50);
            (chunk, vec![0u8; HELD_BYTES_PER_ACTOR / 2])
        };
        let verdicts: Vec<bool> = (0..3)
            .map(|seq| {
                let (chunk, bytes) = big("flood", seq);
                matches!(admission.admit(chunk, bytes, true, now), Admitted::Held)
            })
            .collect();
        assert_eq!(verdicts, [true, true, false], "the third would pass the actor's bound");
        assert_eq!(admission.turned_away, 1);
        let (chunk, bytes) = big("calm", 0);
        assert!(matches!(admission.admit(chunk, bytes, true, now), Admitted::Held), "another actor's bound is its own");
        assert!(admission.release(now).is_some(), "without a rate, the oldest goes as soon as the ratio allows");
    }
}
