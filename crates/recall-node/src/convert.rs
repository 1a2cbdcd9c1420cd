//! Between the protocol's messages and the types the algorithms work with: transitions,
//! batches and update reports. Here rather than beside either type, so `recall-proto` stays free of
//! the algorithm crates and they stay free of the wire.

use recall_algo::UpdateReport;
use recall_proto::{BatchMsg, TransitionChunk, UpdateMetrics};
use recall_replay::Batch;
use recall_run::StepRecord;

/// Appends one stored step to a chunk of its episode.
pub fn append_step(chunk: &mut TransitionChunk, record: &StepRecord) {
    chunk.obs.extend_from_slice(&record.obs);
    chunk.act.extend_from_slice(&record.act);
    chunk.reward.push(record.reward as f32);
    chunk.next_obs.extend_from_slice(&record.next_obs);
    chunk.terminated.push(record.terminated);
    chunk.truncated.push(record.truncated);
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

/// Moves a received batch into the learner's buffer, checking it has the learner's sizes.
pub fn fill_batch(batch: &mut Batch, m: BatchMsg) -> anyhow::Result<()> {
    let sizes = (m.batch_size as usize, m.history_length as usize, m.obs_dim as usize, m.act_dim as usize);
    let expected = (batch.batch_size, batch.history_length, batch.obs_dim, batch.act_dim);
    anyhow::ensure!(
        sizes == expected,
        "the replay server sent a batch of sizes {sizes:?}, the learner needs {expected:?}"
    );
    batch.obs = m.obs;
    batch.act = m.act;
    batch.rew = m.rew;
    batch.next_obs = m.next_obs;
    batch.terminated = m.terminated;
    batch.hist_obs = m.hist_obs;
    batch.hist_act = m.hist_act;
    batch.hist_len = m.hist_len;
    batch.next_hist_obs = m.next_hist_obs;
    batch.next_hist_act = m.next_hist_act;
    batch.next_hist_len = m.next_hist_len;
    Ok(())
}

/// An update report as the metrics carry it (zeros for a skipped update, which JSON could
/// not carry as NaN).
pub fn update_metrics(r: &UpdateReport) -> UpdateMetrics {
    if r.skipped_non_finite {
        return UpdateMetrics { skipped_non_finite: true, ..UpdateMetrics::default() };
    }
    UpdateMetrics {
        loss_q: r.loss_q,
        loss_pi: r.loss_pi,
        q1: r.q1,
        q2: r.q2,
        act_memory: r.act_memory,
        q1_memory: r.q1_memory,
        q2_memory: r.q2_memory,
        act_memory_range: r.act_memory_range,
        q1_memory_range: r.q1_memory_range,
        q2_memory_range: r.q2_memory_range,
        act_saturation: r.act_saturation,
        entropy: r.entropy,
        alpha: r.alpha,
        skipped_non_finite: false,
    }
}

/// The inverse of [`update_metrics`], for the recorder.
pub fn update_report(m: &UpdateMetrics) -> UpdateReport {
    UpdateReport {
        loss_q: m.loss_q,
        loss_pi: m.loss_pi,
        q1: m.q1,
        q2: m.q2,
        act_memory: m.act_memory,
        q1_memory: m.q1_memory,
        q2_memory: m.q2_memory,
        act_memory_range: m.act_memory_range,
        q1_memory_range: m.q1_memory_range,
        q2_memory_range: m.q2_memory_range,
        act_saturation: m.act_saturation,
        entropy: m.entropy,
        alpha: m.alpha,
        skipped_non_finite: m.skipped_non_finite,
    }
}
