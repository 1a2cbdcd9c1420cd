//! Every binary message of the protocol. Each type names its [`Kind`] (the envelope's
//! message-kind byte) and checks that the floats it carries are finite, so a decoded
//! message never carries a NaN into a role.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The message-kind byte of the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    ClaimRequest = 1,
    ClaimReply = 2,
    EnvCommand = 3,
    EnvReply = 4,
    TransitionChunk = 5,
    SampleRequest = 6,
    SampleReply = 7,
    ParamSnapshot = 8,
    Control = 9,
    InsertAck = 10,
}

impl Kind {
    pub fn from_byte(byte: u8) -> Option<Kind> {
        use Kind::*;
        [
            ClaimRequest,
            ClaimReply,
            EnvCommand,
            EnvReply,
            TransitionChunk,
            SampleRequest,
            SampleReply,
            ParamSnapshot,
            Control,
            InsertAck,
        ]
        .into_iter()
        .find(|k| *k as u8 == byte)
    }
}

/// A type that travels in the envelope.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: Kind;

    /// What is wrong with a decoded value, if anything: a non-finite float, or arrays
    /// whose sizes disagree.
    fn problem(&self) -> Option<Problem>;
}

/// Why a well-formed message is still refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Problem {
    NonFinite(&'static str),
    Inconsistent(String),
}

fn first_non_finite(fields: &[(&'static str, &[f32])]) -> Option<Problem> {
    fields.iter().find(|(_, values)| values.iter().any(|v| !v.is_finite())).map(|(name, _)| Problem::NonFinite(name))
}

/// Actor → env servers (query on `env/claim`): "give me a free instance".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClaimRequest {
    /// The actor's id, as in its liveliness token `alive/actor/<id>`.
    pub actor: String,
}

/// The task an instance runs, as the actor needs it to act.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSpecMsg {
    pub name: String,
    pub obs_dim: u32,
    pub act_dim: u32,
    pub action_low: Vec<f32>,
    pub action_high: Vec<f32>,
    pub max_episode_steps: u32,
}

/// Env server → actor: the instance reserved for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClaimReply {
    pub env_id: String,
    pub spec: TaskSpecMsg,
}

/// Actor → env (`env/<id>/action`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvCommand {
    /// The actor that holds the claim; commands from anyone else are refused.
    pub actor: String,
    pub episode: u64,
    /// Steps taken in the episode before this command (0 for a reset).
    pub step: u32,
    pub command: StepCommand,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StepCommand {
    /// Start an episode whose randomness comes from `seed` alone.
    Reset { seed: u64 },
    /// Apply an action.
    Act(Vec<f32>),
    /// The actor is done with the instance.
    Release,
}

/// Env → actor (`env/<id>/step`): the answer to one command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvReply {
    pub episode: u64,
    /// Equal to the command's `step`.
    pub step: u32,
    pub outcome: StepOutcome,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StepOutcome {
    /// The observation after the command; `reward`, `terminated`, `truncated` and
    /// `distance` are those of the step (zero, false and `None` after a reset).
    Observed { obs: Vec<f32>, reward: f64, terminated: bool, truncated: bool, distance: Option<f32> },
    /// The command could not be carried out (a simulator NaN, a bad action size, a
    /// claim held by someone else); the episode cannot go on.
    Failed { reason: String },
}

/// Actor → replay (`replay/insert`): consecutive transitions of one episode.
/// Arrays are row-major: `obs` and `next_obs` hold `len × obs_dim` entries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionChunk {
    pub actor: String,
    /// A random number the actor draws when it starts: chunks of another life of the same
    /// actor id are new even where their `seq` repeats.
    pub life: u64,
    /// The actor's count of chunks sent in this life, from 0. A chunk sent again keeps its
    /// number, so the replay server stores each one once.
    pub seq: u64,
    /// The oldest chunk number the actor still keeps: those below it were acknowledged, or
    /// dropped unacknowledged and will never come.
    pub oldest_kept: u64,
    /// The actor's own episode counter; the replay server keys episodes by
    /// (actor, life, episode).
    pub episode: u64,
    /// The parameter version the actor acted with at the end of the chunk.
    pub params_version: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// Set when the episode ended inside this chunk: its return and length as the actor
    /// counted them.
    pub episode_end: Option<EpisodeSummary>,
    /// The episode was cut short (env lost, simulator NaN): mark its last stored
    /// transition truncated. Carries no transitions when set alone.
    pub cut_short: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    pub ret: f64,
    pub len: u32,
}

impl TransitionChunk {
    /// A chunk with no transitions yet, of `actor`'s episode `episode`.
    /// `life`, `seq` and `oldest_kept` are 0: the actor numbers a chunk when it sends it.
    pub fn empty(actor: &str, episode: u64, params_version: u64, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            actor: actor.to_string(),
            life: 0,
            seq: 0,
            oldest_kept: 0,
            episode,
            params_version,
            obs_dim: obs_dim as u32,
            act_dim: act_dim as u32,
            obs: Vec::new(),
            act: Vec::new(),
            reward: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            episode_end: None,
            cut_short: false,
        }
    }

    /// Transitions in the chunk.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// The sizes of every array agree with `len()` and the dimensions.
    pub fn consistent(&self) -> bool {
        let (n, o, a) = (self.len(), self.obs_dim as usize, self.act_dim as usize);
        self.obs.len() == n * o
            && self.next_obs.len() == n * o
            && self.act.len() == n * a
            && self.terminated.len() == n
            && self.truncated.len() == n
    }
}

/// Replay → actor (`replay/ack/<actor>`): every chunk of `life` numbered below `below` is
/// stored (and, when the replay server keeps a data directory, written to its journal), so
/// the actor may forget them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InsertAck {
    pub life: u64,
    pub below: u64,
    /// The run's step budget is stored: nothing more will be, so the actor stops acting.
    pub budget_stored: bool,
    /// Wait before sending more: the learner is more than the rate tolerance behind what is
    /// stored, and the replay server holds chunks back until it catches up.
    pub hold: bool,
}

/// Learner → replay (query on `replay/sample`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRequest {
    pub batch_size: u32,
    pub history_length: u32,
    /// Batches the learner has received in the whole run (a resumed learner starts from its
    /// checkpoint's count). The replay server limits the rate and ends the run by this count,
    /// not by what it handed out, so batches lost with a killed learner, or with a reply that
    /// came after the query's timeout, are owed again.
    pub drawn: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(
    clippy::large_enum_variant,
    reason = "a reply is built once per batch and moved a few times; its arrays are on the heap anyway"
)]
pub enum SampleReply {
    Batch(BatchMsg),
    /// The rate limiter or the minimum size holds sampling back; ask again later.
    NotYet {
        inserted: u64,
    },
    /// The run's step budget is inserted and its updates are all sampled.
    Finished {
        inserted: u64,
    },
}

/// A mini-batch with histories, laid out as `recall_replay::Batch` (row-major; histories
/// `[B, L, ·]` right-padded with zeros after each row's length).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchMsg {
    /// Transitions inserted into the store when the batch was drawn.
    pub inserted: u64,
    pub batch_size: u32,
    pub history_length: u32,
    pub obs_dim: u32,
    pub act_dim: u32,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub rew: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<f32>,
    pub hist_obs: Vec<f32>,
    pub hist_act: Vec<f32>,
    pub hist_len: Vec<u32>,
    pub next_hist_obs: Vec<f32>,
    pub next_hist_act: Vec<f32>,
    pub next_hist_len: Vec<u32>,
}

impl BatchMsg {
    pub fn consistent(&self) -> bool {
        let (b, l, o, a) = (
            self.batch_size as usize,
            self.history_length.max(1) as usize,
            self.obs_dim as usize,
            self.act_dim as usize,
        );
        self.obs.len() == b * o
            && self.next_obs.len() == b * o
            && self.act.len() == b * a
            && self.rew.len() == b
            && self.terminated.len() == b
            && self.hist_obs.len() == b * l * o
            && self.next_hist_obs.len() == b * l * o
            && self.hist_act.len() == b * l * a
            && self.next_hist_act.len() == b * l * a
            && self.hist_len.len() == b
            && self.next_hist_len.len() == b
    }
}

/// Learner → actors (`params/actor`): the actor network as safetensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSnapshot {
    /// Increases by one with every snapshot the learner publishes, from the learner's start
    /// time in Unix seconds × 2^32, so a restarted learner's snapshots are newer.
    pub version: u64,
    /// Critic updates the learner had applied.
    pub updates: u64,
    /// Read in one copy, not byte by byte (the wire bytes are those of a `Vec<u8>`).
    #[serde(with = "serde_bytes")]
    pub safetensors: Vec<u8>,
}

/// Operator → everyone (`control`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Control {
    /// Finish what is in hand and exit.
    Stop { reason: String },
    /// Replay servers write a snapshot of their store now; everyone else ignores it.
    Snapshot,
}

impl Message for ClaimRequest {
    const KIND: Kind = Kind::ClaimRequest;
    fn problem(&self) -> Option<Problem> {
        None
    }
}

impl Message for ClaimReply {
    const KIND: Kind = Kind::ClaimReply;
    /// The actor indexes and samples the bounds per action entry, so they must have
    /// `act_dim` entries each and `low <= high`.
    fn problem(&self) -> Option<Problem> {
        let spec = &self.spec;
        let (low, high) = (&spec.action_low, &spec.action_high);
        if low.len() != spec.act_dim as usize || high.len() != spec.act_dim as usize {
            return Some(Problem::Inconsistent(format!(
                "{} action_low and {} action_high entries for act_dim {}",
                low.len(),
                high.len(),
                spec.act_dim
            )));
        }
        if let Some(problem) = first_non_finite(&[("spec.action_low", low), ("spec.action_high", high)]) {
            return Some(problem);
        }
        low.iter()
            .zip(high)
            .position(|(lo, hi)| lo > hi)
            .map(|i| Problem::Inconsistent(format!("action bound {i}: low {} above high {}", low[i], high[i])))
    }
}

impl Message for EnvCommand {
    const KIND: Kind = Kind::EnvCommand;
    fn problem(&self) -> Option<Problem> {
        match &self.command {
            StepCommand::Act(action) => first_non_finite(&[("command.action", action)]),
            StepCommand::Reset { .. } | StepCommand::Release => None,
        }
    }
}

impl Message for EnvReply {
    const KIND: Kind = Kind::EnvReply;
    fn problem(&self) -> Option<Problem> {
        match &self.outcome {
            StepOutcome::Observed { reward, .. } if !reward.is_finite() => Some(Problem::NonFinite("outcome.reward")),
            StepOutcome::Observed { distance: Some(distance), .. } if !distance.is_finite() => {
                Some(Problem::NonFinite("outcome.distance"))
            }
            StepOutcome::Observed { obs, .. } => first_non_finite(&[("outcome.obs", obs)]),
            StepOutcome::Failed { .. } => None,
        }
    }
}

impl Message for TransitionChunk {
    const KIND: Kind = Kind::TransitionChunk;
    fn problem(&self) -> Option<Problem> {
        if !self.consistent() {
            return Some(Problem::Inconsistent(format!(
                "{} rewards but {} obs, {} act and {} next_obs entries for obs_dim {} and act_dim {}",
                self.len(),
                self.obs.len(),
                self.act.len(),
                self.next_obs.len(),
                self.obs_dim,
                self.act_dim
            )));
        }
        if self.episode_end.is_some_and(|e| !e.ret.is_finite()) {
            return Some(Problem::NonFinite("episode_end.ret"));
        }
        first_non_finite(&[
            ("obs", &self.obs),
            ("act", &self.act),
            ("reward", &self.reward),
            ("next_obs", &self.next_obs),
        ])
    }
}

impl Message for SampleRequest {
    const KIND: Kind = Kind::SampleRequest;
    fn problem(&self) -> Option<Problem> {
        None
    }
}

impl Message for SampleReply {
    const KIND: Kind = Kind::SampleReply;
    fn problem(&self) -> Option<Problem> {
        let SampleReply::Batch(b) = self else { return None };
        if !b.consistent() {
            return Some(Problem::Inconsistent("batch arrays do not match its sizes".into()));
        }
        first_non_finite(&[
            ("batch.obs", &b.obs),
            ("batch.act", &b.act),
            ("batch.rew", &b.rew),
            ("batch.next_obs", &b.next_obs),
            ("batch.terminated", &b.terminated),
            ("batch.hist_obs", &b.hist_obs),
            ("batch.hist_act", &b.hist_act),
            ("batch.next_hist_obs", &b.next_hist_obs),
            ("batch.next_hist_act", &b.next_hist_act),
        ])
    }
}

impl Message for ParamSnapshot {
    const KIND: Kind = Kind::ParamSnapshot;
    /// The floats are inside the safetensors bytes: every tensor must be finite f32.
    fn problem(&self) -> Option<Problem> {
        if data_ends_beyond(&self.safetensors) {
            return Some(Problem::Inconsistent("unreadable safetensors: tensor data ends beyond the buffer".into()));
        }
        let tensors = match safetensors::SafeTensors::deserialize(&self.safetensors) {
            Ok(tensors) => tensors,
            Err(e) => return Some(Problem::Inconsistent(format!("unreadable safetensors: {e}"))),
        };
        for (name, view) in tensors.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                return Some(Problem::Inconsistent(format!("tensor `{name}` is {:?}, not F32", view.dtype())));
            }
            let finite = view.data().chunks_exact(4).all(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite());
            if !finite {
                return Some(Problem::NonFinite("safetensors"));
            }
        }
        None
    }
}

/// Whether a safetensors header declares tensor data ending past the buffer. safetensors
/// 0.8 adds the declared data size to the header size unchecked, so offsets near
/// `usize::MAX` overflow (a panic with overflow checks on) instead of failing; such a
/// buffer is refused here first. Anything else unreadable is left to safetensors to report.
fn data_ends_beyond(buffer: &[u8]) -> bool {
    let Some(header_size) = buffer.first_chunk::<8>().map(|n| u64::from_le_bytes(*n)) else { return false };
    let Some(header) = usize::try_from(header_size).ok().and_then(|n| buffer.get(8..n.checked_add(8)?)) else {
        return false;
    };
    let Ok(entries) = serde_json::from_slice::<std::collections::HashMap<String, serde_json::Value>>(header) else {
        return false;
    };
    entries.values().filter_map(|info| info.get("data_offsets")?.get(1)?.as_u64()).any(|end| end > buffer.len() as u64)
}

impl Message for InsertAck {
    const KIND: Kind = Kind::InsertAck;
    fn problem(&self) -> Option<Problem> {
        None
    }
}

impl Message for Control {
    const KIND: Kind = Kind::Control;
    fn problem(&self) -> Option<Problem> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kind_bytes_round_trip_and_unknown_bytes_are_none() {
        for byte in 1..=10 {
            assert_eq!(Kind::from_byte(byte).map(|k| k as u8), Some(byte));
        }
        assert_eq!(Kind::from_byte(0), None);
        assert_eq!(Kind::from_byte(11), None);
    }
}
