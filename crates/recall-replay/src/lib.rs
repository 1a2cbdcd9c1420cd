//! Replay for LSTM-TD3: an episode-aware store of transitions and the history windows the
//! learner and the actors share.
//!
//! The learner samples a [`Batch`] of transitions together with their histories `h_t^l` and
//! `h_{t+1}^l` (the previous `l` observation-action pairs of the same episode); an actor keeps
//! the same window for the running episode in a [`History`], so acting and training read
//! identical inputs.
//!
//! # Layout
//!
//! - [`store`]: [`EpisodeStore`], the bounded ring that keeps each episode's chain of steps
//!   while rollout workers insert interleaved episodes, and samples batches from it; its
//!   image ([`StoreHead`] and [`Piece`]s) is what the replay server's snapshots hold.
//! - [`batch`]: [`Batch`], the learner's input, with the table of every buffer's shape and the
//!   padding convention.
//! - [`history`]: [`History`], the actor's window over the running episode.

#![forbid(unsafe_code)]

pub mod batch;
pub mod history;
pub mod store;

pub use batch::Batch;
pub use history::{History, HistoryError};
pub use store::{
    EpisodeEnd, EpisodeStore, ImageError, Piece, PieceView, Restoring, SampleError, SlotCopier, StoreError, StoreHead,
    Transition,
};
