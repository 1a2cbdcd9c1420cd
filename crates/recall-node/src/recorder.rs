//! Turns a run's metrics into its progress table: one row per epoch, written once the
//! replay server has closed the epoch and the evaluator has tested it. Update
//! statistics are attributed to the epoch of the batches they used, training episodes
//! to the epoch in which they ended — the single-process trainer's rows, rebuilt from
//! the messages. Every metric also goes into the run's JSON-lines log.

use std::collections::BTreeMap;
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use recall_proto::{Metric, MetricBody};
use recall_train::stats::{EpochRecord, EpochStats};
use recall_train::{Observer, Progress, RunDir};
use tracing::warn;
use zenoh::Wait;

use crate::learner::update_report;
use crate::wire::{MetricsOut, Rejections, Role, RunContext, zenoh_error};

struct Closed {
    env_steps: u64,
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

/// Records until the last epoch's row is written or the run is stopped; returns the rows.
pub fn record(
    context: &RunContext,
    mut run_dir: Option<&mut RunDir>,
    first: FirstEpoch,
    observer: &mut dyn Observer,
) -> anyhow::Result<Vec<EpochRecord>> {
    let (sender, inbox) = channel();
    let _metrics = context
        .session
        .declare_subscriber(context.keys.all_metrics())
        .callback(move |sample| {
            let _ = sender.send(sample.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(zenoh_error)?;
    let rejections = Rejections::default();
    let finished = MetricsOut::new(context, Role::Recorder, "recorder0");
    let started = Instant::now();
    let total = context.config.train.total_steps;
    let mut progress = Progress { total_steps: total, ..Progress::default() };
    let mut stats: BTreeMap<u64, EpochStats> = BTreeMap::new();
    let mut closed: BTreeMap<u64, Closed> = BTreeMap::new();
    let mut tested: BTreeMap<u64, Tested> = BTreeMap::new();
    let mut records = Vec::new();
    let mut next = 1u64;
    let mut waiting_for_first = first == FirstEpoch::NextToEnd;
    while !context.stop.is_stopped() {
        let Ok(bytes) = inbox.recv_timeout(Duration::from_millis(100)) else { continue };
        let metric = match Metric::from_json(&bytes) {
            Ok(metric) => metric,
            Err(error) => {
                rejections.reject("metrics", &error);
                continue;
            }
        };
        if let Some(dir) = run_dir.as_deref_mut() {
            dir.log(&serde_json::to_value(&metric)?)?;
        }
        match metric.body {
            MetricBody::Episode { ret, .. } => {
                progress.episodes += 1;
                progress.last_return = Some(ret);
            }
            MetricBody::Replay { inserted, .. } => {
                progress.steps = inserted as usize;
                progress.steps_per_sec = inserted as f64 / started.elapsed().as_secs_f64();
            }
            MetricBody::Learner { updates, updates_per_sec, .. } => {
                progress.updates = updates;
                progress.updates_per_sec = updates_per_sec;
            }
            MetricBody::Updates { epoch, reports, .. } => {
                // Reports of an epoch already written count towards the next row.
                let epoch_stats = stats.entry(epoch.max(next)).or_default();
                reports.iter().for_each(|r| epoch_stats.update(&update_report(r)));
            }
            MetricBody::Epoch { epoch, env_steps, train_returns, train_lengths, last, .. } => {
                if std::mem::take(&mut waiting_for_first) {
                    next = epoch;
                }
                progress.steps = env_steps as usize;
                closed.insert(epoch, Closed { env_steps, train_returns, train_lengths, last });
            }
            MetricBody::Test { epoch, updates, returns, lengths, distances, .. } => {
                progress.last_test_return = Some(returns.iter().sum::<f64>() / returns.len().max(1) as f64);
                tested.insert(epoch, Tested { updates, returns, lengths, distances });
            }
            MetricBody::Actor { .. } | MetricBody::Env { .. } | MetricBody::Finished { .. } => {}
        }
        observer.progress(&progress);
        while closed.contains_key(&next) && tested.contains_key(&next) {
            let (end, test) = (closed.remove(&next).expect("checked"), tested.remove(&next).expect("checked"));
            let mut epoch_stats = stats.remove(&next).unwrap_or_default();
            for (ret, len) in end.train_returns.iter().zip(&end.train_lengths) {
                epoch_stats.episode(*ret, *len as usize);
            }
            for (i, (ret, len)) in test.returns.iter().zip(&test.lengths).enumerate() {
                epoch_stats.test_episode(*ret, *len as usize, test.distances.get(i).copied().flatten());
            }
            let record = epoch_stats.finish(
                next as usize,
                end.env_steps as usize,
                test.updates,
                started.elapsed().as_secs_f64(),
            );
            if let Some(dir) = run_dir.as_deref_mut() {
                dir.epoch(&record)?;
            }
            observer.epoch(&record);
            records.push(record);
            next += 1;
            if end.last {
                finished.publish(MetricBody::Finished {
                    updates: test.updates,
                    env_steps: end.env_steps,
                    reason: "the step budget is done".into(),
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
        env_steps: progress.steps as u64,
        reason: "stopped".into(),
    });
    Ok(records)
}
