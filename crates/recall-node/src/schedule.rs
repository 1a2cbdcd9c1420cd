//! How many batches the replay server may hand out after `inserted` transitions: the
//! rate limiter that keeps the paper's one update per environment step however many
//! actors run.
//!
//! - Sync: exactly the single-process trainer's count. After the transition of step `s`
//!   (0-based) is stored, the trainer has done `update_every` updates for every
//!   `s' <= s` with `s' >= update_after` and `s' % update_every == 0`. The one actor
//!   waits for the parameters of each block, so the store holds the same transitions at
//!   every draw as the trainer's does.
//! - Async: `samples_per_insert` batches per transition beyond `update_after`, within a
//!   tolerance either way: the learner may run `rate_tolerance` batches ahead of the
//!   transitions stored, and transitions are stored only while the learner is at most
//!   `rate_tolerance` batches behind them (the replay server holds the rest, unacknowledged,
//!   so the actors wait). A larger tolerance lets actors and learner drift further apart
//!   before one waits: more throughput when their speeds wobble, staler parameters for the
//!   actors and staler data for the learner.
//!
//! The batches counted against the schedule are those the learner has received in the run
//! (`drawn`, which it restores from its checkpoint when it resumes), so what a killed
//! learner drew after its last checkpoint is owed again to the one that resumes.

use recall_config::{RunConfig, Schedule};

#[derive(Debug, Clone, PartialEq)]
pub struct RateLimiter {
    schedule: Schedule,
    update_after: u64,
    update_every: u64,
    samples_per_insert: f64,
    tolerance: u64,
    /// The run's step budget: nothing beyond it is stored.
    total_steps: u64,
    steps_per_epoch: u64,
}

impl RateLimiter {
    pub fn new(config: &RunConfig) -> Self {
        let t = &config.train;
        Self {
            schedule: t.schedule,
            update_after: t.update_after as u64,
            update_every: t.update_every as u64,
            samples_per_insert: config.replay.samples_per_insert,
            tolerance: config.replay.rate_tolerance as u64,
            total_steps: t.total_steps as u64,
            steps_per_epoch: t.steps_per_epoch as u64,
        }
    }

    /// Batches the schedule owes the learner once `inserted` transitions are stored.
    pub fn due(&self, inserted: u64) -> u64 {
        if inserted <= self.update_after {
            return 0;
        }
        match self.schedule {
            Schedule::Sync => {
                // Multiples of update_every in [update_after, inserted - 1].
                let (ue, last) = (self.update_every, inserted - 1);
                let blocks = (last / ue + 1).saturating_sub(self.update_after.div_ceil(ue));
                blocks * ue
            }
            Schedule::Async => ((inserted - self.update_after) as f64 * self.samples_per_insert) as u64,
        }
    }

    /// May one more batch be drawn after `drawn` of them, with `inserted` stored?
    pub fn may_sample(&self, inserted: u64, drawn: u64) -> bool {
        let slack = match self.schedule {
            Schedule::Sync => 0,
            Schedule::Async if inserted > self.update_after => self.tolerance,
            Schedule::Async => 0,
        };
        drawn < self.due(inserted) + slack
    }

    /// May a chunk be stored now, with `inserted` stored and `drawn` batches received by the
    /// learner? Always under sync (the actor waits for each block's parameters instead).
    pub fn may_insert(&self, inserted: u64, drawn: u64) -> bool {
        match self.schedule {
            Schedule::Sync => true,
            Schedule::Async => self.due(inserted) <= drawn + self.tolerance,
        }
    }

    /// The budget is stored and every batch it owes has been drawn.
    pub fn finished(&self, inserted: u64, drawn: u64) -> bool {
        inserted >= self.total_steps && drawn >= self.due(self.total_steps)
    }

    pub fn tolerance(&self) -> u64 {
        self.tolerance
    }

    /// Batches drawn per transition stored beyond `update_after`: the ratio held (0 before any).
    pub fn measured_ratio(&self, inserted: u64, drawn: u64) -> f64 {
        match inserted.checked_sub(self.update_after) {
            Some(beyond) if beyond > 0 => drawn as f64 / beyond as f64,
            _ => 0.0,
        }
    }

    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }

    pub fn steps_per_epoch(&self) -> u64 {
        self.steps_per_epoch
    }

    /// The epoch (1-based) that the transition making `inserted` falls in.
    pub fn epoch_of(&self, inserted: u64) -> u64 {
        inserted.div_ceil(self.steps_per_epoch).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limiter(schedule: Schedule) -> RateLimiter {
        let mut config = RunConfig::default();
        config.train.schedule = schedule;
        config.train.update_after = 1000;
        config.train.update_every = 50;
        config.train.total_steps = 10_000;
        config.replay.rate_tolerance = 100;
        RateLimiter::new(&config)
    }

    /// The trainer's loop, counted step by step.
    fn trainer_updates(inserted: u64) -> u64 {
        (0..inserted).filter(|s| *s >= 1000 && s % 50 == 0).count() as u64 * 50
    }

    #[test]
    fn sync_owes_what_the_sequential_trainer_does() {
        let sync = limiter(Schedule::Sync);
        for inserted in [0, 1, 999, 1000, 1001, 1002, 1050, 1051, 4321, 10_000] {
            assert_eq!(sync.due(inserted), trainer_updates(inserted), "after {inserted} transitions");
        }
        assert!(sync.may_sample(1001, 49) && !sync.may_sample(1001, 50));
    }

    #[test]
    fn async_keeps_the_ratio_within_the_tolerance() {
        let limiter = limiter(Schedule::Async);
        assert!(!limiter.may_sample(1000, 0), "nothing before update_after");
        assert_eq!(limiter.due(3000), 2000);
        assert!(limiter.may_sample(3000, 2099) && !limiter.may_sample(3000, 2100));
    }

    #[test]
    fn async_inserts_wait_for_a_learner_more_than_the_tolerance_behind() {
        let async_ = limiter(Schedule::Async);
        assert!(async_.may_insert(1000, 0) && async_.may_insert(1100, 0), "100 owed, the tolerance");
        assert!(!async_.may_insert(1101, 0), "101 owed to a learner that drew none");
        assert!(async_.may_insert(3000, 1900) && !async_.may_insert(3000, 1899));
        assert!(limiter(Schedule::Sync).may_insert(9000, 0), "sync never holds inserts");
    }

    #[test]
    fn the_run_finishes_once_the_budget_is_sampled() {
        let sync = limiter(Schedule::Sync);
        let owed = sync.due(10_000);
        assert!(!sync.finished(9_999, owed) && !sync.finished(10_000, owed - 1) && sync.finished(10_000, owed));
    }
}
