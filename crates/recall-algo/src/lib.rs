//! The learning updates of Recall: the TD3 family (LSTM-TD3 and its ablations, TD3, DDPG,
//! TD3-OW) and SAC, as pure functions of a replay [`Batch`], with no IO but checkpoint paths.
//!
//! # Layout
//!
//! - `agent`: [`Agent`], the trainer's interface: act, update, checkpoint, snapshot.
//! - `td3`: the one TD3-family update; `sac`: the SAC update.
//! - `optim`: Adam and the polyak step; `networks`: trained networks, frozen views, targets.
//! - `policy`: [`Policy`], acting alone (the agent's and a rollout worker's).
//!
//! # Batch tensors
//!
//! `B` batch, `l` history length, `L = max(l, 1)` window, `T = max_b max(len_b, 1)` steps the
//! recurrent networks run, `O` observation, `A` action, `F = O + A` (or `O` without past
//! actions), `H` memory size. Host buffers come from [`Batch`]; the tensors are built once per
//! update and shared by every network that reads them.
//!
//! | symbol | batch field | tensor | shape |
//! | --- | --- | --- | --- |
//! | `o`, `o'` | `obs`, `next_obs` | observation input | `[B, O]` (TD3-OW `[B, O + l·F]`) |
//! | `a` | `act` | action | `[B, A]` |
//! | `r` | `rew` | host | `[B]` |
//! | `d` | `terminated` | host, 1.0 only at a true terminal | `[B]` |
//! | `h`, `h'` | `hist_*`, `next_hist_*` | recurrent history, time-major | `[T·B, F]` |
//! | `len`, `len'` | `hist_len`, `next_hist_len` | steps per sample | `[B]` |
//! | `a~`, `mu(o, h)` | | target action, actor output | `[B, A]` |
//! | `Q_j(o, a, h)`, `y` | | critic output, TD target | `[B]` |
//! | `ME(h)` | | extracted memory | `[B, H]` |
//!
//! Easy to overlook: history rows are right-padded (real steps at `0..len`, oldest first) and
//! the memory is the cell output at step `max(len, 1) - 1`; with `l = 0` every history is one
//! zero step.
#![forbid(unsafe_code)]

mod agent;
mod networks;
mod optim;
mod policy;
mod sac;
mod td3;
#[cfg(test)]
mod tests;

pub use agent::{Agent, CHECKPOINT_FORMAT};
pub use optim::PhaseTimes;
pub use policy::Policy;
pub use recall_replay::Batch;

use recall_nn::{NnError, Valued};

/// What one update did, for logging.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateReport {
    /// Sum over critics of the mean squared TD error.
    pub loss_q: f32,
    /// The actor loss, when the actor was updated.
    pub loss_pi: Option<f32>,
    /// Mean `Q_1(o, a, h)` over the batch.
    pub q1: f32,
    /// Mean `Q_2(o, a, h)`, with two critics.
    pub q2: Option<f32>,
    /// Mean of the actor's extracted memory `ME(h)` (ActExtractedMemory), when the actor
    /// was updated and is recurrent.
    pub act_memory: Option<f32>,
    /// Mean of the critics' extracted memories (Q1ExtractedMemory, Q2ExtractedMemory).
    pub q1_memory: Option<f32>,
    pub q2_memory: Option<f32>,
    /// `(min, max)` of the same memories.
    pub act_memory_range: Option<(f32, f32)>,
    pub q1_memory_range: Option<(f32, f32)>,
    pub q2_memory_range: Option<(f32, f32)>,
    /// The share of the actor batch's action entries within 1% of a bound (ActSaturation),
    /// when the actor was updated: near 1, the `tanh` passes almost no gradient.
    pub act_saturation: Option<f32>,
    /// SAC: mean `-log π(ã|o)` of the policy samples.
    pub entropy: Option<f32>,
    /// SAC: the entropy coefficient used.
    pub alpha: Option<f32>,
    /// A loss, gradient or new parameter was not finite: that step and everything after it
    /// in this update were skipped, and no network changed because of it.
    pub skipped_non_finite: bool,
}

impl UpdateReport {
    fn record_critics(&mut self, valued: &[Valued]) -> Result<(), AlgoError> {
        for (k, v) in valued.iter().enumerate() {
            let (q, _, _) = networks::summary(&v.q)?;
            let memory = v.memory.as_ref().map(networks::summary).transpose()?;
            let (q_slot, mean, range) = match k {
                0 => (&mut self.q1, &mut self.q1_memory, &mut self.q1_memory_range),
                _ => (self.q2.insert(0.0), &mut self.q2_memory, &mut self.q2_memory_range),
            };
            *q_slot = q;
            *mean = memory.map(|(m, _, _)| m);
            *range = memory.map(|(_, lo, hi)| (lo, hi));
        }
        Ok(())
    }

    fn record_actor(&mut self, memory: Option<&candle_core::Tensor>) -> Result<(), AlgoError> {
        let memory = memory.map(networks::summary).transpose()?;
        self.act_memory = memory.map(|(m, _, _)| m);
        self.act_memory_range = memory.map(|(_, lo, hi)| (lo, hi));
        Ok(())
    }
}

/// What can go wrong creating, updating or restoring an agent.
#[derive(Debug, thiserror::Error)]
pub enum AlgoError {
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("batch `{what}` is {actual} where this agent needs {expected}; was the batch sampled for another task?")]
    Batch { what: &'static str, expected: usize, actual: usize },
    #[error("action bounds have {actual} dimensions, the action has {expected}")]
    Bounds { expected: usize, actual: usize },
    #[error("invalid algorithm setting: {0}")]
    Config(String),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}
