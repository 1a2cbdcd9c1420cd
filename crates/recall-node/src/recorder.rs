//! Turns a run's metrics into its progress table: one row per epoch, written once the
//! replay server has closed the epoch and the evaluator has tested it. Update
//! statistics are attributed to the epoch of the batches they used, training episodes
//! to the epoch in which they ended — the single-process trainer's rows, rebuilt from
//! the messages. Every metric but the learner's per-update reports also goes into the
//! run's JSON-lines log: those come 50 to a block (about 30 MB per 100 000 HalfCheetah
//! steps), the progress table sums them up per epoch, and `recall/<run>/metrics/**`
//! carries them to any subscriber.
//!
//! Once the learner has finished, the last epoch's test needs only its final parameters;
//! if no test arrives for [`PATIENCE_AFTER_THE_LEARNER`], the recorder gives up with an error
//! that says what it was waiting for, rather than keep the run waiting forever.

use std::collections::BTreeMap;
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use recall_proto::{Metric, MetricBody};
use recall_run::stats::{EpochRecord, EpochStats};
use recall_run::{Observer, Progress, RunDir};
use tracing::warn;
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::context::{MetricsOut, Rejections, Role, RunContext, zenoh_error};
use crate::convert::update_report;

/// How long the recorder waits for a test once the learner has finished (and since the last
/// test, so an evaluator still working through earlier epochs is not cut short).
pub const PATIENCE_AFTER_THE_LEARNER: Duration = Duration::from_secs(120);

struct Closed {
    env_steps: u64,
    /// The updates the epoch's test needs, for the message when it never comes.
    min_updates: u64,
    train_returns: Vec<f64>,
    train_lengths: Vec<u32>,
    last: bool,
}

struct Tested {
    updates: u64,
    returns: Vec<f64>,
    lengths: Vec<u32>,
    distances: Vec<Option<f32>>,
}

/// Where the recorder's first row is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FirstEpoch {
    /// A new run: epoch 1.
    One,
    /// A restarted recorder (the learner resumed): the first epoch that ends from now on.
    NextToEnd,
}

/// When the learner's thread returned: set by whoever runs it, read by the recorder, which
/// then waits `patience` for a test ([`PATIENCE_AFTER_THE_LEARNER`] unless told otherwise).
#[derive(Debug, Clone)]
pub struct LearnerDone {
    at: Arc<OnceLock<Instant>>,
    patience: Duration,
}

impl Default for LearnerDone {
    fn default() -> Self {
        Self::with_patience(PATIENCE_AFTER_THE_LEARNER)
    }
}

impl LearnerDone {
    pub fn with_patience(patience: Duration) -> Self {
        Self { at: Arc::default(), patience }
    }

    pub fn set(&self) {
        let _ = self.at.set(Instant::now());
    }

    fn at(&self) -> Option<Instant> {
        self.at.get().copied()
    }
}

/// The run's metrics, heard from the moment [`listen`] returns.
pub struct Listening {
    inbox: Receiver<Vec<u8>>,
    _subscriber: Subscriber<()>,
}

/// Starts hearing the run's metrics, so that none published from now on is missed.
pub fn listen(context: &RunContext) -> anyhow::Result<Listening> {
    let (sender, inbox) = channel();
    let subscriber = context
        .session
        .declare_subscriber(context.keys.all_metrics())
        .callback(move |sample| {
            let _ = sender.send(sample.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(zenoh_error)?;
    Ok(Listening { inbox, _subscriber: subscriber })
}

/// Records until the last epoch's row is written or the run is stopped; returns the rows.
/// Fails if the learner is `done` and no test has come for its patience since.
pub fn record(
    context: &RunContext,
    listening: Listening,
    mut run_dir: Option<&mut RunDir>,
    first: FirstEpoch,
    observer: &mut dyn Observer,
    done: &LearnerDone,
) -> anyhow::Result<Vec<EpochRecord>> {
    let inbox = listening.inbox;
    let rejections = Rejections::default();
    let finished = MetricsOut::new(context, Role::Recorder, "recorder0");
    let mut rows = Rows::new(context.config.train.total_steps, first, Instant::now());
    let mut records = Vec::new();
    while !context.stop.is_stopped() {
        if let Some(learner_done) = done.at() {
            let waited = learner_done.max(rows.last_test).elapsed();
            if waited > done.patience {
                return Err(rows.gave_up(waited));
            }
        }
        let Ok(bytes) = inbox.recv_timeout(Duration::from_millis(100)) else { continue };
        let metric = match Metric::from_json(&bytes) {
            Ok(metric) => metric,
            Err(error) => {
                rejections.reject("metrics", &error);
                continue;
            }
        };
        if let Some(dir) = run_dir.as_deref_mut() {
            match &metric.body {
                MetricBody::Updates { reports, .. } => {
                    reports.iter().try_for_each(|r| dir.update(&update_report(r)))?;
                }
                _ => dir.log(&serde_json::to_value(&metric)?)?,
            }
        }
        let written = rows.take(metric.body, Instant::now());
        observer.progress(&rows.progress);
        for row in written {
            if let Some(dir) = run_dir.as_deref_mut() {
                dir.epoch(&row.record)?;
            }
            observer.epoch(&row.record);
            records.push(row.record);
            if let Some(env_steps) = row.last {
                finished.publish(MetricBody::Finished {
                    updates: records.last().map_or(0, |r| r.updates),
                    env_steps,
                    reason: "the step budget is done".into(),
                    over: true,
                });
                return Ok(records);
            }
        }
    }
    if rejections.count() > 0 {
        warn!(rejected = rejections.count(), "metrics that were not Recall's were ignored");
    }
    finished.publish(MetricBody::Finished {
        updates: records.last().map_or(0, |r: &EpochRecord| r.updates),
        env_steps: rows.progress.steps as u64,
        reason: "stopped".into(),
        over: false,
    });
    Ok(records)
}

/// A row of the progress table, ready to write.
struct Row {
    record: EpochRecord,
    /// The run's last row: its step count.
    last: Option<u64>,
}

/// The recorder's bookkeeping, apart from Zenoh: the metrics taken in so far, and the rows
/// they complete.
struct Rows {
    progress: Progress,
    started: Instant,
    stats: BTreeMap<u64, EpochStats>,
    closed: BTreeMap<u64, Closed>,
    tested: BTreeMap<u64, Tested>,
    /// The epoch of the next row.
    next: u64,
    /// A restarted recorder: the first epoch end seen sets `next`.
    waiting_for_first: bool,
    last_test: Instant,
}

impl Rows {
    fn new(total_steps: usize, first: FirstEpoch, started: Instant) -> Self {
        Self {
            progress: Progress { total_steps, ..Progress::default() },
            started,
            stats: BTreeMap::new(),
            closed: BTreeMap::new(),
            tested: BTreeMap::new(),
            next: 1,
            waiting_for_first: first == FirstEpoch::NextToEnd,
            last_test: started,
        }
    }

    /// Takes in one metric; returns the rows it completes, in order.
    fn take(&mut self, body: MetricBody, now: Instant) -> Vec<Row> {
        let progress = &mut self.progress;
        match body {
            MetricBody::Episode { ret, .. } => {
                progress.episodes += 1;
                progress.last_return = Some(ret);
            }
            MetricBody::Replay { inserted, .. } => {
                progress.steps = inserted as usize;
                progress.steps_per_sec = inserted as f64 / now.duration_since(self.started).as_secs_f64().max(1e-9);
            }
            MetricBody::Learner { updates, updates_per_sec, .. } => {
                progress.updates = updates;
                progress.updates_per_sec = updates_per_sec;
            }
            MetricBody::Updates { epoch, reports, .. } => {
                // Reports of an epoch already written count towards the next row.
                let epoch_stats = self.stats.entry(epoch.max(self.next)).or_default();
                reports.iter().for_each(|r| epoch_stats.update(&update_report(r)));
            }
            MetricBody::Epoch { epoch, env_steps, min_updates, train_returns, train_lengths, last, .. } => {
                if std::mem::take(&mut self.waiting_for_first) {
                    self.next = epoch;
                }
                progress.steps = env_steps as usize;
                self.closed.insert(epoch, Closed { env_steps, min_updates, train_returns, train_lengths, last });
            }
            MetricBody::Test { epoch, updates, returns, lengths, distances, .. } => {
                self.last_test = now;
                progress.last_test_return = Some(returns.iter().sum::<f64>() / returns.len().max(1) as f64);
                self.tested.insert(epoch, Tested { updates, returns, lengths, distances });
            }
            MetricBody::Actor { .. } | MetricBody::Env { .. } | MetricBody::Finished { .. } => {}
        }
        let mut rows = Vec::new();
        while self.closed.contains_key(&self.next) && self.tested.contains_key(&self.next) {
            let next = self.next;
            let (end, test) =
                (self.closed.remove(&next).expect("checked"), self.tested.remove(&next).expect("checked"));
            let mut epoch_stats = self.stats.remove(&next).unwrap_or_default();
            for (ret, len) in end.train_returns.iter().zip(&end.train_lengths) {
                epoch_stats.episode(*ret, *len as usize);
            }
            for (i, (ret, len)) in test.returns.iter().zip(&test.lengths).enumerate() {
                epoch_stats.test_episode(*ret, *len as usize, test.distances.get(i).copied().flatten());
            }
            let seconds = now.duration_since(self.started).as_secs_f64();
            let record = epoch_stats.finish(next as usize, end.env_steps as usize, test.updates, seconds);
            self.next += 1;
            rows.push(Row { record, last: end.last.then_some(end.env_steps) });
            if end.last {
                break;
            }
        }
        rows
    }

    /// Why the recorder gives up on a finished learner after `waited`.
    fn gave_up(&self, waited: Duration) -> anyhow::Error {
        let epoch = (!self.waiting_for_first).then_some(self.next);
        gave_up(epoch, self.closed.get(&self.next), &self.progress, waited)
    }
}

/// What the recorder was still waiting for when it gave up on a finished learner: the
/// test of `epoch`, or its end (`None`: a resumed recorder that has seen no epoch end).
fn gave_up(epoch: Option<u64>, closed: Option<&Closed>, progress: &Progress, waited: Duration) -> anyhow::Error {
    let (updates, waited) = (progress.updates, waited.as_secs_f64());
    let Some(epoch) = epoch else {
        return anyhow::anyhow!(
            "gave up waiting for an epoch to end: the learner finished with {updates} updates and nothing was \
             tested for {waited:.0} s (a resumed learner records only the epochs that end after it starts; did \
             the last one end while no learner ran?)"
        );
    };
    match closed {
        Some(Closed { min_updates, .. }) if updates < *min_updates => anyhow::anyhow!(
            "gave up waiting for the test of epoch {epoch}: it needs parameters with at least {min_updates} updates, \
             the learner finished with {updates}, and nothing was tested for {waited:.0} s"
        ),
        Some(Closed { min_updates, .. }) => anyhow::anyhow!(
            "gave up waiting for the test of epoch {epoch}, which needs parameters with at least {min_updates} \
             updates: the learner finished with {updates}, and no test came for {waited:.0} s; is an evaluator of \
             this run up?"
        ),
        None => anyhow::anyhow!(
            "gave up waiting for epoch {epoch} to end: the learner finished with {updates} updates, nothing was \
             tested for {waited:.0} s, and the replay server had stored {} of {} steps",
            progress.steps,
            progress.total_steps
        ),
    }
}

#[cfg(test)]
mod tests {
    use recall_config::RunConfig;

    use super::*;
    use crate::connection::{Connection, Mode};
    use crate::context::StopSignal;

    fn context(run: &str) -> RunContext {
        let session = Connection::embedded(Vec::new()).open(Mode::Peer).unwrap();
        RunContext::new(session, run, RunConfig::default(), StopSignal::default()).unwrap()
    }

    fn epoch_end(epoch: u64, env_steps: u64, last: bool) -> MetricBody {
        MetricBody::Epoch {
            epoch,
            env_steps,
            params_version: 1,
            min_updates: 0,
            samples_per_insert: 1.0,
            train_returns: vec![-100.0 * epoch as f64],
            train_lengths: vec![200],
            last,
        }
    }

    fn test_of(epoch: u64, updates: u64, ret: f64) -> MetricBody {
        MetricBody::Test {
            epoch,
            env_steps: 0,
            params_version: 1,
            updates,
            returns: vec![ret],
            lengths: vec![200],
            distances: vec![None],
            last: false,
        }
    }

    #[test]
    fn a_row_is_written_once_its_epoch_has_ended_and_been_tested_in_either_order() {
        let now = Instant::now();
        let mut rows = Rows::new(3000, FirstEpoch::One, now);
        assert!(rows.take(test_of(2, 900, -50.0), now).is_empty(), "epoch 2 tested before epoch 1 ended");
        assert!(rows.take(epoch_end(1, 1000, false), now).is_empty(), "epoch 1 not tested yet");
        assert!(rows.take(epoch_end(2, 2000, false), now).is_empty(), "rows go in order");
        let written = rows.take(test_of(1, 400, -80.0), now);
        let epochs: Vec<(usize, u64)> = written.iter().map(|r| (r.record.epoch, r.record.updates)).collect();
        assert_eq!(epochs, [(1, 400), (2, 900)], "epoch 1's test releases both rows");
        assert!(written.iter().all(|r| r.last.is_none()));
        rows.take(epoch_end(3, 3000, true), now);
        let last = rows.take(test_of(3, 2000, -20.0), now);
        assert_eq!(last.iter().map(|r| r.last).collect::<Vec<_>>(), [Some(3000)]);
    }

    #[test]
    fn a_restarted_recorder_starts_at_the_first_epoch_that_ends() {
        let now = Instant::now();
        let mut rows = Rows::new(9000, FirstEpoch::NextToEnd, now);
        rows.take(test_of(4, 3000, -10.0), now);
        let written = rows.take(epoch_end(4, 4000, false), now);
        assert_eq!(written.iter().map(|r| r.record.epoch).collect::<Vec<_>>(), [4]);
        assert!(rows.gave_up(Duration::from_secs(1)).to_string().contains("epoch 5"));
    }

    #[test]
    fn a_finished_learner_whose_last_test_never_comes_is_an_error_not_a_hang() {
        let context = context("recorder-test");
        let done = LearnerDone::with_patience(Duration::from_secs(1));
        let replay = MetricsOut::new(&context, Role::Replay, "replay0");
        let learner = MetricsOut::new(&context, Role::Learner, "learner0");
        let publish = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(200));
            let (train_returns, train_lengths) = (Vec::new(), Vec::new());
            let (epoch, env_steps, min_updates) = (1, 30000, 2950);
            replay.publish(MetricBody::Epoch {
                epoch,
                env_steps,
                params_version: 1,
                min_updates,
                samples_per_insert: 1.0,
                train_returns,
                train_lengths,
                last: true,
            });
            learner.publish(MetricBody::Learner {
                updates: 2400,
                updates_per_sec: 100.0,
                wait_share: 0.5,
                params_version: 1,
                skipped_non_finite: 0,
                rejected: 0,
            });
        });
        done.set();
        let error =
            record(&context, listen(&context).unwrap(), None, FirstEpoch::One, &mut (), &done).unwrap_err().to_string();
        publish.join().unwrap();
        assert!(
            error.contains(
                "test of epoch 1: it needs parameters with at least 2950 updates, the learner finished with 2400"
            ),
            "{error}"
        );
    }

    #[test]
    fn a_recorder_without_an_epoch_end_says_how_far_the_run_got() {
        let context = context("recorder-test-2");
        let done = LearnerDone::with_patience(Duration::from_millis(200));
        done.set();
        let error =
            record(&context, listen(&context).unwrap(), None, FirstEpoch::One, &mut (), &done).unwrap_err().to_string();
        assert!(error.contains("gave up waiting for epoch 1 to end"), "{error}");
        let error = record(&context, listen(&context).unwrap(), None, FirstEpoch::NextToEnd, &mut (), &done)
            .unwrap_err()
            .to_string();
        assert!(error.contains("gave up waiting for an epoch to end"), "{error}");
    }
}
