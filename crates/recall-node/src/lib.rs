//! Recall's roles over Zenoh, and the all-in-one run that hosts them all in one process.
//!
//! - [`connection`]: the connection flags every role shares, turned into a Zenoh config;
//! - [`access`]: what each role's user may do on a secured router;
//! - [`context`]: a role's run context (session, keys, config), publishing and decoding
//!   messages, rejection counters, metrics, stopping;
//! - [`convert`]: between the protocol's batches and update reports and the algorithms';
//! - [`schedule`]: how many batches the replay server may hand out (sync and async);
//! - [`env_server`], [`actor`], [`replay`], [`learner`], [`evaluator`]: the roles;
//! - [`remote_env`]: an env server's instance as an actor claims and steps it;
//! - [`params`]: the parameter snapshots an actor or evaluator receives;
//! - [`outbox`]: an actor's chunks until the replay server acknowledges them;
//! - [`recorder`]: turns a run's metrics into its progress table (whoever records the
//!   run also stops it at the end);
//! - [`all_in_one`]: every role as a thread on one session, as `recall train` runs them.
//!
//! Roles know nothing of candle internals and algorithms nothing of Zenoh: a role calls
//! `recall-algo` and `recall-replay` exactly as the single-process trainer does.
#![forbid(unsafe_code)]

pub mod access;
pub mod actor;
pub mod all_in_one;
pub mod connection;
pub mod context;
pub mod convert;
pub mod env_server;
pub mod evaluator;
pub mod learner;
pub mod outbox;
pub mod params;
pub mod recorder;
pub mod remote_env;
pub mod replay;
pub mod schedule;

pub use connection::{Connection, Mode};
pub use context::{Role, RunContext, StopSignal};
