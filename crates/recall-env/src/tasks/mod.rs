//! The tasks, one file each. Every task implements [`crate::Env`] and publishes a
//! [`crate::TaskSpec`] that says which observation entries are velocities.
//!
//! The PyBullet-style tasks are simulated with rapier3d: [`physics`] holds the world,
//! stepping and joint plumbing they share, [`locomotion`] the observation and reward of
//! PyBullet's walkers (Hopper, HalfCheetah, Walker2D, Ant).

pub mod ant;
pub mod half_cheetah;
pub mod hopper;
pub mod inverted_double_pendulum;
pub mod inverted_pendulum;
pub mod locomotion;
pub mod pendulum;
pub mod physics;
pub mod walker2d;

pub use inverted_double_pendulum::InvertedDoublePendulum;
pub use inverted_pendulum::InvertedPendulum;
pub use pendulum::Pendulum;
