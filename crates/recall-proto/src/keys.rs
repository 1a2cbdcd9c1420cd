//! The key expressions of one run. Every key lives under `recall/<run>/`, so runs can
//! share a router; `<run>` and the ids in keys must be valid Zenoh key chunks.

/// Builds the keys of the run `run`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    run: String,
    root: String,
}

/// Why a run name or an id cannot be part of a key.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("`{0}` cannot be used in a key: use letters, digits, `-`, `_` and `.` only")]
pub struct BadKeyChunk(pub String);

/// Checks that `chunk` is a plain key chunk (no `/`, no wildcards, not empty).
pub fn check_chunk(chunk: &str) -> Result<&str, BadKeyChunk> {
    let ok = !chunk.is_empty() && chunk.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
    if ok { Ok(chunk) } else { Err(BadKeyChunk(chunk.to_string())) }
}

impl Keys {
    pub fn new(run: &str) -> Result<Self, BadKeyChunk> {
        Ok(Self { run: check_chunk(run)?.to_string(), root: format!("recall/{run}") })
    }

    /// The run name.
    pub fn run(&self) -> &str {
        &self.run
    }

    /// Actor → env: [`EnvCommand`](crate::EnvCommand)s for one instance.
    pub fn env_command(&self, env_id: &str) -> String {
        format!("{}/env/{env_id}/action", self.root)
    }

    /// Env → actor: [`EnvReply`](crate::EnvReply)s of one instance.
    pub fn env_reply(&self, env_id: &str) -> String {
        format!("{}/env/{env_id}/step", self.root)
    }

    /// Queryable of the env servers: a [`ClaimRequest`](crate::ClaimRequest) gets a
    /// [`ClaimReply`](crate::ClaimReply) from every server with a free instance.
    pub fn env_claim(&self) -> String {
        format!("{}/env/claim", self.root)
    }

    /// Actor → replay: [`TransitionChunk`](crate::TransitionChunk)s.
    pub fn replay_insert(&self) -> String {
        format!("{}/replay/insert", self.root)
    }

    /// Replay → the actor `actor`: [`InsertAck`](crate::InsertAck)s.
    pub fn replay_ack(&self, actor: &str) -> String {
        format!("{}/replay/ack/{actor}", self.root)
    }

    /// Queryable of the replay server: [`SampleRequest`](crate::SampleRequest) →
    /// [`SampleReply`](crate::SampleReply).
    pub fn replay_sample(&self) -> String {
        format!("{}/replay/sample", self.root)
    }

    /// Learner → actors and evaluators: [`ParamSnapshot`](crate::ParamSnapshot)s.
    pub fn params(&self) -> String {
        format!("{}/params/actor", self.root)
    }

    /// Queryable of the learner answering with its latest snapshot (for late joiners).
    pub fn params_latest(&self) -> String {
        format!("{}/params/latest", self.root)
    }

    /// JSON [`Metric`](crate::Metric)s of one process.
    pub fn metrics(&self, role: &str, id: &str) -> String {
        format!("{}/metrics/{role}/{id}", self.root)
    }

    /// Every metric of the run.
    pub fn all_metrics(&self) -> String {
        format!("{}/metrics/**", self.root)
    }

    /// Liveliness token of one process.
    pub fn alive(&self, role: &str, id: &str) -> String {
        format!("{}/alive/{role}/{id}", self.root)
    }

    /// Every liveliness token of a role.
    pub fn all_alive(&self, role: &str) -> String {
        format!("{}/alive/{role}/*", self.root)
    }

    /// Operator → everyone: [`Control`](crate::Control) messages.
    pub fn control(&self) -> String {
        format!("{}/control", self.root)
    }

    /// The last chunk of a key under this run (an actor's id in its liveliness key).
    pub fn last_chunk(key: &str) -> &str {
        key.rsplit('/').next().unwrap_or(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_live_under_the_run() {
        let keys = Keys::new("exp-1").unwrap();
        assert_eq!(keys.env_command("e0.3"), "recall/exp-1/env/e0.3/action");
        assert_eq!(keys.all_metrics(), "recall/exp-1/metrics/**");
        assert_eq!(Keys::last_chunk(&keys.alive("actor", "a7")), "a7");
    }

    #[test]
    fn wildcards_and_slashes_are_refused() {
        for bad in ["", "a/b", "*", "a**", "x$y", "a?"] {
            assert_eq!(Keys::new(bad), Err(BadKeyChunk(bad.to_string())), "{bad}");
        }
    }
}
