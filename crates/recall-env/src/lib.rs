//! Environments for Recall: the [`Env`] trait every task implements, the tasks
//! themselves, the POMDP sensor models of the paper, and the registry that builds
//! a task with its sensor model from a name such as `Pendulum/POMDP-FLK(0.2)`.
//!
//! Layout:
//! - [`env`](mod@env): the `Env` trait, a step's outcome and a task's [`TaskSpec`];
//! - [`tasks`]: one file per task (`pendulum.rs`, `hopper.rs`, ...) and the physics they share;
//! - [`sensor`]: POMDP-RV / -FLK / -RN / -RSM as composable stages;
//! - [`registry`]: task names, their parsing and construction;
//! - [`signature`]: a task's dynamics signature, which tells runs made on other dynamics.
//!
//! Nothing here knows about networks, replay or Zenoh.
#![forbid(unsafe_code)]

pub mod env;
pub mod registry;
pub mod sensor;
pub mod signature;
pub mod tasks;

pub use env::{ActionBounds, Env, EnvError, Step, TaskSpec};
pub use registry::{RegistryError, TaskId, build, known_tasks};
pub use sensor::{SensorError, SensorModel, SensorStage};
pub use signature::{dynamics_signature, signature_difference};
