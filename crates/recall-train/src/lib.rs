//! Training in one process with the paper's sequential schedule (Spinning Up's): act
//! `update_every` steps, then do as many updates; test deterministically every epoch. The
//! pieces it shares with the distributed roles (rollout, seeds, statistics, the run
//! directory) are `recall-run`'s.
#![forbid(unsafe_code)]

pub mod trainer;

pub use trainer::{TrainError, Trainer};
