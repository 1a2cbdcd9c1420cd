//! Every stored slot's batch row, compared with a window recomputed from a plain list of the
//! episodes that were inserted: random episode lengths (1 included), random interleavings of
//! several producers inserting chunks of steps, rings smaller than the data (wrapping several
//! times), `l` in `0..=6`, and episodes that end terminated, truncated, by a lost producer, or
//! not at all. Chunks of several steps put windows in consecutive slots (the store's block-copy
//! path); chunks of one step scatter them (its step-by-step path).

use proptest::prelude::*;
use recall_replay::{Batch, EpisodeEnd, EpisodeStore, Transition};

const O: usize = 3;
const A: usize = 2;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ending {
    Terminated,
    Truncated,
    /// Still running when the checks happen.
    Open,
    /// Its producer died after the last step: `truncate_episode` closes it at the end.
    ProducerLost,
}

#[derive(Debug, Clone)]
struct Scenario {
    capacity: usize,
    l: usize,
    /// Length and ending of each episode.
    episodes: Vec<(u32, Ending)>,
    /// Which producer inserts next (an index into the episodes not yet fully inserted) and
    /// how many of its steps it sends at once.
    chunks: Vec<(usize, u32)>,
}

fn scenario() -> impl Strategy<Value = Scenario> {
    let ending =
        prop_oneof![Just(Ending::Terminated), Just(Ending::Truncated), Just(Ending::Open), Just(Ending::ProducerLost)];
    (
        1..=48usize,
        0..=6usize,
        prop::collection::vec((1..=15u32, ending), 1..=6),
        prop::collection::vec((0..6usize, 1..=8u32), 90),
    )
        .prop_map(|(capacity, l, episodes, chunks)| Scenario { capacity, l, episodes, chunks })
}

/// The producer's key for episode `e`: distinct per episode, unrelated to insertion order.
fn key(e: usize) -> u64 {
    e as u64 * 7919 + 3
}

/// `o_t` of episode `e`: values that name their episode, step and entry.
fn obs(e: usize, t: u32) -> Vec<f32> {
    (0..O).map(|j| (e * 1000) as f32 + t as f32 + j as f32 * 0.125).collect()
}

fn act(e: usize, t: u32) -> Vec<f32> {
    (0..A).map(|j| (e * 1000) as f32 + t as f32 + 0.5 + j as f32 * 0.125).collect()
}

/// The expected `[L, O]`, `[L, A]` and length of a window over steps `steps` of episode `e`.
fn window(e: usize, steps: std::ops::Range<u32>, w: usize) -> (Vec<f32>, Vec<f32>, u32) {
    let len = steps.len() as u32;
    let mut o: Vec<f32> = steps.clone().flat_map(|t| obs(e, t)).collect();
    let mut a: Vec<f32> = steps.flat_map(|t| act(e, t)).collect();
    o.resize(w * O, 0.0);
    a.resize(w * A, 0.0);
    (o, a, len)
}

/// Inserts the scenario and returns the store with the insertion log `(episode, step)`.
fn run(s: &Scenario) -> (EpisodeStore, Vec<(usize, u32)>) {
    let mut store = EpisodeStore::new(s.capacity, O, A).unwrap();
    let mut next = vec![0u32; s.episodes.len()];
    let mut log = Vec::new();
    for &(pick, chunk) in &s.chunks {
        let running: Vec<usize> = (0..s.episodes.len()).filter(|&e| next[e] < s.episodes[e].0).collect();
        let Some(&e) = running.get(pick % running.len().max(1)) else { break };
        let (len, ending) = s.episodes[e];
        for t in next[e]..len.min(next[e] + chunk) {
            let last = t + 1 == len;
            let (o, a, o2) = (obs(e, t), act(e, t), obs(e, t + 1));
            let transition = Transition {
                obs: &o,
                act: &a,
                reward: -(t as f32),
                next_obs: &o2,
                terminated: last && ending == Ending::Terminated,
                truncated: last && ending == Ending::Truncated,
            };
            store.insert(key(e), &transition).unwrap();
            log.push((e, t));
            next[e] = t + 1;
        }
    }
    (store, log)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn every_slot_matches_the_model(s in scenario()) {
        let (mut store, log) = run(&s);
        let (n, cap, l, w) = (log.len(), s.capacity, s.l, s.l.max(1));
        prop_assert_eq!(store.len(), n.min(cap));
        prop_assert_eq!(store.inserted_total(), n as u64);

        // The ring keeps the last `cap` inserts; within an episode those are a suffix of steps.
        let first_kept = n.saturating_sub(cap);
        let first_kept_step = |e: usize| log[first_kept..].iter().filter(|&&(x, _)| x == e).map(|&(_, t)| t).min();

        for (e, &(len, ending)) in s.episodes.iter().enumerate() {
            if ending == Ending::ProducerLost {
                let last_kept = log[first_kept..].contains(&(e, len - 1));
                prop_assert_eq!(store.truncate_episode(key(e)), last_kept, "episode {}", e);
            }
        }

        let mut owner = vec![usize::MAX; cap];
        for (i, _) in log.iter().enumerate() {
            owner[i % cap] = i;
        }
        let mut batch = Batch::new(2, l, O, A);
        for slot in 0..store.len() {
            let (e, t) = log[owner[slot]];
            let (len, ending) = s.episodes[e];
            let kept = first_kept_step(e).unwrap();
            // Dirty the row first, so stale padding would show.
            batch = Batch { hist_obs: vec![9.0; batch.hist_obs.len()], next_hist_act: vec![9.0; batch.next_hist_act.len()], ..batch };
            let r = slot % 2;
            store.fill_row(slot, r, l, &mut batch).unwrap();

            prop_assert_eq!(&batch.obs[r * O..][..O], &obs(e, t)[..]);
            prop_assert_eq!(&batch.act[r * A..][..A], &act(e, t)[..]);
            prop_assert_eq!(batch.rew[r], -(t as f32));
            prop_assert_eq!(&batch.next_obs[r * O..][..O], &obs(e, t + 1)[..]);
            let last = t + 1 == len;
            let terminal = last && ending == Ending::Terminated;
            prop_assert_eq!(batch.terminated[r], if terminal { 1.0 } else { 0.0 });
            let end = match ending {
                Ending::Terminated if last => Some(EpisodeEnd::Terminated),
                Ending::Truncated | Ending::ProducerLost if last => Some(EpisodeEnd::Truncated),
                _ => None,
            };
            prop_assert_eq!(store.episode_end(slot), end);

            let (hist, next_hist) = if l == 0 {
                (window(e, 0..0, w), window(e, 0..0, w))
            } else {
                let l = l as u32;
                (window(e, t.saturating_sub(l).max(kept)..t, w), window(e, (t + 1).saturating_sub(l).max(kept)..t + 1, w))
            };
            let got = (batch.hist_obs[r * w * O..][..w * O].to_vec(), batch.hist_act[r * w * A..][..w * A].to_vec(), batch.hist_len[r]);
            prop_assert_eq!(got, hist, "h_t of episode {} step {} in slot {}", e, t, slot);
            let got = (
                batch.next_hist_obs[r * w * O..][..w * O].to_vec(),
                batch.next_hist_act[r * w * A..][..w * A].to_vec(),
                batch.next_hist_len[r],
            );
            prop_assert_eq!(got, next_hist, "h_(t+1) of episode {} step {} in slot {}", e, t, slot);
        }
    }
}
