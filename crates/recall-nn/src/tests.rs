//! Network-level tests: shapes of every variant, length masking, gradient coverage,
//! determinism, snapshots and checkpoints.

use crate::spec::MemoryCell;
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{
    ActionScale, Actor, Body, Checkpoint, Critic, GaussianActor, NetSpec, Observation, ObservationRows, Params,
    RecurrentSpec, SeededInit, actor_snapshot, snapshot_builder,
};

const O: usize = 3;
const A: usize = 2;
const B: usize = 4;
const L: usize = 3;
const LOW: [f32; A] = [-1.0, 0.0];
const HIGH: [f32; A] = [1.0, 2.0];

fn recurrent(past_actions: bool, current_feature: bool, cell: MemoryCell) -> Body {
    Body::Recurrent(RecurrentSpec {
        past_actions,
        current_feature,
        memory_pre: vec![8],
        cell,
        memory_size: 6,
        current: vec![5],
        integrate: vec![7, 4],
    })
}

/// Every architecture the configuration can ask for, by name.
fn variants() -> Vec<(&'static str, Body)> {
    vec![
        ("lstm-td3", recurrent(true, true, MemoryCell::Lstm)),
        ("lstm-td3 -CFE", recurrent(true, false, MemoryCell::Lstm)),
        ("lstm-td3 -PA", recurrent(false, true, MemoryCell::Lstm)),
        ("gru-td3", recurrent(true, true, MemoryCell::Gru)),
        ("mlp", Body::Mlp { hidden: vec![9, 5] }),
        ("td3-ow", Body::Window { hidden: vec![9, 5], history_length: L, past_actions: false }),
        ("td3-ow-addpastact", Body::Window { hidden: vec![9, 5], history_length: L, past_actions: true }),
    ]
}

fn spec(body: Body) -> NetSpec {
    NetSpec { obs_dim: O, act_dim: A, body }
}

/// Host rows for `B` samples with window `window` and the given lengths; padding is zero.
struct Rows {
    obs: Vec<f32>,
    hist_obs: Vec<f32>,
    hist_act: Vec<f32>,
    hist_len: Vec<u32>,
}

impl Rows {
    fn random(seed: u64, window: usize, lens: &[u32]) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let b = lens.len();
        let mut draw = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
        let mut rows = Rows {
            obs: draw(b * O),
            hist_obs: draw(b * window * O),
            hist_act: draw(b * window * A),
            hist_len: lens.to_vec(),
        };
        rows.fill_padding(window, 0.0);
        rows
    }

    fn fill_padding(&mut self, window: usize, value: f32) {
        for (b, &len) in self.hist_len.iter().enumerate() {
            for t in len as usize..window {
                self.hist_obs[(b * window + t) * O..][..O].fill(value);
                self.hist_act[(b * window + t) * A..][..A].fill(value);
            }
        }
    }

    fn view(&self) -> ObservationRows<'_> {
        ObservationRows { obs: &self.obs, hist_obs: &self.hist_obs, hist_act: &self.hist_act, hist_len: &self.hist_len }
    }
}

fn scale() -> ActionScale {
    ActionScale::new(&LOW, &HIGH).unwrap()
}

fn build(spec: &NetSpec, seed: u64) -> (Actor, Critic, Params, Params) {
    let actor_init = SeededInit::new(ChaCha8Rng::seed_from_u64(seed));
    let actor = Actor::new(spec, scale(), actor_init.builder().pp("actor")).unwrap();
    let critic_init = SeededInit::new(ChaCha8Rng::seed_from_u64(seed + 1));
    let critic = Critic::new(spec, critic_init.builder().pp("critic1")).unwrap();
    (actor, critic, actor_init.into_params(), critic_init.into_params())
}

fn action_tensor(seed: u64) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a: Vec<f32> = (0..B * A).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    Tensor::from_vec(a, (B, A), &Device::Cpu).unwrap()
}

fn rows_of(t: &Tensor) -> Vec<Vec<f32>> {
    t.to_vec2::<f32>().unwrap()
}

#[test]
fn every_variant_has_the_documented_shapes() {
    for (name, body) in variants() {
        let spec = spec(body);
        let recurrent = matches!(spec.body, Body::Recurrent(_));
        let (actor, critic, ..) = build(&spec, 1);
        for (window, lens) in [(L, vec![3, 0, 1, 2]), (1, vec![0, 0, 0, 0])] {
            let rows = Rows::random(2, window, &lens);
            let obs = Observation::new(&spec, rows.view()).unwrap();
            assert_eq!(obs.batch_size(), B);
            let acted = actor.forward(&obs).unwrap();
            assert_eq!(acted.action.dims(), &[B, A], "{name}");
            for row in rows_of(&acted.action) {
                assert!(row.iter().zip(LOW.iter().zip(&HIGH)).all(|(a, (l, h))| l <= a && a <= h), "{name}: {row:?}");
            }
            let valued = critic.forward(&obs, &action_tensor(3)).unwrap();
            assert_eq!(valued.q.dims(), &[B], "{name}");
            assert_eq!(acted.memory.as_ref().map(|m| m.dims().to_vec()), recurrent.then(|| vec![B, 6]), "{name}");
            assert_eq!(valued.memory.as_ref().map(|m| m.dims().to_vec()), recurrent.then(|| vec![B, 6]), "{name}");
        }
    }
}

#[test]
fn saturation_counts_the_action_entries_within_one_percent_of_a_bound() {
    // Bounds [-1, 1] and [0, 2]: an entry is saturated `0.99` of the half-width from the middle.
    let actions = Tensor::new(&[[0.995f32, 1.0], [-1.0, 1.995], [0.98, 0.005], [-0.5, 0.02]], &Device::Cpu).unwrap();
    assert_eq!(scale().saturation(&actions).unwrap(), 4.0 / 8.0);
    let middle = Tensor::new(&[[0.0f32, 1.0]], &Device::Cpu).unwrap();
    assert_eq!(scale().saturation(&middle).unwrap(), 0.0);
}

#[test]
fn the_gaussian_actor_samples_inside_the_bounds_with_a_log_probability() {
    let spec = spec(Body::Mlp { hidden: vec![9, 5] });
    let init = SeededInit::new(ChaCha8Rng::seed_from_u64(4));
    let actor = GaussianActor::new(&spec, scale(), init.builder().pp("actor")).unwrap();
    let rows = Rows::random(5, 1, &[0; B]);
    let obs = Observation::new(&spec, rows.view()).unwrap();
    let mean = actor.mean_action(&obs).unwrap();
    assert_eq!(mean.dims(), &[B, A]);
    let sampled = actor.sample(&obs, &action_tensor(6)).unwrap();
    assert_eq!(sampled.action.dims(), &[B, A]);
    assert_eq!(sampled.log_prob.dims(), &[B]);
    assert!(sampled.log_prob.to_vec1::<f32>().unwrap().iter().all(|lp| lp.is_finite()));
    let zero = Tensor::zeros((B, A), candle_core::DType::F32, &Device::Cpu).unwrap();
    assert_eq!(rows_of(&actor.sample(&obs, &zero).unwrap().action), rows_of(&mean), "zero noise is the mean action");
}

/// The log-probability of the squashed Gaussian against the change-of-variables formula
/// `log N(u; mu, σ) - sum log(1 - tanh(u)^2)`, evaluated in f64 from the same `mu`, `σ`, `ε`.
#[test]
fn the_squashed_log_probability_matches_the_change_of_variables() {
    let spec = spec(Body::Mlp { hidden: vec![4] });
    let init = SeededInit::new(ChaCha8Rng::seed_from_u64(8));
    let actor = GaussianActor::new(&spec, scale(), init.builder().pp("actor")).unwrap();
    let rows = Rows::random(9, 1, &[0; B]);
    let obs = Observation::new(&spec, rows.view()).unwrap();
    let noise = action_tensor(10);
    let (mu, log_std) = actor.heads(&obs).unwrap();
    let (mu, log_std, eps) = (rows_of(&mu), rows_of(&log_std), rows_of(&noise));
    let got = actor.sample(&obs, &noise).unwrap().log_prob.to_vec1::<f32>().unwrap();
    for b in 0..B {
        let mut want = 0.0f64;
        for j in 0..A {
            let (m, s, e) = (f64::from(mu[b][j]), f64::from(log_std[b][j]).exp(), f64::from(eps[b][j]));
            let u = m + s * e;
            want += -0.5 * e * e - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
            want -= (1.0 - u.tanh().powi(2)).ln();
        }
        assert!((f64::from(got[b]) - want).abs() < 1e-4, "sample {b}: {} vs {want}", got[b]);
    }
}

#[test]
fn padding_after_the_true_length_changes_nothing() {
    for (name, body) in variants() {
        let spec = spec(body);
        let (actor, critic, ..) = build(&spec, 11);
        let clean = Rows::random(12, L, &[3, 0, 1, 2]);
        let mut dirty = Rows::random(12, L, &[3, 0, 1, 2]);
        dirty.fill_padding(L, 7.5);
        let a = action_tensor(13);
        let outputs = |rows: &Rows| {
            let obs = Observation::new(&spec, rows.view()).unwrap();
            let acted = actor.forward(&obs).unwrap();
            (rows_of(&acted.action), critic.forward(&obs, &a).unwrap().q.to_vec1::<f32>().unwrap())
        };
        assert_eq!(outputs(&clean), outputs(&dirty), "{name}");
    }
}

#[test]
fn each_sample_reads_the_memory_at_its_own_last_real_step() {
    let spec = spec(recurrent(true, true, MemoryCell::Lstm));
    let (actor, ..) = build(&spec, 14);
    let batch = Rows::random(15, L, &[3, 0, 1, 2]);
    let memory =
        |rows: &Rows| rows_of(&actor.forward(&Observation::new(&spec, rows.view()).unwrap()).unwrap().memory.unwrap());
    let together = memory(&batch);
    for (b, together) in together.iter().enumerate() {
        let len = batch.hist_len[b] as usize;
        // The same sample alone, with its window cut to its own steps.
        let window = len.max(1);
        let mut hist_obs = vec![0.0; window * O];
        let mut hist_act = vec![0.0; window * A];
        hist_obs[..len * O].copy_from_slice(&batch.hist_obs[b * L * O..][..len * O]);
        hist_act[..len * A].copy_from_slice(&batch.hist_act[b * L * A..][..len * A]);
        let alone = Rows { obs: batch.obs[b * O..][..O].to_vec(), hist_obs, hist_act, hist_len: vec![len as u32] };
        for (x, y) in memory(&alone)[0].iter().zip(together) {
            assert!((x - y).abs() < 1e-6, "sample {b}: {x} vs {y}");
        }
    }
}

#[test]
fn zero_history_length_runs_the_memory_on_one_zero_step() {
    let spec = spec(recurrent(true, true, MemoryCell::Lstm));
    let (actor, ..) = build(&spec, 16);
    let rows = Rows::random(17, 1, &[0; B]);
    let memory = rows_of(&actor.forward(&Observation::new(&spec, rows.view()).unwrap()).unwrap().memory.unwrap());
    assert!(memory.iter().all(|row| row == &memory[0]), "every sample sees the same dummy step");
    assert!(memory[0].iter().any(|&m| m != 0.0), "the cell still runs on its biases");
}

#[test]
fn the_observation_window_puts_the_newest_step_next_to_o() {
    let spec = spec(Body::Window { hidden: vec![2], history_length: 2, past_actions: true });
    let rows = Rows {
        obs: vec![9.0, 9.0, 9.0],
        hist_obs: vec![1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0],
        hist_act: vec![-1.0, -1.0, -2.0, -2.0, 0.0, 0.0],
        hist_len: vec![2],
    };
    let full = Observation::new(&spec, rows.view()).unwrap();
    assert_eq!(rows_of(&full.current)[0], vec![9.0, 9.0, 9.0, 1.0, 1.0, 1.0, -1.0, -1.0, 2.0, 2.0, 2.0, -2.0, -2.0]);
    // One real step (o = 1, a = -1): the older slot is zeros, the newer slot holds it.
    let short = Observation::new(&spec, ObservationRows { hist_len: &[1], ..rows.view() }).unwrap();
    assert_eq!(rows_of(&short.current)[0], vec![9.0, 9.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, -1.0, -1.0]);
}

#[test]
fn gradients_reach_every_parameter() {
    for (name, body) in variants() {
        let spec = spec(body);
        let (actor, critic, actor_params, critic_params) = build(&spec, 18);
        let rows = Rows::random(19, L, &[3, 2, 3, 1]);
        let obs = Observation::new(&spec, rows.view()).unwrap();
        let acted = actor.forward(&obs).unwrap();
        let q = critic.forward(&obs, &acted.action).unwrap().q;
        let loss = (q.sum_all().unwrap() + acted.action.sum_all().unwrap()).unwrap();
        let grads = loss.backward().unwrap();
        for (param, var) in actor_params.iter().chain(critic_params.iter()) {
            let grad = grads.get(var).unwrap_or_else(|| panic!("{name}: no gradient for {param}"));
            let grad = grad.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert!(grad.iter().any(|&g| g != 0.0), "{name}: zero gradient for {param}");
        }
    }
    let spec = spec(Body::Mlp { hidden: vec![9, 5] });
    let init = SeededInit::new(ChaCha8Rng::seed_from_u64(20));
    let actor = GaussianActor::new(&spec, scale(), init.builder().pp("actor")).unwrap();
    let params = init.into_params();
    let obs = Observation::new(&spec, Rows::random(21, 1, &[0; B]).view()).unwrap();
    let sampled = actor.sample(&obs, &action_tensor(22)).unwrap();
    let grads = (sampled.action.sum_all().unwrap() + sampled.log_prob.sum_all().unwrap()).unwrap().backward().unwrap();
    for (param, var) in params.iter() {
        let grad = grads.get(var).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(grad.iter().any(|&g| g != 0.0), "sac: zero gradient for {param}");
    }
}

#[test]
fn parameters_are_named_after_the_components() {
    let spec = spec(recurrent(true, true, MemoryCell::Lstm));
    let (_, _, actor_params, critic_params) = build(&spec, 23);
    let names: Vec<&str> = actor_params.iter().map(|(n, _)| n).collect();
    for expected in [
        "actor.memory.pre.0.weight",
        "actor.memory.lstm.weight_ih",
        "actor.memory.lstm.weight_hh",
        "actor.memory.lstm.bias_ih",
        "actor.memory.lstm.bias_hh",
        "actor.current.0.weight",
        "actor.integrate.0.weight",
        "actor.integrate.1.bias",
        "actor.integrate.out.weight",
    ] {
        assert!(names.contains(&expected), "{expected} missing from {names:?}");
    }
    assert!(critic_params.iter().all(|(n, _)| n.starts_with("critic1.")));
    assert_eq!(actor_params.iter().len(), 14);
}

#[test]
fn initialisation_is_seeded_and_follows_pytorch_bounds() {
    let spec = spec(recurrent(true, true, MemoryCell::Lstm));
    let values = |p: &Params| -> Vec<Vec<f32>> {
        p.iter().map(|(_, v)| v.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect()
    };
    let (_, _, a1, c1) = build(&spec, 24);
    let (_, _, a2, c2) = build(&spec, 24);
    let (_, _, a3, _) = build(&spec, 25);
    assert_eq!(values(&a1), values(&a2));
    assert_eq!(values(&c1), values(&c2));
    assert_ne!(values(&a1), values(&a3));
    for (name, var) in a1.iter() {
        // nn.LSTM draws from U(±1/sqrt(hidden)), nn.Linear from U(±1/sqrt(fan_in)).
        let bound = if name.contains(".lstm.") {
            1.0 / 6f32.sqrt()
        } else {
            let weight = a1.iter().find(|(n, _)| *n == name.replace(".bias", ".weight")).unwrap().1;
            1.0 / (weight.dims()[1] as f32).sqrt()
        };
        let v = var.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|x| x.abs() <= bound), "{name} exceeds {bound}");
    }
}

#[test]
fn frozen_views_follow_updates_and_deep_copies_do_not() {
    let spec = spec(Body::Mlp { hidden: vec![9, 5] });
    let (actor, _, params, _) = build(&spec, 26);
    let frozen = Actor::new(&spec, scale(), params.frozen().pp("actor")).unwrap();
    let copy = params.deep_copy().unwrap();
    let copied = Actor::new(&spec, scale(), copy.frozen().pp("actor")).unwrap();
    let obs = Observation::new(&spec, Rows::random(27, 1, &[0; B]).view()).unwrap();
    let act = |a: &Actor| rows_of(&a.forward(&obs).unwrap().action);
    let before = act(&actor);
    assert_eq!(act(&frozen), before);
    assert!(!frozen.forward(&obs).unwrap().action.track_op(), "a frozen view records no graph");
    for (_, var) in params.iter() {
        var.set(&(var.as_tensor() * 0.5).unwrap()).unwrap();
    }
    assert_ne!(act(&actor), before);
    assert_eq!(act(&frozen), act(&actor));
    assert_eq!(act(&copied), before);
}

#[test]
fn an_actor_snapshot_acts_like_the_actor() {
    for (name, body) in variants() {
        let spec = spec(body);
        let (actor, _, params, _) = build(&spec, 28);
        let bytes = actor_snapshot(&params).unwrap();
        let restored = Actor::new(&spec, scale(), snapshot_builder(&bytes).unwrap().pp("actor")).unwrap();
        let obs = Observation::new(&spec, Rows::random(29, L, &[3, 0, 1, 2]).view()).unwrap();
        let act = |a: &Actor| rows_of(&a.forward(&obs).unwrap().action);
        assert_eq!(act(&restored), act(&actor), "{name}");
    }
    assert!(snapshot_builder(b"not safetensors").is_err());
    let spec = spec(Body::Mlp { hidden: vec![9, 5] });
    let (_, _, params, _) = build(&spec, 30);
    let mut foreign = Checkpoint::new();
    foreign.put_params("", &params).unwrap();
    foreign.put_meta("format", "something-else");
    assert!(snapshot_builder(&foreign.to_bytes().unwrap()).is_err(), "a foreign format is rejected");
}

#[test]
fn a_checkpoint_restores_parameters_exactly() {
    let spec = spec(recurrent(true, true, MemoryCell::Gru));
    let (actor, _, params, _) = build(&spec, 31);
    let (other, _, other_params, _) = build(&spec, 32);
    let mut checkpoint = Checkpoint::new();
    checkpoint.put_params("net.", &params).unwrap();
    checkpoint.put_meta("updates", 17u64);
    let dir = std::env::temp_dir().join(format!("recall-nn-checkpoint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.safetensors");
    checkpoint.save(&path).unwrap();
    let loaded = Checkpoint::load(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(loaded.meta_parsed::<u64>("updates").unwrap(), 17);
    assert!(loaded.meta("missing").is_err());
    loaded.restore_params("net.", &other_params).unwrap();
    let obs = Observation::new(&spec, Rows::random(33, L, &[3, 0, 1, 2]).view()).unwrap();
    let act = |a: &Actor| rows_of(&a.forward(&obs).unwrap().action);
    assert_eq!(act(&other), act(&actor));
    assert!(loaded.restore_params("target.", &other_params).is_err(), "a missing prefix is an error");
}

#[test]
fn wrong_input_sizes_are_errors() {
    let spec = spec(recurrent(true, true, MemoryCell::Lstm));
    let rows = Rows::random(34, L, &[3, 0, 1, 2]);
    let short = ObservationRows { obs: &rows.obs[1..], ..rows.view() };
    assert!(Observation::new(&spec, short).is_err());
    let long_len = [4, 0, 1, 2];
    assert!(Observation::new(&spec, ObservationRows { hist_len: &long_len, ..rows.view() }).is_err());
    assert!(
        Observation::new(&spec, ObservationRows { obs: &[], hist_obs: &[], hist_act: &[], hist_len: &[] }).is_err()
    );
    assert!(ActionScale::new(&[1.0], &[0.0]).is_err());
}
