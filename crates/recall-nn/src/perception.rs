//! What an actor or critic feeds its last MLP (PI for LSTM-TD3, the whole MLP for the
//! baselines): for LSTM-TD3 `ME(h) ++ CFE(o)` (actor) or `ME(h) ++ CFE(o ++ a)` (critic),
//! with `o` (`o ++ a`) in place of CFE for Full−CFE; for the baselines `o` or `o ++ a`
//! (TD3-OW: `o` and its window, then `a`).
//!
//! Parameters under the network's prefix: `memory.*` (see [`crate::memory`]) and
//! `current.{k}.*`.
//!
//! | tensor | shape |
//! | --- | --- |
//! | `ME(h)` | `[B, H]` |
//! | `CFE(o)`, `CFE(o ++ a)` | `[B, C]` (`C` = last CFE width) |
//! | output | `[B, H + C]`; baselines `[B, O (+ A)]` |

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use crate::input::Observation;
use crate::memory::{Memory, memory};
use crate::mlp::{Mlp, mlp};
use crate::spec::{Body, NetSpec};

/// The branches before a network's last MLP.
#[derive(Debug, Clone)]
pub(crate) enum Perception {
    /// The baselines read their input directly.
    Direct,
    /// LSTM-TD3: memory extraction and, unless Full−CFE, current feature extraction.
    Recurrent { memory: Memory, current: Option<Mlp> },
}

/// The features with the extracted memory, when there is one.
pub(crate) struct Perceived {
    /// `[B, width]`.
    pub(crate) features: Tensor,
    /// `[B, H]`: `ME(h)`.
    pub(crate) memory: Option<Tensor>,
}

impl Perception {
    /// The branches of `spec` for an actor (`with_action = false`) or a critic, and the
    /// width of their output.
    pub(crate) fn new(spec: &NetSpec, with_action: bool, vb: &VarBuilder) -> Result<(Self, usize)> {
        let current_in = spec.current_dim() + if with_action { spec.act_dim } else { 0 };
        match &spec.body {
            Body::Mlp { .. } | Body::Window { .. } => Ok((Perception::Direct, current_in)),
            Body::Recurrent(r) => {
                let memory =
                    memory(spec.step_dim(r.past_actions), &r.memory_pre, r.cell, r.memory_size, vb.pp("memory"))?;
                let current =
                    r.current_feature.then(|| mlp(current_in, &r.current, None, vb.pp("current"))).transpose()?;
                let current_width = current.as_ref().map_or(current_in, Mlp::out_dim);
                Ok((Perception::Recurrent { memory, current }, r.memory_size + current_width))
            }
        }
    }

    pub(crate) fn forward(&self, obs: &Observation, action: Option<&Tensor>) -> Result<Perceived> {
        let current = match action {
            Some(a) => Tensor::cat(&[&obs.current, a], 1)?,
            None => obs.current.clone(),
        };
        match self {
            Perception::Direct => Ok(Perceived { features: current, memory: None }),
            Perception::Recurrent { memory, current: cfe } => {
                let Some(history) = &obs.history else {
                    candle_core::bail!("a recurrent network needs an observation uploaded with its history")
                };
                let me = memory.forward(history)?;
                let cf = match cfe {
                    Some(cfe) => cfe.forward(&current)?,
                    None => current,
                };
                Ok(Perceived { features: Tensor::cat(&[&me, &cf], 1)?, memory: Some(me) })
            }
        }
    }
}
