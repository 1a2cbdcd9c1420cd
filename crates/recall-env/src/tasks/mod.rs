//! The tasks, one file each. Every task implements [`crate::Env`] and publishes a
//! [`crate::TaskSpec`] that says which observation entries are velocities.

pub mod pendulum;

pub use pendulum::Pendulum;
