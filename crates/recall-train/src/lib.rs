//! Training in one process with the paper's sequential schedule (Spinning Up's): act
//! `update_every` steps, then do as many updates; test deterministically every epoch.
//!
//! Layout:
//! - [`seeds`]: every random stream of a run, derived from its one seed;
//! - [`rollout`]: an episode in progress: the env, the history window, acting, testing;
//! - [`stats`]: per-epoch statistics and the Spinning Up `progress.txt` columns;
//! - [`run_dir`]: the run directory (config, progress table, metrics log, checkpoints);
//! - [`trainer`]: the schedule itself.
//!
//! The rollout and statistics pieces are what the Zenoh roles reuse, so that the
//! distributed run computes the same numbers.
#![forbid(unsafe_code)]

pub mod rollout;
pub mod run_dir;
pub mod seeds;
pub mod stats;
pub mod trainer;

pub use rollout::{EpisodeRunner, PolicyRows, StepRecord, TestEpisode};
pub use run_dir::RunDir;
pub use seeds::Seeds;
pub use stats::{EpochRecord, EpochStats};
pub use trainer::{Observer, Progress, TrainError, Trainer};
