//! The critic `Q(o, a, h) = PI(ME(h) ++ CFE(o ++ a))` of LSTM-TD3 and `Q(o, a) = MLP(o ++ a)`
//! of the baselines, with a scalar identity output. Each critic owns all its branches; nothing
//! is shared with the actor or the other critic.
//!
//! Parameters under the critic's prefix (`critic1`, `critic2`): LSTM-TD3 `memory.*`,
//! `current.*`, `integrate.{k}.*`, `integrate.out.*`; baselines `mlp.{k}.*`, `mlp.out.*`.
//!
//! | tensor | shape |
//! | --- | --- |
//! | action input | `[B, A]` |
//! | `Q` | `[B]` |
//! | extracted memory | `[B, H]` (LSTM-TD3 only) |

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use crate::actor::last_mlp;
use crate::input::Observation;
use crate::mlp::{Mlp, mlp};
use crate::perception::Perception;
use crate::spec::NetSpec;

/// A Q-network.
#[derive(Debug, Clone)]
pub struct Critic {
    perception: Perception,
    value: Mlp,
}

/// A critic's output.
#[derive(Debug, Clone)]
pub struct Valued {
    /// `[B]`.
    pub q: Tensor,
    /// `[B, H]`: `ME(h)`, for recurrent critics.
    pub memory: Option<Tensor>,
}

impl Critic {
    /// The critic of `spec`; `vb` carries the critic's prefix.
    pub fn new(spec: &NetSpec, vb: VarBuilder) -> Result<Self> {
        let (perception, width) = Perception::new(spec, true, &vb)?;
        let (name, hidden) = last_mlp(spec);
        let value = mlp(width, hidden, Some(1), vb.pp(name))?;
        Ok(Self { perception, value })
    }

    /// `Q(o, a, h)` for a batch of actions `[B, A]`.
    pub fn forward(&self, obs: &Observation, action: &Tensor) -> Result<Valued> {
        let perceived = self.perception.forward(obs, Some(action))?;
        let q = self.value.forward(&perceived.features)?.squeeze(1)?;
        Ok(Valued { q, memory: perceived.memory })
    }
}
