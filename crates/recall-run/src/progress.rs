//! What a run reports as it goes: a snapshot of its progress after every episode and block
//! of updates, and each epoch's row, to whatever [`Observer`] watches it.

use crate::stats::EpochRecord;

/// A snapshot of the run for progress displays.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    pub steps: usize,
    pub total_steps: usize,
    pub episodes: u64,
    pub updates: u64,
    pub last_return: Option<f64>,
    pub last_test_return: Option<f64>,
    pub steps_per_sec: f64,
    pub updates_per_sec: f64,
}

/// Receives the run's progress; the command line draws a progress bar with it.
pub trait Observer {
    /// Called after every episode and every block of updates.
    fn progress(&mut self, _progress: &Progress) {}
    fn epoch(&mut self, _record: &EpochRecord) {}
}

/// No display at all (tests).
impl Observer for () {}
