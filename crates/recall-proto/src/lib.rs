//! Recall's wire protocol, shared by every role and by clients in other languages:
//!
//! - [`keys`]: the Zenoh key expressions under `recall/<run>/`;
//! - [`messages`]: every binary message, and the finiteness check each one passes;
//! - [`codec`]: the versioned envelope around serde + bincode 2, with a size limit;
//! - [`metrics`]: the JSON metrics anyone can subscribe to.
//!
//! `docs/protocol.md` documents all of it byte by byte.
#![forbid(unsafe_code)]

pub mod codec;
pub mod keys;
pub mod messages;
pub mod metrics;

pub use codec::{DecodeError, MAGIC, MAX_MESSAGE_BYTES, PROTOCOL_VERSION, decode, encode};
pub use keys::{BadKeyChunk, Keys, check_chunk};
pub use messages::{
    BatchMsg, ClaimReply, ClaimRequest, Control, EnvCommand, EnvReply, EpisodeSummary, InsertAck, Kind, Message,
    ParamSnapshot, Problem, SampleReply, SampleRequest, StepCommand, StepOutcome, TaskSpecMsg, TransitionChunk,
};
pub use metrics::{Metric, MetricBody, UpdateMetrics};
