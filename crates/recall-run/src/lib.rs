//! What every run shares, whether the sequential trainer runs it in one process or the
//! roles run it over Zenoh, so both compute the same numbers:
//!
//! - [`seeds`]: every random stream of a run, derived from its one seed;
//! - [`rollout`]: an episode in progress: the env, the history window, acting, testing;
//! - [`stats`]: per-epoch statistics and the Spinning Up `progress.txt` columns;
//! - [`run_dir`]: the run directory (config, progress table, metrics log, TensorBoard
//!   events, checkpoints);
//! - [`tensorboard`]: TensorBoard event files;
//! - [`progress`]: what a run reports as it goes, to a progress bar or nothing.
#![forbid(unsafe_code)]

pub mod progress;
pub mod rollout;
pub mod run_dir;
pub mod seeds;
pub mod stats;
pub mod tensorboard;

pub use progress::{Observer, Progress};
pub use rollout::{EpisodeRunner, PolicyRows, StepRecord, TestEpisode};
pub use run_dir::RunDir;
pub use seeds::Seeds;
pub use stats::{EpochRecord, EpochStats};
