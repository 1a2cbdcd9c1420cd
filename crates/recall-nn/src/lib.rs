//! The networks of LSTM-TD3 and its baselines, on candle's CPU backend.
//!
//! LSTM-TD3's actor is `mu(o, h) = PI(ME(h) ++ CFE(o))` and its critic
//! `Q(o, a, h) = PI(ME(h) ++ CFE(o, a))` (paper, section 4): memory extraction (ME) runs
//! Linear+ReLU layers and an LSTM over the history `h`, current feature extraction (CFE) is
//! Linear+ReLU layers on the current observation (and action), and perception integration
//! (PI) is Linear+ReLU layers and the output. The baselines (TD3, DDPG, SAC, TD3-OW) use MLPs.
//!
//! # Layout
//!
//! - [`spec`]: [`NetSpec`], the architecture a run configuration asks for.
//! - [`input`]: [`Observation`], a batch of `(o, h)` uploaded for the networks.
//! - [`mlp`], [`memory`], `perception`: the layers and branches; [`actor`], [`critic`]: the networks.
//! - `recurrent`, [`kernels`]: the LSTM/GRU recurrence, the fused linear layer and the
//!   elementwise functions, as candle ops with their own backward passes.
//! - [`init`]: seeded initialisation and [`Params`]; [`checkpoint`]: safetensors files and
//!   actor snapshots.
//!
//! # Shapes
//!
//! `B` batch, `L = max(l, 1)` history window, `T <= L` steps the recurrent networks run,
//! `O` observation, `A` action, `F` history step (`O + A`, or `O` without past actions),
//! `H` memory size.
//!
//! | tensor | shape | notes |
//! | --- | --- | --- |
//! | host `obs` | `[B, O]` | `o_t` |
//! | host `hist_obs`, `hist_act` | `[B, L, O]`, `[B, L, A]` | oldest first, real steps at `0..len`, zeros after |
//! | host `hist_len` | `[B]` | `0..=L` |
//! | recurrent history | `[T·B, F]` | time-major, `T = max_b max(len_b, 1)` |
//! | TD3-OW input | `[B, O + l·F]` | `o` and the window, newest step last |
//! | action | `[B, A]` | inside the action bounds |
//! | `ME(h)` | `[B, H]` | cell output at step `max(len, 1) - 1` |
//! | `Q` | `[B]` | |
//! | SAC `log π` | `[B]` | |
//!
//! # Determinism
//!
//! Every parameter is drawn from a seeded `ChaCha8Rng` ([`SeededInit`]) and every random
//! input (noise) comes from the caller's seeded generators, so on one machine the same seed
//! gives bitwise the same networks and updates.
// The one unsafe block is the call into gemm in `kernels::matmul_into`.
#![deny(unsafe_code)]

pub mod actor;
pub mod checkpoint;
pub mod critic;
pub mod init;
pub mod input;
pub mod kernels;
pub mod memory;
pub mod mlp;
mod perception;
mod recurrent;
pub mod spec;

pub use actor::{Acted, ActionScale, Actor, GaussianActor, Sampled};
pub use checkpoint::{Checkpoint, actor_snapshot, snapshot_builder};
pub use critic::{Critic, Valued};
pub use init::{Params, SeededInit};
pub use input::{Observation, ObservationRows};
pub use spec::{Body, MemoryCell, NetSpec, RecurrentSpec};

/// What can go wrong building, feeding or saving a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("input `{what}` has {actual} floats where the network expects {expected}")]
    InputSize { what: &'static str, expected: usize, actual: usize },
    #[error("a batch needs at least one sample")]
    EmptyBatch,
    #[error("a history length of {len} does not fit the window of {window} steps")]
    HistoryTooLong { len: usize, window: usize },
    #[error("action bounds low {low:?} / high {high:?} must be finite, of equal length, with low <= high")]
    ActionBounds { low: Vec<f32>, high: Vec<f32> },
    #[error("checkpoint has no tensor `{0}`; was it written for another algorithm or architecture?")]
    MissingTensor(String),
    #[error("checkpoint tensor `{name}` has shape {found:?}, the network needs {expected:?}")]
    CheckpointShape { name: String, expected: Vec<usize>, found: Vec<usize> },
    #[error("checkpoint has no metadata `{0}`")]
    MissingMeta(String),
    #[error("checkpoint metadata `{key}` = `{value}` is not valid")]
    BadMeta { key: String, value: String },
    #[error("not a safetensors file: {0}")]
    Safetensors(safetensors::SafeTensorError),
    #[error("cannot access {path}: {reason}")]
    Io { path: String, reason: std::io::Error },
}

// Written out rather than `#[from]`, which would also make the wrapped error the `source`:
// the message already holds it, and `recall`'s `{:#}` would print it twice.
impl From<safetensors::SafeTensorError> for NnError {
    fn from(e: safetensors::SafeTensorError) -> Self {
        Self::Safetensors(e)
    }
}

#[cfg(test)]
mod tests;
