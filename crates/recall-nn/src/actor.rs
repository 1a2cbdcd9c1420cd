//! Actors: the deterministic policy of the TD3 family, `mu(o, h) = PI(ME(h) ++ CFE(o))` for
//! LSTM-TD3 and `mu(o) = MLP(o)` for the baselines, its output squashed by `tanh` and scaled
//! per dimension to the action bounds; and SAC's squashed Gaussian policy (Spinning Up's
//! `SquashedGaussianMLPActor`).
//!
//! Parameters under the actor's prefix (`actor`): LSTM-TD3 `memory.*`, `current.*`,
//! `integrate.{k}.*`, `integrate.out.*`; baselines `mlp.{k}.*`, `mlp.out.*`; SAC `mlp.{k}.*`,
//! `mu.*`, `log_std.*`.
//!
//! | tensor | shape |
//! | --- | --- |
//! | action | `[B, A]`, inside `[low, high]` per dimension |
//! | extracted memory | `[B, H]` (LSTM-TD3 only) |
//! | SAC noise `ε` | `[B, A]`, `N(0, 1)`, drawn on the host |
//! | SAC `log π(a ∣ o)` | `[B]` |

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::VarBuilder;

use crate::NnError;
use crate::input::Observation;
use crate::mlp::{Linear, Mlp, linear, mlp};
use crate::perception::Perception;
use crate::spec::{Body, NetSpec};

/// How far towards a bound, as a share of the half-width, an action counts as saturated.
const SATURATED: f64 = 0.99;

/// Maps an unbounded output `x` into the action box: `low + (tanh(x) + 1) / 2 · (high - low)`.
#[derive(Debug, Clone)]
pub struct ActionScale {
    low: Tensor,
    high: Tensor,
    /// `(high + low) / 2`.
    mid: Tensor,
    /// `(high - low) / 2`.
    half: Tensor,
    /// `SATURATED · half`: how far from `mid` an action counts as saturated.
    saturated_offset: Tensor,
}

impl ActionScale {
    /// The box `[low, high]` per action dimension.
    pub fn new(low: &[f32], high: &[f32]) -> std::result::Result<Self, NnError> {
        if low.len() != high.len() || low.iter().zip(high).any(|(l, h)| !(l <= h && l.is_finite() && h.is_finite())) {
            return Err(NnError::ActionBounds { low: low.to_vec(), high: high.to_vec() });
        }
        let dev = Device::Cpu;
        let mid: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h + l) / 2.0).collect();
        let half: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h - l) / 2.0).collect();
        Ok(Self {
            low: Tensor::new(low, &dev)?,
            high: Tensor::new(high, &dev)?,
            mid: Tensor::new(mid, &dev)?,
            saturated_offset: Tensor::new(half.iter().map(|h| h * SATURATED as f32).collect::<Vec<f32>>(), &dev)?,
            half: Tensor::new(half, &dev)?,
        })
    }

    /// `[B, A]` outputs squashed into the box.
    pub fn squash(&self, x: &Tensor) -> Result<Tensor> {
        x.tanh()?.broadcast_mul(&self.half)?.broadcast_add(&self.mid)
    }

    /// The share of the `[B, A]` action entries within 1% of a bound (`|a - mid| ≥ 0.99 ·
    /// half`, where the output before the `tanh` is beyond ±2.65 and the `tanh`'s gradient
    /// is below 0.02): how much of a policy has saturated.
    pub fn saturation(&self, a: &Tensor) -> Result<f32> {
        let offset = a.detach().broadcast_sub(&self.mid)?.abs()?;
        let saturated = offset.broadcast_ge(&self.saturated_offset)?;
        saturated.to_dtype(DType::F32)?.mean_all()?.to_scalar()
    }

    /// `[B, A]` actions clamped into the box.
    pub fn clamp(&self, a: &Tensor) -> Result<Tensor> {
        a.broadcast_maximum(&self.low)?.broadcast_minimum(&self.high)
    }
}

/// The name and hidden widths of a network's last MLP: PI (`integrate`) for LSTM-TD3, the
/// whole MLP (`mlp`) for the baselines.
pub fn last_mlp(spec: &NetSpec) -> (&'static str, &[usize]) {
    match &spec.body {
        Body::Recurrent(r) => ("integrate", &r.integrate),
        Body::Mlp { hidden } | Body::Window { hidden, .. } => ("mlp", hidden),
    }
}

/// The deterministic actor of the TD3 family.
#[derive(Debug, Clone)]
pub struct Actor {
    perception: Perception,
    policy: Mlp,
    scale: ActionScale,
}

/// An actor's output.
#[derive(Debug, Clone)]
pub struct Acted {
    /// `[B, A]`.
    pub action: Tensor,
    /// `[B, H]`: `ME(h)`, for recurrent actors.
    pub memory: Option<Tensor>,
}

impl Actor {
    /// The actor of `spec`; `vb` carries the actor's prefix.
    pub fn new(spec: &NetSpec, scale: ActionScale, vb: VarBuilder) -> Result<Self> {
        let (perception, width) = Perception::new(spec, false, &vb)?;
        let (name, hidden) = last_mlp(spec);
        let policy = mlp(width, hidden, Some(spec.act_dim), vb.pp(name))?;
        Ok(Self { perception, policy, scale })
    }

    /// `mu(o, h)`.
    pub fn forward(&self, obs: &Observation) -> Result<Acted> {
        let perceived = self.perception.forward(obs, None)?;
        let action = self.scale.squash(&self.policy.forward(&perceived.features)?)?;
        Ok(Acted { action, memory: perceived.memory })
    }

    /// [`ActionScale::saturation`] of this actor's `[B, A]` actions.
    pub fn saturation(&self, action: &Tensor) -> Result<f32> {
        self.scale.saturation(action)
    }
}

/// SAC's policy: `a = squash(mu + σ ε)` with `log σ` clamped to `[-20, 2]`.
#[derive(Debug, Clone)]
pub struct GaussianActor {
    perception: Perception,
    trunk: Mlp,
    mu: Linear,
    log_std: Linear,
    scale: ActionScale,
}

/// A sampled action and its log-probability.
#[derive(Debug, Clone)]
pub struct Sampled {
    /// `[B, A]`.
    pub action: Tensor,
    /// `[B]`: `log π(a ∣ o)` of the tanh-squashed Gaussian.
    pub log_prob: Tensor,
}

const LOG_STD_MIN: f32 = -20.0;
const LOG_STD_MAX: f32 = 2.0;

impl GaussianActor {
    /// The Gaussian actor of `spec`; `vb` carries the actor's prefix.
    pub fn new(spec: &NetSpec, scale: ActionScale, vb: VarBuilder) -> Result<Self> {
        let (perception, width) = Perception::new(spec, false, &vb)?;
        let (name, hidden) = last_mlp(spec);
        let trunk = mlp(width, hidden, None, vb.pp(name))?;
        let mu = linear(trunk.out_dim(), spec.act_dim, vb.pp("mu"))?;
        let log_std = linear(trunk.out_dim(), spec.act_dim, vb.pp("log_std"))?;
        Ok(Self { perception, trunk, mu, log_std, scale })
    }

    pub(crate) fn heads(&self, obs: &Observation) -> Result<(Tensor, Tensor)> {
        let features = self.trunk.forward(&self.perception.forward(obs, None)?.features)?;
        let log_std = self.log_std.forward(&features)?.clamp(LOG_STD_MIN, LOG_STD_MAX)?;
        Ok((self.mu.forward(&features)?, log_std))
    }

    /// The deterministic (test-mode) action `squash(mu)`.
    pub fn mean_action(&self, obs: &Observation) -> Result<Tensor> {
        self.scale.squash(&self.heads(obs)?.0)
    }

    /// A reparameterised sample `u = mu + σ ε` squashed into the box, with
    /// `log π = Σ log N(u; mu, σ) - Σ 2 (log 2 - u - softplus(-2u))`, Spinning Up's
    /// numerically stable form of `log(1 - tanh(u)²)`. As in Spinning Up, the constant
    /// `-Σ log((high - low) / 2)` of the final scaling is left out.
    pub fn sample(&self, obs: &Observation, noise: &Tensor) -> Result<Sampled> {
        let (mu, log_std) = self.heads(obs)?;
        let u = (&mu + log_std.exp()?.mul(noise)?)?;
        // log N(u; mu, σ) with (u - mu) / σ = ε.
        let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let gauss = (noise.sqr()?.affine(-0.5, -half_log_2pi)? - &log_std)?.sum(1)?;
        let correction =
            (u.affine(-1.0, std::f64::consts::LN_2)? - softplus(&u.affine(-2.0, 0.0)?)?)?.affine(2.0, 0.0)?.sum(1)?;
        Ok(Sampled { action: self.scale.squash(&u)?, log_prob: (gauss - correction)? })
    }

    /// [`ActionScale::saturation`] of this actor's `[B, A]` actions.
    pub fn saturation(&self, action: &Tensor) -> Result<f32> {
        self.scale.saturation(action)
    }
}

/// `log(1 + e^x)` as `max(x, 0) + log(1 + e^-|x|)`, finite for every finite `x`.
fn softplus(x: &Tensor) -> Result<Tensor> {
    let tail = (x.abs()?.neg()?.exp()? + 1.0)?.log()?;
    x.relu()? + tail
}
