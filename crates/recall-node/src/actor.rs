//! The actor (rollout worker): claims an environment instance, keeps the history window,
//! acts with the newest parameters it holds (uniform random during its start steps,
//! with exploration noise after), and ships transitions to the replay server in chunks,
//! each kept until the replay server acknowledges it ([`Outbox`]).
//!
//! Once the replay server says the step budget is stored, it stops acting and waits for
//! the end of the run; while it says to hold (the learner is more than the rate tolerance
//! behind), it waits after each chunk until it may go on.
//!
//! Under the async schedule it waits for the learner only when the replay server holds it:
//! it acts uniformly at random
//! until it holds parameters with the updates the run's first `start_steps` steps owe
//! (however many actors share those steps), then explores with them. Under the sync
//! schedule it acts uniformly for its first `start_steps` steps and waits for the
//! parameters of every block of updates, which makes a one-actor run draw exactly what
//! the single-process trainer draws. An environment that stops answering
//! ends the episode as truncated (never terminal); the actor claims another instance.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use anyhow::Context;
use recall_algo::Policy;
use recall_config::Schedule;
use recall_env::{ActionBounds, Env, EnvError, Step, TaskSpec};
use recall_proto::{
    ClaimReply, ClaimRequest, EnvCommand, EnvReply, EpisodeSummary, MetricBody, ParamSnapshot, StepCommand,
    StepOutcome, TaskSpecMsg, TransitionChunk, encode,
};
use recall_train::rollout::{Acting, RolloutError};
use recall_train::seeds::{Seeds, Stream};
use recall_train::{EpisodeRunner, StepRecord};
use tracing::{info, warn};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::outbox::Outbox;
use crate::params::ParamsFeed;
use crate::schedule::RateLimiter;
use crate::wire::{MetricsOut, Rejections, Role, RunContext, zenoh_error};

/// The policy an actor acts with, and where it came from.
struct Held {
    version: u64,
    updates: u64,
    policy: Policy,
}

/// Runs the actor `id`, whose random streams derive from `index`.
pub fn run(context: &RunContext, id: &str, index: u64) -> anyhow::Result<()> {
    let id = id.to_string();
    let session = &context.session;
    let _alive = session
        .liveliness()
        .declare_token(context.keys.alive(Role::Actor.as_str(), &id))
        .wait()
        .map_err(zenoh_error)?;
    let mut worker = Worker::new(context, id, index)?;
    worker.wait_for_replay();
    let mut refused = 0u64;
    while !context.stop.is_stopped() && !worker.outbox.budget_stored {
        let Some(claim) = claim_instance(context, &worker.id, &worker.rejections)? else {
            if refused.is_multiple_of(20) {
                info!(actor = worker.id, "no free environment instance yet; asking again");
            }
            refused += 1;
            worker.report();
            context.wait(Duration::from_millis(500));
            continue;
        };
        info!(actor = worker.id, env = claim.env_id, "acting on an instance");
        let remote = RemoteEnv::new(context, &worker.id, claim, worker.rejections.clone())?;
        worker.act_on(Box::new(remote))?;
    }
    if worker.outbox.budget_stored {
        info!(actor = worker.id, steps = worker.steps, "the step budget is stored: acting stops");
        while context.wait(Duration::from_millis(100)) {
            worker.report();
        }
    }
    worker.outbox.settle(context, Duration::from_millis(500));
    worker.last_report = Instant::now() - Duration::from_secs(1);
    worker.report();
    Ok(())
}

struct Worker<'a> {
    context: &'a RunContext,
    id: String,
    seeds: Seeds,
    acting_rng: rand_chacha::ChaCha8Rng,
    /// Sync: this actor's uniform steps. Async: the updates the parameters must include
    /// before the actor explores with them (what the run's start steps owe).
    start_steps: u64,
    limiter: RateLimiter,
    params: ParamsFeed,
    held: Option<Held>,
    rejections: Arc<Rejections>,
    metrics: MetricsOut,
    chunk: Option<TransitionChunk>,
    outbox: Outbox,
    steps: u64,
    episodes: u64,
    env_timeouts: u64,
    started: Instant,
    last_report: Instant,
}

/// Why acting on an instance stopped.
enum Interrupted {
    /// The instance stopped answering: claim another.
    EnvLost,
    /// The run is over.
    Stopped,
}

impl<'a> Worker<'a> {
    fn new(context: &'a RunContext, id: String, index: u64) -> anyhow::Result<Self> {
        let config = &context.config;
        let seeds = Seeds::new(config.seed).worker(index);
        let rejections = Arc::new(Rejections::default());
        let params = ParamsFeed::subscribe(context, rejections.clone())?;
        let limiter = RateLimiter::new(config);
        let start_steps = match config.train.schedule {
            Schedule::Sync => config.train.start_steps as u64,
            Schedule::Async => limiter.due(config.train.start_steps as u64),
        };
        Ok(Self {
            acting_rng: seeds.rng(Stream::Acting),
            seeds,
            start_steps,
            limiter,
            params,
            held: None,
            metrics: MetricsOut::new(context, Role::Actor, &id),
            outbox: Outbox::new(context, &id, rejections.clone())?,
            rejections,
            chunk: None,
            steps: 0,
            episodes: 0,
            env_timeouts: 0,
            started: Instant::now(),
            last_report: Instant::now(),
            context,
            id,
        })
    }

    /// Transitions sent before the replay server is up would be lost.
    fn wait_for_replay(&self) {
        let key = self.context.keys.all_alive(Role::Replay.as_str());
        while !self.context.stop.is_stopped() {
            let found = self
                .context
                .session
                .liveliness()
                .get(&key)
                .timeout(Duration::from_secs(1))
                .wait()
                .ok()
                .is_some_and(|replies| replies.recv().is_ok_and(|r| r.result().is_ok()));
            if found {
                return;
            }
            info!(actor = self.id, "waiting for a replay server");
            self.context.wait(Duration::from_millis(500));
        }
    }

    /// Runs episodes on one instance until it is lost or the run stops.
    fn act_on(&mut self, env: Box<dyn Env>) -> anyhow::Result<()> {
        let spec = env.spec().clone();
        let config = &self.context.config;
        let mut runner = EpisodeRunner::new(env, config.algo.history_length_used(), config.train.max_episode_steps);
        // Stopped or lost, the caller decides whether to claim again.
        while self.episode(&mut runner, &spec)?.is_ok() {}
        Ok(())
    }

    /// One episode; the outer result is fatal, the inner one says why it ended early.
    fn episode(&mut self, runner: &mut EpisodeRunner, spec: &TaskSpec) -> anyhow::Result<Result<(), Interrupted>> {
        let episode = self.episodes;
        self.episodes += 1;
        if let Err(error) = runner.reset(episode, self.seeds.episode(Stream::TrainEpisodes, episode)) {
            warn!(actor = self.id, %error, "reset failed");
            return Ok(Err(self.lost(error)));
        }
        loop {
            if self.context.stop.is_stopped() || self.outbox.budget_stored {
                return Ok(Err(Interrupted::Stopped));
            }
            self.take_new_params(spec);
            let sync = self.context.config.train.schedule == Schedule::Sync;
            let explore = if sync {
                self.steps >= self.start_steps
            } else {
                self.held.as_ref().is_some_and(|h| h.updates >= self.start_steps)
            };
            // Sync: the sequential algorithm acts with the initial parameters, so wait for
            // them. Async: no learner yet is no reason to stop acting.
            if explore && sync && self.held.is_none() && !self.wait_for_updates(0, spec) {
                return Ok(Err(Interrupted::Stopped));
            }
            let acting = match (&self.held, explore) {
                (Some(held), true) => Acting::Explore(&held.policy, &mut self.acting_rng),
                _ => Acting::Uniform(&mut self.acting_rng),
            };
            let record = match runner.step(acting) {
                Ok(record) => record,
                Err(RolloutError::Env(error)) => {
                    warn!(actor = self.id, %error, "episode cut short");
                    self.cut_short(episode)?;
                    return Ok(Err(self.lost(error)));
                }
                Err(RolloutError::Algo(error)) => return Err(error).context("the policy failed to act"),
            };
            self.steps += 1;
            let over = record.terminated || record.truncated;
            self.push(&record);
            if over {
                let summary = EpisodeSummary { ret: runner.episode_return, len: runner.episode_len as u32 };
                self.chunk.as_mut().expect("just pushed").episode_end = Some(summary);
                self.flush()?;
                self.metrics.publish(MetricBody::Episode {
                    episode,
                    ret: summary.ret,
                    length: summary.len,
                    actor_steps: self.steps,
                    params_version: self.version(),
                });
            } else if self.chunk.as_ref().is_some_and(|c| c.len() >= self.context.config.node.chunk_size) {
                self.flush()?;
            }
            if sync {
                let (due, before) = (self.limiter.due(self.steps), self.limiter.due(self.steps - 1));
                if due > before {
                    self.flush()?;
                    if !self.wait_for_updates(due, spec) {
                        return Ok(Err(Interrupted::Stopped));
                    }
                }
            }
            self.report();
            if over {
                return Ok(Ok(()));
            }
        }
    }

    /// A reset or step failure: an instance that is silent is lost, one that refused the
    /// command (a simulator NaN) can start a new episode.
    fn lost(&mut self, error: EnvError) -> Interrupted {
        if self.context.stop.is_stopped() {
            return Interrupted::Stopped;
        }
        if matches!(error, EnvError::Unanswered { .. }) {
            self.env_timeouts += 1;
        }
        Interrupted::EnvLost
    }

    fn version(&self) -> u64 {
        self.held.as_ref().map_or(0, |h| h.version)
    }

    fn take_new_params(&mut self, spec: &TaskSpec) {
        for snapshot in self.params.drain() {
            self.hold(snapshot, spec);
        }
    }

    fn hold(&mut self, snapshot: ParamSnapshot, spec: &TaskSpec) {
        if self.held.as_ref().is_some_and(|h| h.version >= snapshot.version) {
            return;
        }
        let config = &self.context.config;
        match Policy::from_snapshot(config, spec.obs_dim, spec.act_dim, &spec.action_bounds, &snapshot.safetensors) {
            Ok(policy) => self.held = Some(Held { version: snapshot.version, updates: snapshot.updates, policy }),
            Err(error) => self.rejections.reject("params/actor", &error),
        }
    }

    /// Waits until the held parameters include `updates` updates; false if the run stopped.
    /// A snapshot's `updates` is the learner's count of batches, the count the replay
    /// server's rate limit goes by too (`SampleRequest::drawn`): a learner resumed from a
    /// checkpoint is let draw again what its predecessor drew since, up to what this waits for.
    fn wait_for_updates(&mut self, updates: u64, spec: &TaskSpec) -> bool {
        let mut asked = Instant::now() - Duration::from_secs(10);
        while self.held.as_ref().is_none_or(|h| h.updates < updates) {
            if self.context.stop.is_stopped() {
                return false;
            }
            if self.held.is_none() && asked.elapsed() > Duration::from_secs(2) {
                asked = Instant::now();
                if let Some(snapshot) = self.params.request_latest(self.context) {
                    self.hold(snapshot, spec);
                }
            }
            // Acknowledgements keep coming, and what a restarted replay server lacks is sent again.
            self.report();
            if let Some(snapshot) = self.params.next(Duration::from_millis(50)) {
                self.hold(snapshot, spec);
            }
        }
        true
    }

    fn push(&mut self, record: &StepRecord) {
        let version = self.version();
        let chunk = self.chunk.get_or_insert_with(|| {
            TransitionChunk::empty(&self.id, record.episode, version, record.obs.len(), record.act.len())
        });
        chunk.params_version = version;
        chunk.obs.extend_from_slice(&record.obs);
        chunk.act.extend_from_slice(&record.act);
        chunk.reward.push(record.reward as f32);
        chunk.next_obs.extend_from_slice(&record.next_obs);
        chunk.terminated.push(record.terminated);
        chunk.truncated.push(record.truncated);
    }

    /// Sends the chunk in hand; waits while the replay server holds chunks back.
    fn flush(&mut self) -> anyhow::Result<()> {
        match self.chunk.take() {
            Some(chunk) => self.outbox.send(self.context, chunk)?,
            None => self.outbox.poll(self.context)?,
        }
        while self.outbox.held_back && !self.outbox.budget_stored && !self.context.stop.is_stopped() {
            self.outbox.wait_for_ack(self.context, Duration::from_millis(50))?;
            self.report();
        }
        Ok(())
    }

    /// Sends what the episode has and marks its last stored transition truncated.
    fn cut_short(&mut self, episode: u64) -> anyhow::Result<()> {
        let mut chunk =
            self.chunk.take().unwrap_or_else(|| TransitionChunk::empty(&self.id, episode, self.version(), 0, 0));
        chunk.cut_short = true;
        self.outbox.send(self.context, chunk)
    }

    fn report(&mut self) {
        if self.last_report.elapsed() < Duration::from_secs(1) {
            return;
        }
        if let Err(error) = self.outbox.poll(self.context) {
            warn!(actor = self.id, %error, "could not send transitions again");
        }
        self.last_report = Instant::now();
        self.metrics.publish(MetricBody::Actor {
            steps: self.steps,
            episodes: self.episodes,
            params_version: self.version(),
            steps_per_sec: self.steps as f64 / self.started.elapsed().as_secs_f64().max(1e-9),
            env_timeouts: self.env_timeouts,
            rejected: self.rejections.count(),
            sent: self.outbox.sent,
            unacked: self.outbox.unacked(),
            resent: self.outbox.resent,
            dropped_unacked: self.outbox.dropped,
        });
    }
}

/// Asks every env server for an instance; takes the first offer and gives back the rest.
pub fn claim_instance(
    context: &RunContext,
    actor: &str,
    rejections: &Rejections,
) -> anyhow::Result<Option<ClaimReply>> {
    let request = ClaimRequest { actor: actor.to_string() };
    let replies = context
        .session
        .get(context.keys.env_claim())
        .payload(encode(&request))
        .timeout(Duration::from_secs(2))
        .wait()
        .map_err(zenoh_error)?;
    let mut claimed = None;
    while let Ok(reply) = replies.recv() {
        let Ok(sample) = reply.result() else { continue };
        let Some(offer) = rejections.decode::<ClaimReply>(&sample.payload().to_bytes(), "env/claim") else { continue };
        if claimed.is_none() {
            claimed = Some(offer);
        } else {
            let release = EnvCommand { actor: actor.to_string(), episode: 0, step: 0, command: StepCommand::Release };
            context.put(&context.keys.env_command(&offer.env_id), &release)?;
        }
    }
    Ok(claimed)
}

fn task_spec(message: &TaskSpecMsg) -> TaskSpec {
    TaskSpec {
        name: message.name.clone(),
        obs_dim: message.obs_dim as usize,
        act_dim: message.act_dim as usize,
        action_bounds: ActionBounds { low: message.action_low.clone(), high: message.action_high.clone() },
        velocity_entries: Vec::new(),
        max_episode_steps: message.max_episode_steps as usize,
    }
}

/// An instance on an env server, seen through the [`Env`] trait: every reset and step is
/// one command and one reply over Zenoh.
pub struct RemoteEnv {
    context: RunContext,
    actor: String,
    env_id: String,
    spec: TaskSpec,
    replies: Receiver<Vec<u8>>,
    _subscriber: Subscriber<()>,
    timeout: Duration,
    episode: u64,
    step: u32,
    rejections: Arc<Rejections>,
}

impl RemoteEnv {
    pub fn new(
        context: &RunContext,
        actor: &str,
        claim: ClaimReply,
        rejections: Arc<Rejections>,
    ) -> anyhow::Result<Self> {
        let (sender, replies) = channel();
        let subscriber = context
            .session
            .declare_subscriber(context.keys.env_reply(&claim.env_id))
            .callback(move |sample| {
                let _ = sender.send(sample.payload().to_bytes().into_owned());
            })
            .wait()
            .map_err(zenoh_error)?;
        Ok(Self {
            context: context.clone(),
            actor: actor.to_string(),
            spec: task_spec(&claim.spec),
            env_id: claim.env_id,
            replies,
            _subscriber: subscriber,
            timeout: Duration::from_millis(context.config.node.env_timeout_ms),
            episode: 0,
            step: 0,
            rejections,
        })
    }

    /// Sends one command and waits for its reply (stale replies are skipped).
    fn exchange(&mut self, command: StepCommand, obs: &mut [f32]) -> Result<Step, EnvError> {
        let message = EnvCommand { actor: self.actor.clone(), episode: self.episode, step: self.step, command };
        let unanswered =
            || EnvError::Unanswered { env: self.env_id.clone(), waited_ms: self.timeout.as_millis() as u64 };
        self.context.put(&self.context.keys.env_command(&self.env_id), &message).map_err(|_| unanswered())?;
        let deadline = Instant::now() + self.timeout;
        loop {
            let now = Instant::now();
            if now >= deadline || self.context.stop.is_stopped() {
                return Err(unanswered());
            }
            let Ok(bytes) = self.replies.recv_timeout((deadline - now).min(Duration::from_millis(50))) else {
                continue;
            };
            let Some(reply) = self.rejections.decode::<EnvReply>(&bytes, "env/step") else { continue };
            if (reply.episode, reply.step) != (self.episode, self.step) {
                continue;
            }
            return match reply.outcome {
                StepOutcome::Observed { obs: observed, reward, terminated, truncated, distance } => {
                    if observed.len() != obs.len() {
                        return Err(EnvError::ObservationSize {
                            task: self.spec.name.clone(),
                            expected: obs.len(),
                            got: observed.len(),
                        });
                    }
                    obs.copy_from_slice(&observed);
                    Ok(Step { reward, terminated, truncated, distance })
                }
                StepOutcome::Failed { reason } => Err(EnvError::Refused { env: self.env_id.clone(), reason }),
            };
        }
    }
}

impl Env for RemoteEnv {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        self.episode += 1;
        self.step = 0;
        self.exchange(StepCommand::Reset { seed }, obs).map(|_| ())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        let outcome = self.exchange(StepCommand::Act(action.to_vec()), obs)?;
        self.step += 1;
        Ok(outcome)
    }
}

impl Drop for RemoteEnv {
    fn drop(&mut self) {
        let release = EnvCommand {
            actor: self.actor.clone(),
            episode: self.episode,
            step: self.step,
            command: StepCommand::Release,
        };
        let _ = self.context.put(&self.context.keys.env_command(&self.env_id), &release);
    }
}
