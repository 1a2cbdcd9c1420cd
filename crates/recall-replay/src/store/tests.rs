//! Hand-written cases for the episode store: the edges of a window (first step, `l = 0`, the
//! ring's write position, episode boundaries), producer loss, rejected inputs and sampling.
//! The randomised comparison against a plain model lives in `tests/windows_match_model.rs`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;

const O: usize = 2;
const A: usize = 1;

/// `o_t` of producer key `e`: values that name their episode and step.
fn obs(e: u64, t: u32) -> [f32; O] {
    let base = (e * 1000 + u64::from(t)) as f32;
    [base, base + 0.25]
}

fn act(e: u64, t: u32) -> [f32; A] {
    [(e * 1000 + u64::from(t)) as f32 + 0.5]
}

/// Inserts step `t` of key `e` with the given ending.
fn put(store: &mut EpisodeStore, e: u64, t: u32, terminated: bool, truncated: bool) {
    let (o, a, o2) = (obs(e, t), act(e, t), obs(e, t + 1));
    let transition = Transition { obs: &o, act: &a, reward: t as f32, next_obs: &o2, terminated, truncated };
    store.insert(e, &transition).unwrap();
}

/// Inserts steps `0..steps` of key `e`, the last one with the given ending.
fn put_episode(store: &mut EpisodeStore, e: u64, steps: u32, terminated: bool, truncated: bool) {
    for t in 0..steps {
        let last = t + 1 == steps;
        put(store, e, t, last && terminated, last && truncated);
    }
}

/// A batch of one row filled with garbage, so padding that is not rewritten shows.
fn dirty_batch(l: usize) -> Batch {
    let mut batch = Batch::new(1, l, O, A);
    for buf in [&mut batch.hist_obs, &mut batch.hist_act, &mut batch.next_hist_obs, &mut batch.next_hist_act] {
        buf.fill(7.0);
    }
    batch.hist_len[0] = 99;
    batch.next_hist_len[0] = 99;
    batch
}

/// Row 0 of `slot` with history length `l`.
fn row(store: &EpisodeStore, slot: usize, l: usize) -> Batch {
    let mut batch = dirty_batch(l);
    store.fill_row(slot, 0, l, &mut batch).unwrap();
    batch
}

/// The expected history row for steps `steps` of key `e` in a window of `w`.
fn window(e: u64, steps: std::ops::Range<u32>, w: usize) -> (Vec<f32>, Vec<f32>, u32) {
    let len = steps.len();
    let mut o: Vec<f32> = steps.clone().flat_map(|t| obs(e, t)).collect();
    let mut a: Vec<f32> = steps.flat_map(|t| act(e, t)).collect();
    o.resize(w * O, 0.0);
    a.resize(w * A, 0.0);
    (o, a, len as u32)
}

fn hist(batch: &Batch) -> (Vec<f32>, Vec<f32>, u32) {
    (batch.hist_obs.clone(), batch.hist_act.clone(), batch.hist_len[0])
}

fn next_hist(batch: &Batch) -> (Vec<f32>, Vec<f32>, u32) {
    (batch.next_hist_obs.clone(), batch.next_hist_act.clone(), batch.next_hist_len[0])
}

#[test]
fn first_step_has_an_empty_history_and_itself_as_next_history() {
    let mut store = EpisodeStore::new(16, O, A).unwrap();
    put(&mut store, 7, 0, false, false);
    let batch = row(&store, 0, 3);
    assert_eq!(hist(&batch), window(7, 0..0, 3));
    assert_eq!(next_hist(&batch), window(7, 0..1, 3), "h_1 = (o_0, a_0), length 1");
    assert_eq!(batch.obs, obs(7, 0));
    assert_eq!(batch.act, act(7, 0));
    assert_eq!(batch.next_obs, obs(7, 1));
    assert_eq!(batch.rew, [0.0]);
}

#[test]
fn middle_steps_see_the_previous_l_pairs_oldest_first() {
    let mut store = EpisodeStore::new(16, O, A).unwrap();
    put_episode(&mut store, 1, 6, true, false);
    let batch = row(&store, 4, 3);
    assert_eq!(hist(&batch), window(1, 1..4, 3));
    assert_eq!(next_hist(&batch), window(1, 2..5, 3));
    let batch = row(&store, 2, 3);
    assert_eq!(hist(&batch), window(1, 0..2, 3), "two real steps, one zero step of padding");
    assert_eq!(next_hist(&batch), window(1, 0..3, 3));
}

#[test]
fn zero_history_length_gives_one_zero_step_of_length_zero() {
    let mut store = EpisodeStore::new(16, O, A).unwrap();
    put_episode(&mut store, 1, 4, false, true);
    for slot in 0..4 {
        let batch = row(&store, slot, 0);
        assert_eq!(hist(&batch), (vec![0.0; O], vec![0.0; A], 0));
        assert_eq!(next_hist(&batch), (vec![0.0; O], vec![0.0; A], 0));
    }
}

#[test]
fn the_ring_cuts_a_window_at_the_write_position() {
    // Six steps in four slots: slots hold steps 4, 5, 2, 3.
    let mut store = EpisodeStore::new(4, O, A).unwrap();
    put_episode(&mut store, 1, 6, true, false);
    assert_eq!((store.len(), store.inserted_total()), (4, 6));
    let batch = row(&store, 2, 3);
    assert_eq!(batch.obs, obs(1, 2));
    assert_eq!(hist(&batch), window(1, 0..0, 3), "step 1 was overwritten by step 5");
    assert_eq!(next_hist(&batch), window(1, 2..3, 3));
    let batch = row(&store, 1, 5);
    assert_eq!(hist(&batch), window(1, 2..5, 5), "steps 0 and 1 are gone, so three of five");
    assert_eq!(next_hist(&batch), window(1, 2..6, 5));
}

#[test]
fn a_one_slot_ring_never_links_a_step_to_itself() {
    let mut store = EpisodeStore::new(1, O, A).unwrap();
    put_episode(&mut store, 1, 3, false, false);
    let batch = row(&store, 0, 2);
    assert_eq!(batch.obs, obs(1, 2));
    assert_eq!(hist(&batch), window(1, 0..0, 2));
    assert_eq!(next_hist(&batch), window(1, 2..3, 2));
}

#[test]
fn interleaved_episodes_keep_their_own_chains() {
    let mut store = EpisodeStore::new(16, O, A).unwrap();
    for t in 0..4 {
        put(&mut store, 1, t, false, false);
        put(&mut store, 2, t, false, false);
    }
    // Slot 7 holds step 3 of key 2; its steps sit in slots 1, 3, 5, 7.
    let batch = row(&store, 7, 2);
    assert_eq!(batch.obs, obs(2, 3));
    assert_eq!(hist(&batch), window(2, 1..3, 2));
    assert_eq!(next_hist(&batch), window(2, 2..4, 2));
}

#[test]
fn windows_never_cross_an_episode_boundary_of_either_kind() {
    for (terminated, truncated) in [(true, false), (false, true)] {
        let mut store = EpisodeStore::new(16, O, A).unwrap();
        put_episode(&mut store, 3, 3, terminated, truncated);
        // The key is free again: its next insert opens a new episode at step 0.
        put(&mut store, 3, 0, false, false);
        let batch = row(&store, 3, 4);
        assert_eq!(hist(&batch), window(3, 0..0, 4));
        assert_eq!(next_hist(&batch), window(3, 0..1, 4));
    }
}

#[test]
fn only_a_true_terminal_sets_terminated() {
    let mut store = EpisodeStore::new(16, O, A).unwrap();
    put_episode(&mut store, 1, 2, true, false);
    put_episode(&mut store, 2, 2, false, true);
    let ends: Vec<_> = (0..4).map(|slot| store.episode_end(slot)).collect();
    assert_eq!(ends, [None, Some(EpisodeEnd::Terminated), None, Some(EpisodeEnd::Truncated)]);
    let terminated: Vec<_> = (0..4).map(|slot| row(&store, slot, 1).terminated[0]).collect();
    assert_eq!(terminated, [0.0, 1.0, 0.0, 0.0]);
    assert_eq!(store.episode_end(4), None, "slot 4 holds nothing");
}

#[test]
fn truncate_episode_marks_the_last_step_and_closes_the_key() {
    let mut store = EpisodeStore::new(16, O, A).unwrap();
    put_episode(&mut store, 5, 3, false, false);
    assert!(store.truncate_episode(5));
    assert_eq!(store.episode_end(2), Some(EpisodeEnd::Truncated));
    assert_eq!(row(&store, 2, 1).terminated, [0.0], "a lost producer is not a terminal");
    assert!(!store.truncate_episode(5), "already closed");
    assert!(!store.truncate_episode(6), "never opened");
    put(&mut store, 5, 0, false, false);
    assert_eq!(hist(&row(&store, 3, 2)), window(5, 0..0, 2), "the key opened a new episode");
}

#[test]
fn truncate_episode_of_an_overwritten_episode_marks_nothing() {
    let mut store = EpisodeStore::new(2, O, A).unwrap();
    put(&mut store, 1, 0, false, false);
    put_episode(&mut store, 2, 2, false, false);
    assert!(!store.truncate_episode(1));
    assert_eq!((store.episode_end(0), store.episode_end(1)), (None, None));
    assert!(store.truncate_episode(2));
}

#[test]
fn rejected_inputs_store_nothing() {
    let mut store = EpisodeStore::new(4, O, A).unwrap();
    put(&mut store, 1, 0, false, false);
    let (o, a, o2) = (obs(1, 1), act(1, 1), obs(1, 2));
    let good = Transition { obs: &o, act: &a, reward: 1.0, next_obs: &o2, terminated: false, truncated: false };
    let cases = [
        (Transition { obs: &o[..1], ..good }, StoreError::WrongLength { field: "obs", expected: 2, actual: 1 }),
        (Transition { act: &[], ..good }, StoreError::WrongLength { field: "act", expected: 1, actual: 0 }),
        (
            Transition { next_obs: &[0.0; 3], ..good },
            StoreError::WrongLength { field: "next_obs", expected: 2, actual: 3 },
        ),
        (
            Transition { next_obs: &[0.0, f32::INFINITY], ..good },
            StoreError::NonFinite { field: "next_obs", index: 1, value: f32::INFINITY },
        ),
        (
            Transition { act: &[f32::NEG_INFINITY], ..good },
            StoreError::NonFinite { field: "act", index: 0, value: f32::NEG_INFINITY },
        ),
    ];
    for (bad, expected) in cases {
        assert_eq!(store.insert(1, &bad), Err(expected));
    }
    let nan_obs = Transition { obs: &[f32::NAN, 0.0], ..good };
    assert!(matches!(store.insert(1, &nan_obs), Err(StoreError::NonFinite { field: "obs", index: 0, .. })));
    let nan_reward = Transition { reward: f32::NAN, ..good };
    assert!(matches!(store.insert(1, &nan_reward), Err(StoreError::NonFiniteReward { .. })));

    assert_eq!((store.len(), store.inserted_total()), (1, 1));
    // The episode goes on as if the rejected steps had never been offered.
    store.insert(1, &good).unwrap();
    let batch = row(&store, 1, 2);
    assert_eq!(hist(&batch), window(1, 0..1, 2));
    assert_eq!(next_hist(&batch), window(1, 0..2, 2));
}

#[test]
fn new_rejects_empty_shapes() {
    assert_eq!(EpisodeStore::new(0, O, A).unwrap_err(), StoreError::ZeroCapacity);
    assert_eq!(EpisodeStore::new(4, 0, A).unwrap_err(), StoreError::ZeroDim { field: "obs_dim" });
    assert_eq!(EpisodeStore::new(4, O, 0).unwrap_err(), StoreError::ZeroDim { field: "act_dim" });
    let too_large = EpisodeStore::MAX_CAPACITY + 1;
    assert!(matches!(EpisodeStore::new(too_large, O, A), Err(StoreError::CapacityTooLarge { .. })));
}

#[test]
fn sample_rejects_an_empty_store_and_a_misshapen_batch() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut store = EpisodeStore::new(4, O, A).unwrap();
    let mut batch = Batch::new(3, 2, O, A);
    assert_eq!(store.sample(&mut rng, 2, &mut batch), Err(SampleError::EmptyStore));
    put(&mut store, 1, 0, false, false);
    assert_eq!(
        store.sample(&mut rng, 2, &mut Batch::new(3, 2, O + 1, A)),
        Err(SampleError::DimMismatch { field: "obs_dim", batch: 3, store: 2 })
    );
    assert_eq!(
        store.sample(&mut rng, 2, &mut Batch::new(3, 2, O, A + 1)),
        Err(SampleError::DimMismatch { field: "act_dim", batch: 2, store: 1 })
    );
    assert_eq!(
        store.sample(&mut rng, 5, &mut batch),
        Err(SampleError::HistoryLengthMismatch { requested: 5, batch: 2 })
    );
    batch.hist_len.pop();
    assert_eq!(
        store.sample(&mut rng, 2, &mut batch),
        Err(SampleError::BufferMisfit { field: "hist_len", expected: 3, actual: 2 })
    );
}

#[test]
fn fill_row_rejects_slots_and_rows_outside() {
    let mut store = EpisodeStore::new(4, O, A).unwrap();
    put(&mut store, 1, 0, false, false);
    let mut batch = Batch::new(2, 1, O, A);
    assert_eq!(store.fill_row(1, 0, 1, &mut batch), Err(SampleError::SlotOutOfRange { slot: 1, len: 1 }));
    assert_eq!(store.fill_row(0, 2, 1, &mut batch), Err(SampleError::RowOutOfRange { row: 2, batch_size: 2 }));
    assert_eq!(store.fill_row(0, 1, 1, &mut batch), Ok(()));
}

/// A store of four interleaved episodes, some wrapped away, to sample from.
fn mixed_store() -> EpisodeStore {
    let mut store = EpisodeStore::new(20, O, A).unwrap();
    for t in 0..9 {
        put(&mut store, 1, t, false, t == 8);
        put(&mut store, 2, t, t == 4, false);
        if t < 6 {
            put(&mut store, 3, t, false, false);
        }
    }
    store
}

#[test]
fn sample_with_a_fixed_seed_is_deterministic() {
    let store = mixed_store();
    let draw = |seed| {
        let mut batch = Batch::new(32, 3, O, A);
        store.sample(&mut ChaCha8Rng::seed_from_u64(seed), 3, &mut batch).unwrap();
        batch
    };
    assert_eq!(draw(11), draw(11));
    assert_ne!(draw(11), draw(12), "another seed draws other slots");
}

#[test]
fn every_sampled_row_is_the_fill_of_one_stored_slot() {
    let store = mixed_store();
    let mut batch = Batch::new(64, 3, O, A);
    store.sample(&mut ChaCha8Rng::seed_from_u64(3), 3, &mut batch).unwrap();
    for r in 0..batch.batch_size {
        let one = Batch {
            batch_size: 1,
            obs: batch.obs[r * O..][..O].to_vec(),
            act: batch.act[r * A..][..A].to_vec(),
            rew: vec![batch.rew[r]],
            next_obs: batch.next_obs[r * O..][..O].to_vec(),
            terminated: vec![batch.terminated[r]],
            hist_obs: batch.hist_obs[r * 3 * O..][..3 * O].to_vec(),
            hist_act: batch.hist_act[r * 3 * A..][..3 * A].to_vec(),
            hist_len: vec![batch.hist_len[r]],
            next_hist_obs: batch.next_hist_obs[r * 3 * O..][..3 * O].to_vec(),
            next_hist_act: batch.next_hist_act[r * 3 * A..][..3 * A].to_vec(),
            next_hist_len: vec![batch.next_hist_len[r]],
            ..Batch::new(1, 3, O, A)
        };
        assert!((0..store.len()).any(|slot| row(&store, slot, 3) == one), "row {r} matches no slot");
    }
}

#[test]
fn sample_draws_slots_uniformly() {
    // 100 000 draws over 10 slots: each count is Binomial(1e5, 0.1), standard deviation about
    // 95, so a 5 % margin (500) is more than five deviations.
    let mut store = EpisodeStore::new(10, O, A).unwrap();
    put_episode(&mut store, 1, 10, true, false);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut batch = Batch::new(100, 0, O, A);
    let mut counts = [0u32; 10];
    for _ in 0..1000 {
        store.sample(&mut rng, 0, &mut batch).unwrap();
        for &o in batch.obs.iter().step_by(O) {
            counts[(o - 1000.0) as usize] += 1;
        }
    }
    for count in counts {
        assert!((9_500..=10_500).contains(&count), "counts {counts:?}");
    }
}

#[test]
fn the_open_episode_map_forgets_overwritten_episodes() {
    let mut store = EpisodeStore::new(8, O, A).unwrap();
    for e in 0..5000 {
        put(&mut store, e, 0, false, false);
    }
    assert!(store.open.len() <= MIN_PRUNE_AT + 1, "{} open entries", store.open.len());
    // Continuing a forgotten episode cuts its window exactly where the ring did.
    put(&mut store, 0, 1, false, false);
    let batch = row(&store, 5000 % 8, 2);
    assert_eq!(batch.obs, obs(0, 1));
    assert_eq!(hist(&batch), window(0, 0..0, 2));
    assert_eq!(next_hist(&batch), window(0, 1..2, 2));
}

#[test]
fn memory_bytes_counts_every_per_slot_array() {
    let store = EpisodeStore::new(10, O, A).unwrap();
    // Floats: obs 2 + act 1 + rew 1 + next_obs 2 = 6 per slot; 1 byte of ends; a 16-byte link.
    assert_eq!(store.memory_bytes(), 10 * (6 * 4 + 1 + 16));
}
