//! An agent's networks: each trained network with its parameters and a frozen view of them,
//! and its target network, plus the conversions between a replay [`Batch`] and tensors.
//!
//! The frozen view shares the trained network's storage, so it always computes with the
//! current values but records no gradients: the TD3 actor loss runs the critic through it
//! (only the actor's parameters are optimised there), SAC's target runs the policy through
//! it, and acting uses it.

use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use recall_config::{AlgoConfig, Algorithm, MemoryCell, NetworkConfig};
use recall_nn::kernels::with_host;
use recall_nn::{Body, NetSpec, Observation, ObservationRows, Params, RecurrentSpec, SeededInit};
use recall_replay::Batch;

use crate::AlgoError;

/// The networks `algo` trains, for a task with the given sizes.
pub(crate) fn net_spec(algo: &AlgoConfig, network: &NetworkConfig, obs_dim: usize, act_dim: usize) -> NetSpec {
    let body = match algo.name {
        Algorithm::LstmTd3 => Body::Recurrent(RecurrentSpec {
            past_actions: algo.past_actions,
            current_feature: algo.current_feature,
            memory_pre: network.memory_pre.clone(),
            cell: match network.memory_cell {
                MemoryCell::Lstm => recall_nn::MemoryCell::Lstm,
                MemoryCell::Gru => recall_nn::MemoryCell::Gru,
            },
            memory_size: network.memory_size,
            current: network.current.clone(),
            integrate: network.integrate.clone(),
        }),
        Algorithm::Td3 | Algorithm::Sac => Body::Mlp { hidden: network.mlp.clone() },
        Algorithm::Td3Ow => Body::Window {
            hidden: network.mlp.clone(),
            history_length: algo.history_length,
            past_actions: algo.past_actions,
        },
    };
    NetSpec { obs_dim, act_dim, body }
}

/// A network that learns.
pub(crate) struct Trained<N> {
    /// Records gradients for its parameters.
    pub(crate) net: N,
    /// The same parameters, recording nothing.
    pub(crate) frozen: N,
    pub(crate) params: Params,
}

/// A target network, moved toward its trained network by polyak steps.
pub(crate) struct Target<N> {
    pub(crate) net: N,
    pub(crate) params: Params,
}

/// The generator stream each network's initial parameters are drawn from, so that changing
/// one network's architecture leaves the others' initialisation alone.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Stream {
    Actor = 1,
    Critic1 = 2,
    Critic2 = 3,
    Temperature = 4,
    /// Noise drawn during updates (target smoothing, SAC samples).
    UpdateNoise = 10,
}

/// A generator for `stream` of the run seed.
pub(crate) fn seeded(seed: u64, stream: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream as u64);
    rng
}

impl<N> Trained<N> {
    /// Builds `name` with parameters drawn from `stream` of `seed`.
    pub(crate) fn new(
        seed: u64,
        stream: Stream,
        name: &str,
        build: impl Fn(VarBuilder) -> candle_core::Result<N>,
    ) -> Result<Self, AlgoError> {
        let init = SeededInit::new(seeded(seed, stream));
        let net = build(init.builder().pp(name))?;
        let params = init.into_params();
        let frozen = build(params.frozen().pp(name))?;
        Ok(Self { net, frozen, params })
    }

    /// A target network starting as a copy of this one.
    pub(crate) fn target(
        &self,
        name: &str,
        build: impl Fn(VarBuilder) -> candle_core::Result<N>,
    ) -> Result<Target<N>, AlgoError> {
        let params = self.params.deep_copy()?;
        Ok(Target { net: build(params.frozen().pp(name))?, params })
    }
}

/// `(o, h)` and `(o', h')` of a batch, uploaded for the networks of `spec`.
pub(crate) fn observations(spec: &NetSpec, batch: &Batch) -> Result<(Observation, Observation), AlgoError> {
    check_batch(spec, batch)?;
    let o = Observation::new(
        spec,
        ObservationRows {
            obs: &batch.obs,
            hist_obs: &batch.hist_obs,
            hist_act: &batch.hist_act,
            hist_len: &batch.hist_len,
        },
    )?;
    let o2 = Observation::new(
        spec,
        ObservationRows {
            obs: &batch.next_obs,
            hist_obs: &batch.next_hist_obs,
            hist_act: &batch.next_hist_act,
            hist_len: &batch.next_hist_len,
        },
    )?;
    Ok((o, o2))
}

fn check_batch(spec: &NetSpec, batch: &Batch) -> Result<(), AlgoError> {
    let b = batch.batch_size;
    for (what, expected, actual) in [
        ("obs_dim", spec.obs_dim, batch.obs_dim),
        ("act_dim", spec.act_dim, batch.act_dim),
        ("act", b * spec.act_dim, batch.act.len()),
        ("rew", b, batch.rew.len()),
        ("terminated", b, batch.terminated.len()),
        ("hist_len", b, batch.hist_len.len()),
        ("next_hist_len", b, batch.next_hist_len.len()),
    ] {
        if expected != actual {
            return Err(AlgoError::Batch { what, expected, actual });
        }
    }
    Ok(())
}

/// A host matrix `[rows, columns]` as a tensor.
pub(crate) fn matrix(values: &[f32], rows: usize, columns: usize) -> Result<Tensor, AlgoError> {
    Ok(Tensor::from_slice(values, (rows, columns), &Device::Cpu)?)
}

/// `acc ← min(acc, q)` entrywise, keeping NaN (unlike `f32::min`) so a broken target is seen.
pub(crate) fn min_in_place(acc: &mut [f32], q: &[f32]) {
    for (m, &q) in acc.iter_mut().zip(q) {
        if q < *m || q.is_nan() {
            *m = q;
        }
    }
}

/// Mean, minimum and maximum of a tensor's entries.
pub(crate) fn summary(t: &Tensor) -> Result<(f32, f32, f32), AlgoError> {
    Ok(with_host(t, |x| {
        let (mut lo, mut hi, mut sum) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f64);
        for &v in x {
            lo = lo.min(v);
            hi = hi.max(v);
            sum += f64::from(v);
        }
        ((sum / x.len().max(1) as f64) as f32, lo, hi)
    })?)
}
