//! Per-epoch statistics, with the column names of Spinning Up's `progress.txt` (and the
//! reference LSTM-TD3 code's extracted-memory columns), so the plotting tools people
//! already have can read Recall's runs.

use recall_algo::UpdateReport;
use serde::Serialize;

/// Mean, standard deviation (population, as Spinning Up), maximum and minimum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    pub mean: f64,
    pub std: f64,
    pub max: f64,
    pub min: f64,
}

impl Summary {
    /// `None` for an empty series.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        Some(Self { mean, std, max, min })
    }
}

/// What an epoch collects while it runs.
#[derive(Debug, Default)]
pub struct EpochStats {
    pub ep_ret: Vec<f64>,
    pub ep_len: Vec<f64>,
    pub test_ep_ret: Vec<f64>,
    pub test_ep_len: Vec<f64>,
    /// Distance travelled in each test episode, for tasks that travel.
    pub test_distance: Vec<f64>,
    q1: Vec<f64>,
    q2: Vec<f64>,
    loss_pi: Vec<f64>,
    loss_q: Vec<f64>,
    act_memory: MemoryStats,
    q1_memory: MemoryStats,
    q2_memory: MemoryStats,
    act_saturation: Vec<f64>,
    entropy: Vec<f64>,
    alpha: Vec<f64>,
    skipped_updates: u64,
}

impl EpochStats {
    pub fn episode(&mut self, ret: f64, len: usize) {
        self.ep_ret.push(ret);
        self.ep_len.push(len as f64);
    }

    pub fn test_episode(&mut self, ret: f64, len: usize, distance: Option<f32>) {
        self.test_ep_ret.push(ret);
        self.test_ep_len.push(len as f64);
        self.test_distance.extend(distance.map(f64::from));
    }

    pub fn update(&mut self, report: &UpdateReport) {
        if report.skipped_non_finite {
            self.skipped_updates += 1;
            return;
        }
        let push = |series: &mut Vec<f64>, value: Option<f32>| series.extend(value.map(f64::from));
        push(&mut self.loss_q, Some(report.loss_q));
        push(&mut self.q1, Some(report.q1));
        push(&mut self.q2, report.q2);
        push(&mut self.loss_pi, report.loss_pi);
        self.act_memory.add(report.act_memory, report.act_memory_range);
        self.q1_memory.add(report.q1_memory, report.q1_memory_range);
        self.q2_memory.add(report.q2_memory, report.q2_memory_range);
        push(&mut self.act_saturation, report.act_saturation);
        push(&mut self.entropy, report.entropy);
        push(&mut self.alpha, report.alpha);
    }

    /// Closes the epoch into a record and starts the next one empty.
    pub fn finish(&mut self, epoch: usize, total_env_interacts: usize, updates: u64, time: f64) -> EpochRecord {
        let s = std::mem::take(self);
        let mean = |v: &[f64]| Summary::of(v).map(|s| s.mean);
        EpochRecord {
            epoch,
            ep_ret: Summary::of(&s.ep_ret),
            test_ep_ret: Summary::of(&s.test_ep_ret),
            ep_len: mean(&s.ep_len),
            test_ep_len: mean(&s.test_ep_len),
            test_distance: Summary::of(&s.test_distance),
            total_env_interacts,
            updates,
            q1_vals: Summary::of(&s.q1),
            q2_vals: Summary::of(&s.q2),
            loss_pi: mean(&s.loss_pi),
            loss_q: mean(&s.loss_q),
            act_extracted_memory: s.act_memory.summary(),
            q1_extracted_memory: s.q1_memory.summary(),
            q2_extracted_memory: s.q2_memory.summary(),
            act_saturation: mean(&s.act_saturation),
            entropy: mean(&s.entropy),
            alpha: mean(&s.alpha),
            skipped_updates: s.skipped_updates,
            time,
        }
    }
}

/// The extracted memory `ME(h)` of one network over an epoch: the mean of the per-batch
/// means, and the extremes of every memory unit of every sample.
#[derive(Debug, Default)]
struct MemoryStats {
    means: Vec<f64>,
    min: Option<f64>,
    max: Option<f64>,
}

impl MemoryStats {
    fn add(&mut self, mean: Option<f32>, range: Option<(f32, f32)>) {
        self.means.extend(mean.map(f64::from));
        if let Some((lo, hi)) = range {
            self.min = Some(self.min.map_or(lo as f64, |m| m.min(lo as f64)));
            self.max = Some(self.max.map_or(hi as f64, |m| m.max(hi as f64)));
        }
    }

    fn summary(&self) -> Option<Summary> {
        let mut summary = Summary::of(&self.means)?;
        summary.min = self.min.unwrap_or(summary.min);
        summary.max = self.max.unwrap_or(summary.max);
        Some(summary)
    }
}

/// One row of the progress table. Q values are summarised over the per-update batch
/// means of the epoch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub ep_ret: Option<Summary>,
    pub test_ep_ret: Option<Summary>,
    pub ep_len: Option<f64>,
    pub test_ep_len: Option<f64>,
    /// The distance test episodes travelled (m), for tasks that travel.
    pub test_distance: Option<Summary>,
    pub total_env_interacts: usize,
    pub updates: u64,
    pub q1_vals: Option<Summary>,
    pub q2_vals: Option<Summary>,
    pub loss_pi: Option<f64>,
    pub loss_q: Option<f64>,
    pub act_extracted_memory: Option<Summary>,
    pub q1_extracted_memory: Option<Summary>,
    pub q2_extracted_memory: Option<Summary>,
    /// The mean over the epoch's actor updates of the share of saturated actions.
    pub act_saturation: Option<f64>,
    pub entropy: Option<f64>,
    pub alpha: Option<f64>,
    pub skipped_updates: u64,
    /// Seconds since the run started.
    pub time: f64,
}

/// The `progress.txt` columns, in order.
pub const COLUMNS: &[&str] = &[
    "Epoch",
    "AverageEpRet",
    "StdEpRet",
    "MaxEpRet",
    "MinEpRet",
    "AverageTestEpRet",
    "StdTestEpRet",
    "MaxTestEpRet",
    "MinTestEpRet",
    "EpLen",
    "TestEpLen",
    "AverageTestDistance",
    "StdTestDistance",
    "MaxTestDistance",
    "MinTestDistance",
    "TotalEnvInteracts",
    "AverageQ1Vals",
    "StdQ1Vals",
    "MaxQ1Vals",
    "MinQ1Vals",
    "AverageQ2Vals",
    "StdQ2Vals",
    "MaxQ2Vals",
    "MinQ2Vals",
    "LossPi",
    "LossQ",
    "AverageActExtractedMemory",
    "MaxActExtractedMemory",
    "MinActExtractedMemory",
    "AverageQ1ExtractedMemory",
    "MaxQ1ExtractedMemory",
    "MinQ1ExtractedMemory",
    "AverageQ2ExtractedMemory",
    "MaxQ2ExtractedMemory",
    "MinQ2ExtractedMemory",
    "ActSaturation",
    "Entropy",
    "Alpha",
    "SkippedUpdates",
    "Updates",
    "Time",
];

impl EpochRecord {
    /// The record's values in [`COLUMNS`] order; `nan` where the run has no such value.
    pub fn row(&self) -> Vec<f64> {
        let four = |s: &Option<Summary>| s.map_or([f64::NAN; 4], |s| [s.mean, s.std, s.max, s.min]);
        let three = |s: &Option<Summary>| s.map_or([f64::NAN; 3], |s| [s.mean, s.max, s.min]);
        let one = |v: Option<f64>| v.unwrap_or(f64::NAN);
        let mut row = vec![self.epoch as f64];
        row.extend(four(&self.ep_ret));
        row.extend(four(&self.test_ep_ret));
        row.extend([one(self.ep_len), one(self.test_ep_len)]);
        row.extend(four(&self.test_distance));
        row.push(self.total_env_interacts as f64);
        row.extend(four(&self.q1_vals));
        row.extend(four(&self.q2_vals));
        row.extend([one(self.loss_pi), one(self.loss_q)]);
        row.extend(three(&self.act_extracted_memory));
        row.extend(three(&self.q1_extracted_memory));
        row.extend(three(&self.q2_extracted_memory));
        row.extend([
            one(self.act_saturation),
            one(self.entropy),
            one(self.alpha),
            self.skipped_updates as f64,
            self.updates as f64,
            self.time,
        ]);
        debug_assert_eq!(row.len(), COLUMNS.len());
        row
    }

    /// The average test return, the learning curve's y value.
    pub fn average_test_return(&self) -> Option<f64> {
        self.test_ep_ret.map(|s| s.mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_matches_hand_computed_values() {
        let s = Summary::of(&[1.0, 2.0, 3.0, 6.0]).unwrap();
        assert_eq!((s.mean, s.max, s.min), (3.0, 6.0, 1.0));
        assert!((s.std - 3.5f64.sqrt()).abs() < 1e-12, "population std of 1,2,3,6 is sqrt(3.5)");
        assert_eq!(Summary::of(&[]), None);
    }

    #[test]
    fn a_row_has_one_value_per_column_and_nan_for_missing_ones() {
        let mut stats = EpochStats::default();
        stats.episode(-100.0, 200);
        stats.test_episode(-50.0, 200, None);
        let record = stats.finish(1, 4000, 0, 1.5);
        let row = record.row();
        assert_eq!(row.len(), COLUMNS.len());
        let at = |name: &str| row[COLUMNS.iter().position(|c| *c == name).unwrap()];
        assert_eq!((at("Epoch"), at("AverageTestEpRet"), at("TotalEnvInteracts")), (1.0, -50.0, 4000.0));
        assert!(at("LossQ").is_nan());
        assert!(at("AverageTestDistance").is_nan(), "a pendulum travels nowhere");
        assert!(stats.ep_ret.is_empty(), "finish starts the next epoch empty");
    }

    #[test]
    fn the_distance_of_test_episodes_is_summarised_for_tasks_that_travel() {
        let mut stats = EpochStats::default();
        stats.test_episode(900.0, 1000, Some(2.0));
        stats.test_episode(950.0, 1000, Some(6.0));
        let row = stats.finish(1, 5000, 0, 1.0).row();
        let at = |name: &str| row[COLUMNS.iter().position(|c| *c == name).unwrap()];
        let distance = ["Average", "Std", "Max", "Min"].map(|s| at(&format!("{s}TestDistance")));
        assert_eq!(distance, [4.0, 2.0, 6.0, 2.0]);
    }

    #[test]
    fn act_saturation_is_the_mean_over_the_actor_updates_alone() {
        let mut stats = EpochStats::default();
        let critic_only = UpdateReport { loss_q: 1.0, ..UpdateReport::default() };
        stats.update(&critic_only);
        stats.update(&UpdateReport { act_saturation: Some(0.5), ..critic_only.clone() });
        stats.update(&UpdateReport { act_saturation: Some(1.0), ..critic_only.clone() });
        let row = stats.finish(1, 100, 3, 1.0).row();
        assert_eq!(row[COLUMNS.iter().position(|c| *c == "ActSaturation").unwrap()], 0.75);
    }
}
