//! The replay-server role: stores the actors' chunks in the episode-aware store, answers
//! `replay/sample` with batches with histories under the rate limiter, and keeps the
//! run's clock: it alone sees every transition, so it publishes the end of each epoch
//! (with the training episodes that ended in it) and the end of the step budget.
//!
//! The rate limit and the end of the run go by the batches the learner says it has
//! received (`SampleRequest::drawn`), not by those handed out here: the learner's count
//! survives its restart from a checkpoint, and batches lost with a killed learner are owed
//! again. What was handed out is only reported (`sampled`).
//!
//! An actor whose liveliness token disappears has its open episode marked truncated once
//! its chunks stop coming: zenoh may deliver the token's removal (a declaration) ahead of
//! transitions still queued at bulk priority, so the last of them can arrive after it.

use std::collections::{BTreeMap, HashMap};
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use rand_chacha::ChaCha8Rng;
use recall_config::Schedule;
use recall_env::build;
use recall_proto::{BatchMsg, Keys, MetricBody, SampleReply, SampleRequest, TransitionChunk, encode};
use recall_replay::{Batch, EpisodeStore, Transition};
use recall_train::seeds::{Seeds, Stream};
use tracing::{info, warn};
use zenoh::Wait;
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use crate::schedule::RateLimiter;
use crate::wire::{MetricsOut, Rejections, Role, RunContext, zenoh_error};

enum Event {
    Insert(Vec<u8>),
    /// A sample request is waiting in the query queue.
    Sample,
    ActorGone(String),
    ActorBack(String),
}

/// How long a gone actor must stay quiet before its open episodes are cut.
const GONE_ACTOR_QUIET: Duration = Duration::from_secs(2);

pub fn run(context: &RunContext, id: &str) -> anyhow::Result<()> {
    let keys = &context.keys;
    let session = &context.session;
    let (events, inbox) = channel::<Event>();
    // Sample requests jump the queue of inserts: the learner must not wait behind a
    // backlog of chunks.
    let (queries, waiting) = channel::<Query>();
    let inserts = events.clone();
    let _inserts = session
        .declare_subscriber(keys.replay_insert())
        .callback(move |sample| {
            let _ = inserts.send(Event::Insert(sample.payload().to_bytes().into_owned()));
        })
        .wait()
        .map_err(zenoh_error)?;
    let samples = events.clone();
    let _samples = session
        .declare_queryable(keys.replay_sample())
        .callback(move |query| {
            let _ = queries.send(query);
            let _ = samples.send(Event::Sample);
        })
        .wait()
        .map_err(zenoh_error)?;
    let _actors = session
        .liveliness()
        .declare_subscriber(keys.all_alive(Role::Actor.as_str()))
        .callback(move |sample| {
            let actor = Keys::last_chunk(sample.key_expr().as_str()).to_string();
            let _ = events.send(match sample.kind() {
                SampleKind::Delete => Event::ActorGone(actor),
                SampleKind::Put => Event::ActorBack(actor),
            });
        })
        .wait()
        .map_err(zenoh_error)?;
    let mut server = ReplayServer::new(context, id)?;
    let _alive =
        session.liveliness().declare_token(keys.alive(Role::Replay.as_str(), id)).wait().map_err(zenoh_error)?;
    info!(id, capacity = server.store.capacity(), "replay server up");
    while !context.stop.is_stopped() {
        let event = inbox.recv_timeout(Duration::from_millis(100));
        for query in waiting.try_iter() {
            server.answer(&query);
        }
        let now = Instant::now();
        match event {
            Ok(Event::Insert(bytes)) => server.insert(&bytes, now),
            Ok(Event::ActorGone(actor)) => server.actor_gone(&actor, now),
            Ok(Event::ActorBack(actor)) => server.actor_back(&actor),
            Ok(Event::Sample) | Err(_) => {}
        }
        server.cut_quiet_gone_actors(now);
        server.report();
    }
    Ok(())
}

pub struct ReplayServer {
    pub store: EpisodeStore,
    obs_dim: usize,
    act_dim: usize,
    limiter: RateLimiter,
    schedule: Schedule,
    rng: ChaCha8Rng,
    batch: Option<Batch>,
    /// Store keys of the episodes still open, by (actor, the actor's episode counter).
    open: HashMap<(String, u64), u64>,
    /// Actors whose liveliness token vanished, by id.
    gone: HashMap<String, GoneActor>,
    next_key: u64,
    /// Batches handed out, for the metrics only (some may have been lost with a learner).
    sampled: u64,
    cut_short: u64,
    /// Transitions stored from each actor, by id.
    stored_by_actor: BTreeMap<String, u64>,
    rejections: Rejections,
    metrics: MetricsOut,
    epoch: Epoch,
    last_report: Instant,
    reported: (u64, u64),
}

/// An actor whose liveliness token vanished, while its last chunks may still come.
struct GoneActor {
    /// When its last chunk (or the news that it is gone) came.
    last_word: Instant,
    /// Chunks that came after the news.
    late_chunks: u64,
}

/// The epoch in progress, as the replay server sees it.
#[derive(Default)]
struct Epoch {
    index: u64,
    returns: Vec<f64>,
    lengths: Vec<u32>,
    /// The budget is reached and the last epoch published.
    closed: bool,
}

impl ReplayServer {
    pub fn new(context: &RunContext, id: &str) -> anyhow::Result<Self> {
        let config = &context.config;
        let spec = build(&config.task).spec().clone();
        let store =
            EpisodeStore::new(config.replay.capacity.min(config.train.total_steps), spec.obs_dim, spec.act_dim)?;
        Ok(Self {
            store,
            obs_dim: spec.obs_dim,
            act_dim: spec.act_dim,
            limiter: RateLimiter::new(config),
            schedule: config.train.schedule,
            rng: Seeds::new(config.seed).rng(Stream::Sampling),
            batch: None,
            open: HashMap::new(),
            gone: HashMap::new(),
            next_key: 0,
            sampled: 0,
            cut_short: 0,
            stored_by_actor: BTreeMap::new(),
            rejections: Rejections::default(),
            metrics: MetricsOut::new(context, Role::Replay, id),
            epoch: Epoch { index: 1, ..Epoch::default() },
            last_report: Instant::now(),
            reported: (0, 0),
        })
    }

    fn insert(&mut self, bytes: &[u8], now: Instant) {
        let Some(chunk) = self.rejections.decode::<TransitionChunk>(bytes, "replay/insert") else { return };
        if let Some(gone) = self.gone.get_mut(&chunk.actor) {
            gone.last_word = now;
            gone.late_chunks += 1;
        }
        let episode = (chunk.actor.clone(), chunk.episode);
        let key = *self.open.entry(episode.clone()).or_insert_with(|| {
            self.next_key += 1;
            self.next_key
        });
        let (o, a) = (chunk.obs_dim as usize, chunk.act_dim as usize);
        let before = self.store.inserted_total();
        for i in 0..chunk.len() {
            if self.store.inserted_total() >= self.limiter.total_steps() {
                break;
            }
            let transition = Transition {
                obs: &chunk.obs[i * o..][..o],
                act: &chunk.act[i * a..][..a],
                reward: chunk.reward[i],
                next_obs: &chunk.next_obs[i * o..][..o],
                terminated: chunk.terminated[i],
                truncated: chunk.truncated[i],
            };
            if let Err(error) = self.store.insert(key, &transition) {
                self.rejections.reject("replay/insert", &error);
                self.count_stored(&chunk.actor, before);
                return;
            }
            if transition.terminated || transition.truncated {
                self.open.remove(&episode);
                if let Some(end) = chunk.episode_end.filter(|_| i + 1 == chunk.len()) {
                    self.epoch.returns.push(end.ret);
                    self.epoch.lengths.push(end.len);
                }
            }
            self.close_epoch_if_due(&chunk);
        }
        self.count_stored(&chunk.actor, before);
        if chunk.cut_short && self.open.remove(&episode).is_some() && self.store.truncate_episode(key) {
            self.cut_short += 1;
        }
    }

    /// Credits `actor` with what was stored since the store held `before` transitions.
    fn count_stored(&mut self, actor: &str, before: u64) {
        let stored = self.store.inserted_total() - before;
        if stored > 0 {
            *self.stored_by_actor.entry(actor.to_string()).or_default() += stored;
        }
    }

    /// Publishes the epoch that the newest transition completed, if it did.
    fn close_epoch_if_due(&mut self, chunk: &TransitionChunk) {
        let inserted = self.store.inserted_total();
        let last = inserted >= self.limiter.total_steps();
        if self.epoch.closed || !(last || inserted.is_multiple_of(self.limiter.steps_per_epoch())) {
            return;
        }
        let epoch = std::mem::take(&mut self.epoch);
        // The last epoch is tested once the learner has done every update the budget owes
        // (under async it is still catching up when the last transition arrives); under
        // sync every epoch is tested with exactly the sequential trainer's updates.
        let min_updates = match self.schedule {
            Schedule::Sync => self.limiter.due(inserted),
            Schedule::Async if last => self.limiter.due(inserted),
            Schedule::Async => 0,
        };
        self.metrics.publish(MetricBody::Epoch {
            epoch: epoch.index,
            env_steps: inserted,
            params_version: chunk.params_version,
            min_updates,
            train_returns: epoch.returns,
            train_lengths: epoch.lengths,
            last,
        });
        self.epoch = Epoch { index: epoch.index + 1, closed: last, ..Epoch::default() };
        if last {
            info!(inserted, "the step budget is stored");
        }
    }

    fn actor_gone(&mut self, actor: &str, now: Instant) {
        self.gone.insert(actor.to_string(), GoneActor { last_word: now, late_chunks: 0 });
    }

    /// An actor restarted under the same id counts its episodes afresh, so what its last
    /// life left open is cut at once.
    fn actor_back(&mut self, actor: &str) {
        if let Some(gone) = self.gone.remove(actor) {
            self.cut_open_episodes(actor, gone.late_chunks);
        }
    }

    fn cut_quiet_gone_actors(&mut self, now: Instant) {
        let quiet: Vec<String> = self
            .gone
            .iter()
            .filter(|(_, gone)| now.duration_since(gone.last_word) >= GONE_ACTOR_QUIET)
            .map(|(actor, _)| actor.clone())
            .collect();
        for actor in quiet {
            let gone = self.gone.remove(&actor).expect("listed above");
            self.cut_open_episodes(&actor, gone.late_chunks);
        }
    }

    /// Marks the last stored step of what `actor` left open truncated. An actor that went
    /// between two episodes (after one's last step, before the next one's first) left none.
    fn cut_open_episodes(&mut self, actor: &str, late_chunks: u64) {
        let open: Vec<(String, u64)> = self.open.keys().filter(|(a, _)| a == actor).cloned().collect();
        let mut cut = false;
        for episode in open {
            let key = self.open.remove(&episode).expect("listed above");
            if self.store.truncate_episode(key) {
                self.cut_short += 1;
                cut = true;
                info!(actor, episode = episode.1, late_chunks, "actor gone: its open episode is stored as truncated");
            }
        }
        if !cut {
            info!(actor, late_chunks, "actor gone between episodes: nothing to truncate");
        }
    }

    fn answer(&mut self, query: &Query) {
        let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let Some(request) = self.rejections.decode::<SampleRequest>(&bytes, "replay/sample") else { return };
        let reply = self.sample(&request);
        if let Err(error) = query.reply(query.key_expr().clone(), encode(&reply)).wait() {
            warn!(%error, "could not answer a sample request");
        }
    }

    /// A batch if the rate limiter allows one after the `drawn` batches the learner has,
    /// else why not.
    pub fn sample(&mut self, request: &SampleRequest) -> SampleReply {
        let inserted = self.store.inserted_total();
        if self.limiter.finished(inserted, request.drawn) {
            return SampleReply::Finished { inserted };
        }
        let (size, l) = (request.batch_size as usize, request.history_length as usize);
        if self.store.len() < size.max(1) || !self.limiter.may_sample(inserted, request.drawn) {
            return SampleReply::NotYet { inserted };
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        let batch = match &mut self.batch {
            Some(b) if b.batch_size == size && b.history_length == l => b,
            slot => slot.insert(Batch::new(size, l, o, a)),
        };
        if let Err(error) = self.store.sample(&mut self.rng, l, batch) {
            self.rejections.reject("replay/sample", &error);
            return SampleReply::NotYet { inserted };
        }
        self.sampled += 1;
        SampleReply::Batch(batch_message(batch, inserted))
    }

    fn report(&mut self) {
        if self.last_report.elapsed() < Duration::from_secs(1) {
            return;
        }
        let seconds = self.last_report.elapsed().as_secs_f64();
        self.last_report = Instant::now();
        let (inserted, sampled) = (self.store.inserted_total(), self.sampled);
        self.metrics.publish(MetricBody::Replay {
            size: self.store.len() as u64,
            inserted,
            sampled,
            insert_rate: (inserted - self.reported.0) as f64 / seconds,
            sample_rate: (sampled - self.reported.1) as f64 / seconds,
            cut_short: self.cut_short,
            rejected: self.rejections.count(),
            stored_by_actor: self.stored_by_actor.clone(),
        });
        self.reported = (inserted, sampled);
    }
}

/// A filled batch as the protocol carries it.
pub fn batch_message(batch: &Batch, inserted: u64) -> BatchMsg {
    BatchMsg {
        inserted,
        batch_size: batch.batch_size as u32,
        history_length: batch.history_length as u32,
        obs_dim: batch.obs_dim as u32,
        act_dim: batch.act_dim as u32,
        obs: batch.obs.clone(),
        act: batch.act.clone(),
        rew: batch.rew.clone(),
        next_obs: batch.next_obs.clone(),
        terminated: batch.terminated.clone(),
        hist_obs: batch.hist_obs.clone(),
        hist_act: batch.hist_act.clone(),
        hist_len: batch.hist_len.clone(),
        next_hist_obs: batch.next_hist_obs.clone(),
        next_hist_act: batch.next_hist_act.clone(),
        next_hist_len: batch.next_hist_len.clone(),
    }
}

#[cfg(test)]
mod tests {
    use recall_config::RunConfig;
    use recall_replay::EpisodeEnd;

    use super::*;
    use crate::connection::{Connection, Mode};
    use crate::wire::StopSignal;

    /// A replay server of a Pendulum run of 1000 steps that owes batches after the first
    /// 100: under async 0.1 per transition (90 in all) with a tolerance of 5, under sync
    /// blocks of 50.
    fn server(schedule: &str) -> ReplayServer {
        let overrides: Vec<String> = [
            "task=\"Pendulum\"",
            &format!("train.schedule=\"{schedule}\""),
            "train.total_steps=1000",
            "train.update_after=100",
            "train.update_every=50",
            "train.steps_per_epoch=500",
            "algo.batch_size=10",
            "replay.samples_per_insert=0.1",
            "replay.rate_tolerance=5",
        ]
        .map(String::from)
        .into();
        let config = RunConfig::from_toml("test", "", &overrides).unwrap();
        let session = Connection::embedded(Vec::new()).open(Mode::Peer).unwrap();
        let context = RunContext::new(session, "replay-test", config, StopSignal::default()).unwrap();
        ReplayServer::new(&context, "replay0").unwrap()
    }

    /// `n` Pendulum transitions of `actor`'s episode `episode`, none of them its last.
    fn chunk(actor: &str, episode: u64, n: usize) -> TransitionChunk {
        let mut chunk = TransitionChunk::empty(actor, episode, 0, 3, 1);
        chunk.obs = vec![0.5; 3 * n];
        chunk.act = vec![0.25; n];
        chunk.reward = vec![-1.0; n];
        chunk.next_obs = vec![0.5; 3 * n];
        chunk.terminated = vec![false; n];
        chunk.truncated = vec![false; n];
        chunk
    }

    fn steps(actor: &str, episode: u64, n: usize) -> Vec<u8> {
        encode(&chunk(actor, episode, n))
    }

    /// Stores `n` more Pendulum transitions of one episode.
    fn insert(server: &mut ReplayServer, episode: u64, n: usize) {
        server.insert(&steps("actor0", episode, n), Instant::now());
    }

    /// Asks for batches as a learner that has received `drawn` does, until the answer is
    /// not a batch; returns the learner's count then and that answer.
    fn draw(server: &mut ReplayServer, mut drawn: u64) -> (u64, SampleReply) {
        loop {
            match server.sample(&SampleRequest { batch_size: 10, history_length: 0, drawn }) {
                SampleReply::Batch(_) => drawn += 1,
                other => return (drawn, other),
            }
            assert!(drawn < 10_000, "the rate limiter never said no");
        }
    }

    #[test]
    fn batches_lost_with_a_killed_learner_are_owed_to_the_resumed_one() {
        let mut server = server("async");
        insert(&mut server, 0, 1000);
        // The first learner draws 60 batches, checkpoints at 40 and is killed.
        for drawn in 0..60 {
            assert!(matches!(
                server.sample(&SampleRequest { batch_size: 10, history_length: 0, drawn }),
                SampleReply::Batch(_)
            ));
        }
        let (drawn, reply) = draw(&mut server, 40);
        assert_eq!(drawn, 90, "the resumed learner gets the 50 batches it owes, not the 30 the server has left");
        assert!(matches!(reply, SampleReply::Finished { inserted: 1000 }), "{reply:?}");
        assert_eq!(server.sampled, 110, "what was handed out, lost batches included");
    }

    #[test]
    fn under_sync_a_resumed_learner_catches_up_to_the_block_the_actor_waits_for() {
        let mut server = server("sync");
        insert(&mut server, 0, 600);
        let owed = server.limiter.due(600);
        assert_eq!(owed, 500, "blocks of 50 at steps 100, 150, …, 550");
        assert_eq!(draw(&mut server, 0).0, owed);
        let (drawn, reply) = draw(&mut server, 450);
        assert_eq!(drawn, owed, "the actor waits for parameters with {owed} updates");
        assert!(matches!(reply, SampleReply::NotYet { inserted: 600 }), "{reply:?}");
    }

    #[test]
    fn async_learners_may_run_the_tolerance_ahead_until_the_budget_is_stored() {
        let mut server = server("async");
        insert(&mut server, 0, 600);
        let (drawn, reply) = draw(&mut server, 0);
        assert_eq!(drawn, 50 + 5, "0.1 per transition beyond 100, plus the tolerance");
        assert!(matches!(reply, SampleReply::NotYet { .. }), "{reply:?}");
        insert(&mut server, 0, 400);
        assert_eq!(draw(&mut server, drawn).0, 90, "no tolerance once the budget is stored: the run is over");
    }

    #[test]
    fn a_gone_actors_late_transitions_join_its_episode_before_it_is_cut() {
        let mut server = server("async");
        let start = Instant::now();
        server.insert(&steps("actor1", 7, 3), start);
        server.actor_gone("actor1", start);
        let late = start + Duration::from_millis(500);
        server.insert(&steps("actor1", 7, 2), late);
        server.cut_quiet_gone_actors(late + GONE_ACTOR_QUIET - Duration::from_millis(1));
        assert_eq!((server.cut_short, server.store.episode_end(4)), (0, None), "still within the quiet period");
        server.cut_quiet_gone_actors(late + GONE_ACTOR_QUIET);
        assert_eq!(server.cut_short, 1);
        assert_eq!(server.store.episode_end(2), None, "the late steps continue the episode");
        assert_eq!(server.store.episode_end(4), Some(EpisodeEnd::Truncated));
    }

    #[test]
    fn an_actor_gone_between_episodes_has_nothing_cut() {
        let mut server = server("async");
        let start = Instant::now();
        let mut last = chunk("actor1", 7, 1);
        last.truncated = vec![true];
        server.insert(&steps("actor1", 7, 2), start);
        server.insert(&encode(&last), start);
        server.actor_gone("actor1", start);
        server.cut_quiet_gone_actors(start + GONE_ACTOR_QUIET);
        assert_eq!(server.cut_short, 0, "the time limit already closed the episode");
        assert!(server.gone.is_empty() && server.open.is_empty());
    }

    #[test]
    fn an_actor_back_under_its_old_id_has_its_last_lifes_episode_cut_at_once() {
        let mut server = server("async");
        let start = Instant::now();
        server.insert(&steps("actor1", 7, 3), start);
        server.actor_gone("actor1", start);
        server.actor_back("actor1");
        assert_eq!((server.cut_short, server.store.episode_end(2)), (1, Some(EpisodeEnd::Truncated)));
        server.insert(&steps("actor1", 0, 2), start);
        server.cut_quiet_gone_actors(start + 2 * GONE_ACTOR_QUIET);
        assert_eq!((server.cut_short, server.store.episode_end(4)), (1, None), "the new life's episode stays open");
    }
}
