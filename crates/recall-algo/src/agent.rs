//! [`Agent`]: the configured algorithm behind one interface for the trainer: act, update,
//! checkpoint, snapshot.
//!
//! Checkpoint contents: the networks under their own names (`actor.…`, `critic1.…`,
//! `critic2.…`, SAC's `sac.log_alpha`), the targets under `target.`, the Adam moments under
//! `optim.actor.`, `optim.critic.` (`optim.alpha.`), and the metadata `format`, `algo`,
//! `updates`, `batches`, `skipped_non_finite`, `update_rng` (the state of the generator of
//! update-time noise), so a loaded agent acts and updates exactly as the saved one would have.
//! A checkpoint written before `batches` was saved loads with `batches` = `updates`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use recall_config::{Algorithm, RunConfig};
use recall_env::ActionBounds;
use recall_nn::{Checkpoint, actor_snapshot};
use recall_replay::Batch;

use crate::networks::{Stream, net_spec, seeded};
use crate::optim::PhaseTimes;
use crate::policy::{Policy, PolicyNet, action_scale};
use crate::sac::Sac;
use crate::td3::Td3;
use crate::{AlgoError, UpdateReport};

/// The `format` metadata of an agent checkpoint.
pub const CHECKPOINT_FORMAT: &str = "recall-agent-checkpoint/1";

/// Networks, targets, optimisers and counters of the configured algorithm.
pub struct Agent {
    learner: Learner,
    /// The trained actor's frozen view with the exploration rule.
    policy: Policy,
    /// Noise drawn inside updates (target smoothing, SAC's samples).
    update_rng: ChaCha8Rng,
    /// Updates skipped because a loss, gradient or new parameter was not finite.
    skipped: u64,
    /// Batches given to [`Agent::update`], skipped updates included (a skipped critic step
    /// does not count as an update): the count a distributed learner resumes from.
    batches: u64,
    /// The version a distributed learner last published these parameters under (0 until
    /// it does), kept in checkpoints so a resumed learner goes on from it.
    pub params_version: u64,
    /// What a caller keeps with the checkpoint besides the agent (saved as `extra.<key>`):
    /// the distributed learner's update reports of the epoch in progress.
    pub extra: BTreeMap<String, String>,
    /// Where update time went, for the learner benchmark.
    phases: PhaseTimes,
    algo: Algorithm,
}

enum Learner {
    Td3(Box<Td3>),
    Sac(Box<Sac>),
}

impl Agent {
    /// A fresh agent for a task with the given sizes; every initial parameter and every
    /// update-time noise draw derives from `config.seed`.
    pub fn new(config: &RunConfig, obs_dim: usize, act_dim: usize, bounds: &ActionBounds) -> Result<Agent, AlgoError> {
        let spec = net_spec(&config.algo, &config.network, obs_dim, act_dim);
        let scale = action_scale(bounds, act_dim)?;
        let (learner, net) = match config.algo.name {
            Algorithm::Sac => {
                let sac = Sac::new(&config.algo, spec.clone(), scale, config.seed)?;
                let net = PolicyNet::Gaussian(sac.acting_actor());
                (Learner::Sac(Box::new(sac)), net)
            }
            Algorithm::LstmTd3 | Algorithm::Td3 | Algorithm::Td3Ow => {
                let td3 = Td3::new(&config.algo, spec.clone(), scale, config.seed, config.train.threads)?;
                let net = PolicyNet::Deterministic(td3.acting_actor());
                (Learner::Td3(Box::new(td3)), net)
            }
        };
        Ok(Agent {
            learner,
            policy: Policy::new(spec, net, config.algo.act_noise, bounds.clone()),
            update_rng: seeded(config.seed, Stream::UpdateNoise),
            skipped: 0,
            batches: 0,
            params_version: 0,
            extra: BTreeMap::new(),
            phases: PhaseTimes::default(),
            algo: config.algo.name,
        })
    }

    /// The acting view of the trained actor, with the exploration rule.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// One gradient update on a batch; the TD3 family updates the actor and the targets every
    /// `policy_delay`-th applied update. A non-finite loss, gradient or new parameter skips
    /// the rest of the update, leaves every network as it was, and is counted.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateReport, AlgoError> {
        let clock = Instant::now();
        let (backward, optimiser) = (self.phases.backward, self.phases.optimiser);
        let report = match &mut self.learner {
            Learner::Td3(td3) => td3.update(batch, &mut self.update_rng, &mut self.phases)?,
            Learner::Sac(sac) => sac.update(batch, &mut self.update_rng, &mut self.phases)?,
        };
        let other = (self.phases.backward - backward) + (self.phases.optimiser - optimiser);
        self.phases.forward += clock.elapsed().saturating_sub(other);
        self.skipped += u64::from(report.skipped_non_finite);
        self.batches += 1;
        Ok(report)
    }

    /// Critic updates applied so far.
    pub fn updates(&self) -> u64 {
        match &self.learner {
            Learner::Td3(td3) => td3.updates(),
            Learner::Sac(sac) => sac.updates(),
        }
    }

    /// Batches updated on so far, skipped updates included.
    pub fn batches(&self) -> u64 {
        self.batches
    }

    /// Time spent in forward passes, backward passes and optimiser steps so far.
    pub fn phase_times(&self) -> PhaseTimes {
        self.phases
    }

    /// Updates that were (partly) skipped for a non-finite value.
    pub fn skipped_non_finite(&self) -> u64 {
        self.skipped
    }

    pub fn save_checkpoint(&self, path: &Path) -> Result<(), AlgoError> {
        let mut checkpoint = Checkpoint::new();
        match &self.learner {
            Learner::Td3(td3) => td3.save(&mut checkpoint)?,
            Learner::Sac(sac) => sac.save(&mut checkpoint)?,
        }
        checkpoint.put_meta("format", CHECKPOINT_FORMAT);
        checkpoint.put_meta("algo", algo_name(self.algo));
        checkpoint.put_meta("batches", self.batches);
        checkpoint.put_meta("params_version", self.params_version);
        for (key, value) in &self.extra {
            checkpoint.put_meta(format!("extra.{key}"), value);
        }
        checkpoint.put_meta("skipped_non_finite", self.skipped);
        checkpoint.put_meta("update_rng", encode_rng(&self.update_rng));
        Ok(checkpoint.save(path)?)
    }

    /// Restores a checkpoint written by an agent of the same configuration.
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), AlgoError> {
        let checkpoint = Checkpoint::load(path)?;
        let mismatch = |key: &str, found: &str| {
            AlgoError::Checkpoint(format!("{} has {key} `{found}`; this agent needs a matching one", path.display()))
        };
        let format = checkpoint.meta("format")?;
        if format != CHECKPOINT_FORMAT {
            return Err(mismatch("format", format));
        }
        let algo = checkpoint.meta("algo")?;
        if algo != algo_name(self.algo) {
            return Err(mismatch("algo", algo));
        }
        match &mut self.learner {
            Learner::Td3(td3) => td3.restore(&checkpoint)?,
            Learner::Sac(sac) => sac.restore(&checkpoint)?,
        }
        // Older checkpoints have no `batches`; their learners resumed from the update count.
        self.batches = match checkpoint.meta("batches") {
            Ok(_) => checkpoint.meta_parsed("batches")?,
            Err(_) => self.updates(),
        };
        self.skipped = checkpoint.meta_parsed("skipped_non_finite")?;
        // Older checkpoints have no `params_version`.
        self.params_version = checkpoint.meta_parsed("params_version").unwrap_or(0);
        self.extra = checkpoint.meta_under("extra.");
        self.update_rng = decode_rng(checkpoint.meta("update_rng")?)
            .ok_or_else(|| AlgoError::Checkpoint(format!("{}: unreadable update_rng", path.display())))?;
        Ok(())
    }

    /// The actor's parameters as safetensors bytes, for [`Policy::from_snapshot`].
    pub fn actor_snapshot(&self) -> Vec<u8> {
        let params = match &self.learner {
            Learner::Td3(td3) => td3.actor_params(),
            Learner::Sac(sac) => sac.actor_params(),
        };
        actor_snapshot(params).expect("serialising in-memory f32 parameters cannot fail")
    }

    /// The TD target a TD3-family agent would train on for `batch`.
    #[cfg(test)]
    pub(crate) fn td3_target(&self, batch: &Batch, rng: &mut ChaCha8Rng) -> Result<Vec<f32>, AlgoError> {
        let Learner::Td3(td3) = &self.learner else { panic!("td3_target needs a TD3-family agent") };
        td3.target_of_batch(batch, rng)
    }

    #[cfg(test)]
    pub(crate) fn all_params(&self) -> Vec<&recall_nn::Params> {
        match &self.learner {
            Learner::Td3(td3) => td3.all_params(),
            Learner::Sac(sac) => sac.all_params(),
        }
    }
}

fn algo_name(algo: Algorithm) -> &'static str {
    match algo {
        Algorithm::LstmTd3 => "lstm-td3",
        Algorithm::Td3 => "td3",
        Algorithm::Td3Ow => "td3-ow",
        Algorithm::Sac => "sac",
    }
}

/// `seed-hex:stream:word_pos`, a ChaCha generator's full position.
fn encode_rng(rng: &ChaCha8Rng) -> String {
    let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    format!("{seed}:{}:{}", rng.get_stream(), rng.get_word_pos())
}

fn decode_rng(text: &str) -> Option<ChaCha8Rng> {
    use rand::SeedableRng;
    let mut parts = text.split(':');
    let hex = parts.next()?;
    let stream: u64 = parts.next()?.parse().ok()?;
    let word_pos: u128 = parts.next()?.parse().ok()?;
    if hex.len() != 64 || parts.next().is_some() {
        return None;
    }
    let mut seed = [0u8; 32];
    for (k, byte) in seed.iter_mut().enumerate() {
        *byte = u8::from_str_radix(hex.get(2 * k..2 * k + 2)?, 16).ok()?;
    }
    let mut rng = ChaCha8Rng::from_seed(seed);
    rng.set_stream(stream);
    rng.set_word_pos(word_pos);
    Some(rng)
}
