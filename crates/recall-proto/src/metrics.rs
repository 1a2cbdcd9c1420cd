//! The JSON metrics every role publishes on `metrics/<role>/<id>`. One object per
//! message: the common fields `run`, `role`, `id`, `time` (seconds since the Unix epoch)
//! and `kind`, then the fields of that kind. Any Zenoh client can read them without our
//! code; `docs/protocol.md` lists every kind and field.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metric {
    pub run: String,
    pub role: String,
    pub id: String,
    pub time: f64,
    #[serde(flatten)]
    pub body: MetricBody,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MetricBody {
    /// Actor: a training episode ended.
    Episode {
        episode: u64,
        #[serde(rename = "return")]
        ret: f64,
        length: u32,
        /// Steps this actor has taken in all.
        actor_steps: u64,
        params_version: u64,
    },
    /// Actor, about once a second.
    Actor {
        steps: u64,
        episodes: u64,
        params_version: u64,
        steps_per_sec: f64,
        /// Environment instances that stopped answering, so far.
        env_timeouts: u64,
        rejected: u64,
        /// Transitions sent to the replay server (each counted once, however often sent).
        #[serde(default)]
        sent: u64,
        /// Transitions sent and not yet acknowledged.
        #[serde(default)]
        unacked: u64,
        /// Chunks sent again for want of an acknowledgement.
        #[serde(default)]
        resent: u64,
        /// Transitions dropped unacknowledged because more than `node.unacked_limit` waited.
        #[serde(default)]
        dropped_unacked: u64,
        /// From the learner publishing the parameters held to the actor holding the policy
        /// built from them, in milliseconds (0 before any).
        #[serde(default)]
        params_latency_ms: f64,
    },
    /// Env server, about once a second.
    Env { instances: u32, claimed: u32, steps: u64, rejected: u64 },
    /// Replay server, about once a second.
    Replay {
        size: u64,
        inserted: u64,
        sampled: u64,
        insert_rate: f64,
        sample_rate: f64,
        /// Episodes stored as truncated because their actor vanished or lost its env.
        cut_short: u64,
        /// Messages refused (malformed, wrong version, non-finite), so far.
        rejected: u64,
        /// Transitions stored from each actor, by actor id.
        #[serde(default)]
        stored_by_actor: BTreeMap<String, u64>,
        /// Chunks that came again (resent before their acknowledgement) and were not stored again.
        #[serde(default)]
        duplicates: u64,
        /// Chunks never received: numbers the actors skipped (dropped by them, unacknowledged).
        #[serde(default)]
        gaps: u64,
        /// Transitions that came after the step budget was stored.
        #[serde(default)]
        over_budget: u64,
        /// Snapshots written since this server started.
        #[serde(default)]
        snapshots: u64,
        /// Async: the batches the learner has drawn per transition stored beyond
        /// `update_after`, the ratio the rate limiter holds (0 before any).
        #[serde(default)]
        samples_per_insert: f64,
        /// Chunks held back (unstored, their actors waiting) until the learner catches up
        /// or their actor's rate allows.
        #[serde(default)]
        held: u64,
        /// Chunks held because their actor sent faster than `replay.max_actor_rate`, so far.
        #[serde(default)]
        rate_held: u64,
        /// Chunks dropped unacknowledged because too many waited (their actors send them
        /// again), so far.
        #[serde(default)]
        turned_away: u64,
    },
    /// Replay server: the run's step count passed the end of an epoch. Carries the
    /// training episodes that ended in it; evaluators test `params_version`.
    Epoch {
        epoch: u64,
        env_steps: u64,
        /// The version the actor whose transitions closed the epoch was acting with.
        params_version: u64,
        /// The updates the parameters tested for this epoch must include: under sync what
        /// the sequential trainer had done by then; under async what the epoch's steps owe
        /// less the rate tolerance, and for the last epoch every update the budget owes.
        min_updates: u64,
        /// The batches the learner had drawn per transition stored beyond `update_after`
        /// when the epoch ended.
        #[serde(default)]
        samples_per_insert: f64,
        train_returns: Vec<f64>,
        train_lengths: Vec<u32>,
        /// The run's step budget is reached; this is the last epoch.
        last: bool,
    },
    /// Learner, about once a second.
    Learner {
        updates: u64,
        updates_per_sec: f64,
        /// Share of the time since the last report the learner spent waiting for batches.
        wait_share: f64,
        params_version: u64,
        skipped_non_finite: u64,
        rejected: u64,
    },
    /// Learner: what updates did, attributed to the epoch of their batches.
    Updates { epoch: u64, updates: u64, reports: Vec<UpdateMetrics> },
    /// Evaluator: deterministic test episodes of one parameter version.
    Test {
        epoch: u64,
        env_steps: u64,
        params_version: u64,
        updates: u64,
        returns: Vec<f64>,
        lengths: Vec<u32>,
        /// Per test episode, the distance travelled (m) for tasks that travel.
        distances: Vec<Option<f32>>,
        last: bool,
    },
    /// Recorder (whoever writes the run's progress table): the run is over, its last
    /// epoch tested and written (`over`), or this recorder was stopped and a resumed
    /// learner may go on with the run (not `over`).
    Finished {
        updates: u64,
        env_steps: u64,
        reason: String,
        #[serde(default = "over_by_default")]
        over: bool,
    },
}

/// A `finished` metric without `over` (from before the field) ended its run.
fn over_by_default() -> bool {
    true
}

/// What one learner update measured (the algorithm's update report). Fields of
/// updates skipped for a non-finite value are zero.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateMetrics {
    pub loss_q: f32,
    pub loss_pi: Option<f32>,
    pub q1: f32,
    pub q2: Option<f32>,
    pub act_memory: Option<f32>,
    pub q1_memory: Option<f32>,
    pub q2_memory: Option<f32>,
    pub act_memory_range: Option<(f32, f32)>,
    pub q1_memory_range: Option<(f32, f32)>,
    pub q2_memory_range: Option<(f32, f32)>,
    pub act_saturation: Option<f32>,
    pub entropy: Option<f32>,
    pub alpha: Option<f32>,
    pub skipped_non_finite: bool,
}

impl Metric {
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("metrics are plain data")
    }

    pub fn from_json(bytes: &[u8]) -> Result<Self, serde_json::Error> {
        serde_json::from_slice(bytes)
    }
}
