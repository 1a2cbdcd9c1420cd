//! Acting: the actor alone with its exploration rule, as the learner's [`Agent`](crate::Agent)
//! and a rollout worker (built from an actor snapshot) both run it, so the two act alike.
//!
//! Exploration: the TD3 family adds `N(0, act_noise)` to every action entry and clamps to
//! the bounds (Spinning Up's `get_action`); SAC samples its policy. Without exploration
//! (test mode) the TD3 family returns `mu(o, h)` and SAC the squashed mean.

use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use recall_config::{Algorithm, RunConfig};
use recall_env::ActionBounds;
use recall_nn::kernels::with_host;
use recall_nn::{ActionScale, Actor, GaussianActor, NetSpec, Observation, ObservationRows, snapshot_builder};

use crate::AlgoError;
use crate::networks::net_spec;
use crate::sac::normal_draws;

/// An acting-only policy.
pub struct Policy {
    spec: NetSpec,
    net: PolicyNet,
    /// Standard deviation of the TD3 family's exploration noise.
    act_noise: f32,
    bounds: ActionBounds,
}

pub(crate) enum PolicyNet {
    Deterministic(Actor),
    Gaussian(GaussianActor),
}

impl Policy {
    pub(crate) fn new(spec: NetSpec, net: PolicyNet, act_noise: f64, bounds: ActionBounds) -> Self {
        Self { spec, net, act_noise: act_noise as f32, bounds }
    }

    /// The policy in an [`Agent::actor_snapshot`](crate::Agent::actor_snapshot), for the
    /// run configuration and task sizes it was trained with.
    pub fn from_snapshot(
        config: &RunConfig,
        obs_dim: usize,
        act_dim: usize,
        bounds: &ActionBounds,
        snapshot: &[u8],
    ) -> Result<Self, AlgoError> {
        let spec = net_spec(&config.algo, &config.network, obs_dim, act_dim);
        let scale = action_scale(bounds, act_dim)?;
        let vb = snapshot_builder(snapshot)?.pp("actor");
        let net = match config.algo.name {
            Algorithm::Sac => PolicyNet::Gaussian(GaussianActor::new(&spec, scale, vb)?),
            Algorithm::LstmTd3 | Algorithm::Td3 | Algorithm::Td3Ow => {
                PolicyNet::Deterministic(Actor::new(&spec, scale, vb)?)
            }
        };
        Ok(Self::new(spec, net, config.algo.act_noise, bounds.clone()))
    }

    /// The actor's architecture.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// The action for one observation and its history row (`hist_obs [L·O]`,
    /// `hist_act [L·A]`, `hist_len`): deterministic (test mode) when `explore` is `None`;
    /// with `Some(rng)` the TD3 family adds `N(0, act_noise)` per entry then clamps to the
    /// bounds, and SAC samples its policy.
    pub fn act(
        &self,
        obs: &[f32],
        hist_obs: &[f32],
        hist_act: &[f32],
        hist_len: u32,
        explore: Option<&mut ChaCha8Rng>,
    ) -> Result<Vec<f32>, AlgoError> {
        let rows = ObservationRows { obs, hist_obs, hist_act, hist_len: &[hist_len] };
        match explore {
            None => self.act_batch(rows, None),
            Some(rng) => self.act_batch(rows, Some(&mut [rng])),
        }
    }

    /// The actions `[B·A]` for a batch of rows in one forward pass. With `explore`, row
    /// `b` draws its noise from `explore[b]` alone, exactly as [`act`](Self::act) on that
    /// row draws it, so a batch acts as its rows would one at a time, up to rounding: gemm
    /// picks its kernel and blocking by the number of rows, and each sums a product's terms
    /// in its own order, so a row's action may differ in its last bits (about 1e-7).
    pub fn act_batch(
        &self,
        rows: ObservationRows<'_>,
        explore: Option<&mut [&mut ChaCha8Rng]>,
    ) -> Result<Vec<f32>, AlgoError> {
        let batch = rows.hist_len.len();
        if let Some(rngs) = &explore
            && rngs.len() != batch
        {
            return Err(AlgoError::Config(format!("{batch} rows but {} noise generators", rngs.len())));
        }
        let o = Observation::new(&self.spec, rows)?;
        let act_dim = self.spec.act_dim;
        let action = match (&self.net, explore) {
            (PolicyNet::Deterministic(actor), None) => actor.forward(&o)?.action,
            (PolicyNet::Deterministic(actor), Some(rngs)) => {
                let mut actions = with_host(&actor.forward(&o)?.action, |a| a.to_vec())?;
                let normal = Normal::new(0.0, self.act_noise).map_err(|e| AlgoError::Config(e.to_string()))?;
                for (a, rng) in actions.chunks_mut(act_dim).zip(rngs) {
                    a.iter_mut().for_each(|a| *a += normal.sample(*rng));
                    self.bounds.clamp(a);
                }
                return Ok(actions);
            }
            (PolicyNet::Gaussian(actor), None) => actor.mean_action(&o)?,
            (PolicyNet::Gaussian(actor), Some(rngs)) => {
                let eps: Vec<f32> = rngs.iter_mut().flat_map(|rng| normal_draws(rng, act_dim)).collect();
                let eps = Tensor::from_vec(eps, (batch, act_dim), &Device::Cpu)?;
                actor.sample(&o, &eps)?.action
            }
        };
        Ok(with_host(&action, |a| a.to_vec())?)
    }
}

/// The actor's output scaling for `bounds`, checked against the action size.
pub(crate) fn action_scale(bounds: &ActionBounds, act_dim: usize) -> Result<ActionScale, AlgoError> {
    if bounds.low.len() != act_dim {
        return Err(AlgoError::Bounds { expected: act_dim, actual: bounds.low.len() });
    }
    Ok(ActionScale::new(&bounds.low, &bounds.high)?)
}
