//! Agent-level tests: the TD target on a hand-computable network, the DC/TPS/delay switches,
//! non-finite batches, determinism, checkpoints and snapshots.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_config::{Algorithm, RunConfig};
use recall_env::ActionBounds;
use recall_nn::Params;
use recall_replay::Batch;

use crate::{Agent, Policy, UpdateReport};

const O: usize = 3;
const A: usize = 2;
const B: usize = 8;

fn config(algo: Algorithm, history_length: usize) -> RunConfig {
    let mut c = RunConfig { seed: 5, ..RunConfig::default() };
    c.algo.name = algo;
    c.algo.history_length = history_length;
    c.algo.batch_size = B;
    c.network.memory_pre = vec![8];
    c.network.memory_size = 6;
    c.network.current = vec![5];
    c.network.integrate = vec![7, 4];
    c.network.mlp = vec![9, 5];
    c
}

fn bounds() -> ActionBounds {
    ActionBounds { low: vec![-1.0, -2.0], high: vec![1.0, 2.0] }
}

fn agent(config: &RunConfig) -> Agent {
    Agent::new(config, O, A, &bounds()).unwrap()
}

/// A batch of random transitions with random history lengths, padding zero.
fn batch(seed: u64, history_length: usize) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut batch = Batch::new(B, history_length, O, A);
    let window = batch.window();
    for buf in [&mut batch.obs, &mut batch.act, &mut batch.next_obs, &mut batch.hist_obs, &mut batch.hist_act] {
        buf.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    for buf in [&mut batch.next_hist_obs, &mut batch.next_hist_act] {
        buf.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    batch.rew.iter_mut().for_each(|r| *r = rng.random_range(-1.0..1.0));
    batch.terminated.iter_mut().for_each(|d| *d = if rng.random_bool(0.2) { 1.0 } else { 0.0 });
    for b in 0..B {
        let len = rng.random_range(0..=history_length) as u32;
        batch.hist_len[b] = len;
        batch.next_hist_len[b] = (len + 1).min(history_length as u32);
    }
    for (obs, act, lens) in [
        (&mut batch.hist_obs, &mut batch.hist_act, &batch.hist_len),
        (&mut batch.next_hist_obs, &mut batch.next_hist_act, &batch.next_hist_len),
    ] {
        for (b, &len) in lens.iter().enumerate() {
            for t in len as usize..window {
                obs[(b * window + t) * O..][..O].fill(0.0);
                act[(b * window + t) * A..][..A].fill(0.0);
            }
        }
    }
    batch
}

fn values(params: &[&Params]) -> Vec<Vec<f32>> {
    params.iter().flat_map(|p| p.iter()).map(|(_, v)| v.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect()
}

/// Sets the named parameter in every network of `agent` that has it (trained and target).
fn set(agent: &Agent, name: &str, value: &[f32]) {
    let mut found = false;
    for params in agent.all_params() {
        for (n, var) in params.iter() {
            if n == name {
                let t = candle_core::Tensor::from_slice(value, var.shape(), var.device()).unwrap();
                var.set(&t).unwrap();
                found = true;
            }
        }
    }
    assert!(found, "no parameter `{name}`");
}

/// A TD3 agent whose networks have no hidden layers and are set by hand:
/// `mu(o) = squash(atanh(0.5), atanh(-0.5)) = (0.5, -1.0)` in the bounds `[-1, 1] × [-2, 2]`,
/// `Q_1(o, a) = 2 a_0 + a_1 + 1`, `Q_2(o, a) = a_0 - a_1` (no dependence on `o`).
fn hand_set_td3(double_critic: bool, target_smoothing: bool) -> Agent {
    let mut c = config(Algorithm::Td3, 0);
    c.network.mlp = vec![];
    c.algo.double_critic = double_critic;
    c.algo.target_smoothing = target_smoothing;
    c.algo.gamma = 0.5;
    let agent = agent(&c);
    set(&agent, "actor.mlp.out.weight", &[0.0; A * O]);
    set(&agent, "actor.mlp.out.bias", &[0.5f32.atanh(), (-0.5f32).atanh()]);
    set(&agent, "critic1.mlp.out.weight", &[0.0, 0.0, 0.0, 2.0, 1.0]);
    set(&agent, "critic1.mlp.out.bias", &[1.0]);
    if double_critic {
        set(&agent, "critic2.mlp.out.weight", &[0.0, 0.0, 0.0, 1.0, -1.0]);
        set(&agent, "critic2.mlp.out.bias", &[0.0]);
    }
    agent
}

fn target_of(agent: &Agent, batch: &Batch, rng: &mut ChaCha8Rng) -> Vec<f32> {
    agent.td3_target(batch, rng).unwrap()
}

/// a~ = (0.5, -1.0): Q_1 = 2·0.5 - 1 + 1 = 1, Q_2 = 0.5 + 1 = 1.5, so min = 1 and with one
/// critic Q_1 = 1 as well; γ = 0.5: y = r + 0.5 (1 - d) · 1.
#[test]
fn the_td3_target_matches_hand_computed_values() {
    let mut b = batch(1, 0);
    b.rew = vec![1.0, -2.0, 0.5, 0.0, 3.0, 1.0, 0.0, -1.0];
    b.terminated = vec![0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let expected: Vec<f32> = b.rew.iter().zip(&b.terminated).map(|(r, d)| r + 0.5 * (1.0 - d) * 1.0).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    assert_eq!(target_of(&hand_set_td3(true, false), &b, &mut rng), expected);
    assert_eq!(target_of(&hand_set_td3(false, false), &b, &mut rng), expected);
}

/// With the target action pushed to the upper corner a~ = (1, 2) and the critic biases moved
/// to -1 and 1: Q_1 = 2 + 2 - 1 = 3, Q_2 = 1 - 2 + 1 = 0. With r = 0 and γ = 0.5 the clipped
/// double-Q target is 0.5 · min(3, 0) = 0; a single critic gives 0.5 · 3 = 1.5.
#[test]
fn double_critic_takes_the_minimum_and_a_single_critic_does_not() {
    let mut b = batch(2, 0);
    b.rew = vec![0.0; B];
    b.terminated = vec![0.0; B];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for (double, expected) in [(true, 0.0), (false, 1.5)] {
        let agent = hand_set_td3(double, false);
        set(&agent, "actor.mlp.out.bias", &[20.0, 20.0]);
        set(&agent, "critic1.mlp.out.bias", &[-1.0]);
        if double {
            set(&agent, "critic2.mlp.out.bias", &[1.0]);
        }
        let y = agent.td3_target(&b, &mut rng).unwrap();
        assert!(y.iter().all(|&v| (v - expected).abs() < 1e-5), "double_critic = {double}: {y:?}");
    }
}

/// Target smoothing perturbs a~ by clipped noise: the target changes, by at most
/// γ · |∂Q_1/∂a|₁ · noise_clip, and is reproducible from the generator.
#[test]
fn target_smoothing_adds_clipped_noise_and_only_then() {
    let mut b = batch(3, 0);
    b.terminated = vec![0.0; B];
    let plain = target_of(&hand_set_td3(false, false), &b, &mut ChaCha8Rng::seed_from_u64(9));
    let smoothed = hand_set_td3(false, true);
    let noisy = target_of(&smoothed, &b, &mut ChaCha8Rng::seed_from_u64(9));
    assert_eq!(noisy, target_of(&smoothed, &b, &mut ChaCha8Rng::seed_from_u64(9)));
    assert_ne!(noisy, plain);
    let bound = 0.5 * (2.0 + 1.0) * 0.5 + 1e-5;
    assert!(noisy.iter().zip(&plain).all(|(n, p)| (n - p).abs() <= bound), "{noisy:?} vs {plain:?}");
    // Without smoothing the generator is not touched.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    target_of(&hand_set_td3(true, false), &b, &mut rng);
    assert_eq!(rng.random::<u64>(), ChaCha8Rng::seed_from_u64(9).random::<u64>());
}

#[test]
fn the_actor_and_targets_step_every_policy_delay_th_update() {
    for (delay, moved_after) in [(2usize, [false, true, false, true]), (1, [true, true, true, true])] {
        let mut c = config(Algorithm::LstmTd3, 3);
        c.algo.policy_delay = delay;
        let mut agent = agent(&c);
        let (actor, actor_targ, critic1_targ) = {
            let all = agent.all_params();
            (all[0].clone(), all[1].clone(), all[3].clone())
        };
        for (k, moved) in moved_after.into_iter().enumerate() {
            let before = values(&[&actor, &actor_targ, &critic1_targ]);
            let report = agent.update(&batch(10 + k as u64, 3)).unwrap();
            let after = values(&[&actor, &actor_targ, &critic1_targ]);
            assert_eq!(report.loss_pi.is_some(), moved, "delay {delay}, update {k}");
            assert_eq!(before != after, moved, "delay {delay}, update {k}");
            assert_eq!(report.act_memory.is_some(), moved);
            assert_eq!(report.act_saturation.is_some_and(|s| (0.0..=1.0).contains(&s)), moved);
        }
        assert_eq!(agent.updates(), 4);
    }
}

#[test]
fn every_update_steps_the_critics_and_reports_their_memory() {
    let c = config(Algorithm::LstmTd3, 3);
    let mut agent = agent(&c);
    let critic1 = agent.all_params()[2].clone();
    let before = values(&[&critic1]);
    let report = agent.update(&batch(20, 3)).unwrap();
    assert_ne!(values(&[&critic1]), before);
    assert!(report.loss_q.is_finite() && report.q2.is_some());
    let (mean, (lo, hi)) = (report.q1_memory.unwrap(), report.q1_memory_range.unwrap());
    assert!(lo <= mean && mean <= hi && lo >= -1.0 && hi <= 1.0, "an LSTM output lies in (-1, 1)");
    assert!(report.q2_memory.is_some() && report.entropy.is_none() && !report.skipped_non_finite);
}

/// Two agents of one config, one updated on `batch`, the other on `batch` with its past
/// actions (those of `h`, not of `h'`) negated: the reports of the two updates.
fn updates_with_negated_past_actions(
    c: &RunConfig,
    batch: &Batch,
    updates: usize,
) -> Vec<(UpdateReport, UpdateReport)> {
    let mut negated = batch.clone();
    negated.hist_act.iter_mut().for_each(|x| *x = -*x);
    let (mut one, mut two) = (agent(c), agent(c));
    (0..updates).map(|_| (one.update(batch).unwrap(), two.update(&negated).unwrap())).collect()
}

#[test]
fn critics_without_past_actions_read_none_while_the_actor_still_does() {
    let b = batch(70, 3);
    // Full: the critics' Q(o, a, h) reads h's past actions.
    let full = updates_with_negated_past_actions(&config(Algorithm::LstmTd3, 3), &b, 1);
    assert_ne!(full[0].0.q1, full[0].1.q1);
    // The reference code's critics: the same first update (critics only, policy delay 2)
    // whatever h's past actions are; the second steps the actor, which still reads them.
    let mut c = config(Algorithm::LstmTd3, 3);
    c.algo.critic_past_actions = Some(false);
    let reference = updates_with_negated_past_actions(&c, &b, 2);
    assert_eq!(reference[0].0, reference[0].1);
    assert_eq!(reference[1].0.q1, reference[1].1.q1, "the critics' second step is the same too");
    assert_ne!(reference[1].0.act_memory, reference[1].1.act_memory);
}

#[test]
fn a_nan_reward_skips_the_update_and_leaves_every_network_alone() {
    for algo in [Algorithm::LstmTd3, Algorithm::Sac] {
        let mut c = config(algo, 3);
        c.algo.sac_auto_alpha = true;
        let mut agent = agent(&c);
        agent.update(&batch(30, 3)).unwrap();
        let before = values(&agent.all_params());
        let mut poisoned = batch(31, 3);
        poisoned.rew[3] = f32::NAN;
        let report = agent.update(&poisoned).unwrap();
        assert!(report.skipped_non_finite, "{algo:?}");
        assert!(report.loss_q.is_nan());
        let mut poisoned = batch(31, 3);
        poisoned.next_obs[4] = f32::NAN;
        assert!(agent.update(&poisoned).unwrap().skipped_non_finite, "{algo:?}: a NaN observation");
        assert_eq!(values(&agent.all_params()), before, "{algo:?}: nothing changed");
        assert_eq!((agent.updates(), agent.skipped_non_finite(), agent.batches()), (1, 2, 3));
        let report = agent.update(&batch(32, 3)).unwrap();
        assert!(!report.skipped_non_finite && agent.updates() == 2 && agent.batches() == 4);
        assert!(agent.all_params().iter().all(|p| p.all_finite().unwrap()));
    }
}

#[test]
fn the_same_seed_gives_bitwise_the_same_training() {
    for algo in [Algorithm::LstmTd3, Algorithm::Td3, Algorithm::Td3Ow, Algorithm::Sac] {
        let mut c = config(algo, 3);
        c.network.memory_cell = recall_config::MemoryCell::Gru;
        let (mut one, mut two) = (agent(&c), agent(&c));
        for k in 0..5 {
            let b = batch(40 + k, 3);
            assert_eq!(one.update(&b).unwrap(), two.update(&b).unwrap(), "{algo:?}");
        }
        assert_eq!(values(&one.all_params()), values(&two.all_params()), "{algo:?}");
        c.seed += 1;
        assert_ne!(values(&agent(&c).all_params()), values(&one.all_params()));
    }
}

#[test]
fn critics_side_by_side_train_exactly_as_one_after_the_other() {
    for algo in [Algorithm::LstmTd3, Algorithm::Td3] {
        let one_thread = config(algo, 3);
        let two_threads = RunConfig {
            train: recall_config::TrainConfig { threads: 2, ..one_thread.train.clone() },
            ..one_thread.clone()
        };
        let (mut one, mut two) = (agent(&one_thread), agent(&two_threads));
        for k in 0..4 {
            let b = batch(60 + k, 3);
            assert_eq!(one.update(&b).unwrap(), two.update(&b).unwrap(), "{algo:?}");
        }
        assert_eq!(values(&one.all_params()), values(&two.all_params()), "{algo:?}");
    }
}

fn act_both(agent: &Agent, policy: Option<&Policy>, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let b = batch(seed, 3);
    let (obs, hist_obs, hist_act, len) = (&b.obs[..O], &b.hist_obs[..3 * O], &b.hist_act[..3 * A], b.hist_len[0]);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let policy = policy.unwrap_or(agent.policy());
    let act = |explore: Option<&mut ChaCha8Rng>| policy.act(obs, hist_obs, hist_act, len, explore).unwrap();
    (act(None), act(Some(&mut rng)))
}

#[test]
fn a_checkpoint_resumes_acting_and_updating_exactly() {
    for algo in [Algorithm::LstmTd3, Algorithm::Sac] {
        let mut c = config(algo, 3);
        c.algo.sac_auto_alpha = true;
        let mut saved = agent(&c);
        for k in 0..3 {
            saved.update(&batch(50 + k, 3)).unwrap();
        }
        let mut poisoned = batch(53, 3);
        poisoned.rew[0] = f32::NAN;
        assert!(saved.update(&poisoned).unwrap().skipped_non_finite);
        let dir = std::env::temp_dir().join(format!("recall-algo-{}-{algo:?}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("agent.safetensors");
        saved.save_checkpoint(&path).unwrap();
        let mut other = c.clone();
        other.seed = 99;
        let mut loaded = agent(&other);
        loaded.load_checkpoint(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!((loaded.updates(), loaded.batches()), (saved.updates(), saved.batches()));
        assert_eq!(saved.batches(), saved.updates() + 1, "the skipped update is a batch, not an update");
        assert_eq!(act_both(&loaded, None, 60), act_both(&saved, None, 60), "{algo:?}");
        for k in 0..3 {
            let b = batch(70 + k, 3);
            assert_eq!(loaded.update(&b).unwrap(), saved.update(&b).unwrap(), "{algo:?} update {k}");
        }
        assert_eq!(values(&loaded.all_params()), values(&saved.all_params()), "{algo:?}");
    }
}

/// A checkpoint written before `batches` was saved: the metadata entry blanked out with
/// spaces, which the safetensors header allows.
fn without_batches(bytes: &mut [u8], batches: u64) {
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + header_len]).unwrap().to_string();
    let entry = format!("\"batches\":\"{batches}\"");
    let at = header.find(&entry).expect("the checkpoint saves `batches`");
    let followed = header[at + entry.len()..].starts_with(',');
    let (start, end) = if followed { (at, at + entry.len() + 1) } else { (at - 1, at + entry.len()) };
    bytes[8 + start..8 + end].fill(b' ');
}

#[test]
fn an_older_checkpoint_without_a_batch_count_resumes_from_its_updates() {
    let c = config(Algorithm::LstmTd3, 3);
    let mut saved = agent(&c);
    for k in 0..2 {
        saved.update(&batch(55 + k, 3)).unwrap();
    }
    let dir = std::env::temp_dir().join(format!("recall-algo-old-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("agent.safetensors");
    saved.save_checkpoint(&path).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    without_batches(&mut bytes, 2);
    std::fs::write(&path, bytes).unwrap();
    let mut loaded = agent(&c);
    loaded.load_checkpoint(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!((loaded.updates(), loaded.batches()), (2, 2));
}

#[test]
fn a_checkpoint_of_another_algorithm_is_rejected() {
    let dir = std::env::temp_dir().join(format!("recall-algo-mismatch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("agent.safetensors");
    agent(&config(Algorithm::Td3, 0)).save_checkpoint(&path).unwrap();
    let mut sac = agent(&config(Algorithm::Sac, 0));
    let error = sac.load_checkpoint(&path).unwrap_err().to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(error.contains("algo"), "{error}");
}

#[test]
fn acting_is_bounded_deterministic_in_test_mode_and_matches_a_snapshot_policy() {
    for algo in [Algorithm::LstmTd3, Algorithm::Td3, Algorithm::Td3Ow, Algorithm::Sac] {
        let c = config(algo, 3);
        let mut agent = agent(&c);
        agent.update(&batch(80, 3)).unwrap();
        let (test, explore) = act_both(&agent, None, 81);
        assert_eq!(test.len(), A);
        assert_eq!(test, act_both(&agent, None, 81).0, "{algo:?}: test mode is deterministic");
        assert_ne!(test, explore, "{algo:?}: exploration changes the action");
        let b = bounds();
        for a in [&test, &explore] {
            assert!(a.iter().zip(b.low.iter().zip(&b.high)).all(|(a, (l, h))| l <= a && a <= h), "{algo:?}: {a:?}");
        }
        let policy = Policy::from_snapshot(&c, O, A, &b, &agent.actor_snapshot()).unwrap();
        assert_eq!(act_both(&agent, Some(&policy), 82), act_both(&agent, None, 82), "{algo:?}");
    }
}

#[test]
fn wrong_batches_and_bounds_are_errors() {
    let c = config(Algorithm::LstmTd3, 3);
    let mut agent = agent(&c);
    let mut b = batch(90, 3);
    b.rew.pop();
    assert!(agent.update(&b).is_err());
    assert!(agent.update(&Batch::new(B, 3, O + 1, A)).is_err());
    assert!(Agent::new(&c, O, A + 1, &bounds()).is_err());
    assert_eq!(agent.updates(), 0);
}

#[test]
fn agents_and_policies_can_move_to_other_threads() {
    fn send<T: Send>() {}
    fn sync<T: Sync>() {}
    send::<Agent>();
    send::<Policy>();
    sync::<Policy>();
}

/// `rows` random policy rows of HalfCheetah's sizes (26, 6) with windows of 5, each of a
/// random history length, zero after it.
fn policy_rows(seed: u64, rows: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<u32>) {
    let (o, a, l) = (26, 6, 5);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut uniform = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (obs, mut hist_obs, mut hist_act) = (uniform(rows * o), uniform(rows * l * o), uniform(rows * l * a));
    let lens: Vec<u32> = (0..rows as u32).map(|b| (b * 7 + seed as u32) % (l as u32 + 1)).collect();
    for (b, &len) in lens.iter().enumerate() {
        hist_obs[(b * l + len as usize) * o..(b + 1) * l * o].fill(0.0);
        hist_act[(b * l + len as usize) * a..(b + 1) * l * a].fill(0.0);
    }
    (obs, hist_obs, hist_act, lens)
}

/// Entries of `a` and `b` agree within `1e-5`: what gemm's row-count-dependent summation
/// order leaves of a difference.
fn assert_close(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}");
    let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst <= 1e-5, "{what}: differs by {worst}");
}

/// The batched forward pass that lets one actor drive many environments acts on each row
/// as on that row alone, up to rounding, at the paper's network sizes and any batch size,
/// with each row's noise from its own generator.
#[test]
fn a_batch_of_rows_acts_exactly_as_its_rows_one_at_a_time() {
    let (o, a, l) = (26, 6, 5);
    let bounds = ActionBounds { low: vec![-1.0; a], high: vec![1.0; a] };
    for algo in [Algorithm::Td3, Algorithm::Td3Ow, Algorithm::Sac, Algorithm::LstmTd3] {
        let mut c = RunConfig { seed: 5, ..RunConfig::default() };
        (c.algo.name, c.algo.history_length) = (algo, l);
        let agent = Agent::new(&c, o, a, &bounds).unwrap();
        let policy = agent.policy();
        for rows in [1, 2, 3, 8, 17, 64] {
            let (obs, hist_obs, hist_act, lens) = policy_rows(rows as u64, rows);
            let batched =
                recall_nn::ObservationRows { obs: &obs, hist_obs: &hist_obs, hist_act: &hist_act, hist_len: &lens };
            let one = |b: usize, rng: Option<&mut ChaCha8Rng>| {
                let (ho, ha) = (&hist_obs[b * l * o..][..l * o], &hist_act[b * l * a..][..l * a]);
                policy.act(&obs[b * o..][..o], ho, ha, lens[b], rng).unwrap()
            };
            let singly: Vec<f32> = (0..rows).flat_map(|b| one(b, None)).collect();
            let what = format!("{algo:?}, {rows} rows, test mode");
            assert_close(&policy.act_batch(batched, None).unwrap(), &singly, &what);
            let generators = || (0..rows as u64).map(|b| ChaCha8Rng::seed_from_u64(100 + b)).collect::<Vec<_>>();
            let mut rngs = generators();
            let singly: Vec<f32> = (0..rows).flat_map(|b| one(b, Some(&mut rngs[b]))).collect();
            let mut rngs = generators();
            let mut refs: Vec<&mut ChaCha8Rng> = rngs.iter_mut().collect();
            let what = format!("{algo:?}, {rows} rows, exploring");
            assert_close(&policy.act_batch(batched, Some(&mut refs)).unwrap(), &singly, &what);
        }
    }
}
