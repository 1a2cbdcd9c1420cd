//! The acting side of the history: what an actor keeps while it runs an episode, so that the
//! policy sees `h_t^l` at step `t` exactly as the learner will see it when it samples that step
//! from the [`EpisodeStore`](crate::EpisodeStore).
//!
//! At `t = 0` the history is empty (length 0, all zeros), as in training (docs/paper.md, "Where
//! Recall deliberately differs from the reference code"). [`History::write_into`] writes the
//! layout of one [`Batch`](crate::Batch) row: `L = max(l, 1)` steps, oldest first, zero-padded
//! on the right.

use thiserror::Error;

/// Why a slice did not fit the history.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum HistoryError {
    /// A slice has the wrong number of floats.
    #[error("`{field}` has {actual} floats but the history expects {expected}")]
    WrongLength { field: &'static str, expected: usize, actual: usize },
}

/// The last `l` (observation, action) pairs of the running episode.
#[derive(Debug, Clone, PartialEq)]
pub struct History {
    history_length: usize,
    obs_dim: usize,
    act_dim: usize,
    /// `[l, O]`: the kept observations, oldest first; rows past `len` are stale.
    obs: Vec<f32>,
    /// `[l, A]`: the kept actions, same layout.
    act: Vec<f32>,
    /// Pairs kept, `0..=l`.
    len: usize,
}

impl History {
    /// An empty history keeping up to `history_length` pairs.
    pub fn new(history_length: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            history_length,
            obs_dim,
            act_dim,
            obs: vec![0.0; history_length * obs_dim],
            act: vec![0.0; history_length * act_dim],
            len: 0,
        }
    }

    /// Starts a new episode: no pairs, length 0.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Records `(o_t, a_t)` after acting, keeping only the last `l` pairs (none when `l = 0`).
    pub fn push(&mut self, obs: &[f32], act: &[f32]) -> Result<(), HistoryError> {
        let (o, a) = (self.obs_dim, self.act_dim);
        fits("obs", obs, o)?;
        fits("act", act, a)?;
        if self.history_length == 0 {
            return Ok(());
        }
        if self.len == self.history_length {
            self.obs.copy_within(o.., 0);
            self.act.copy_within(a.., 0);
            self.len -= 1;
        }
        self.obs[self.len * o..][..o].copy_from_slice(obs);
        self.act[self.len * a..][..a].copy_from_slice(act);
        self.len += 1;
        Ok(())
    }

    /// Pairs currently kept, `0..=l`.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no pair is kept (an episode's first step, or `l = 0`).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// `L = max(l, 1)`: steps in a written row.
    pub fn window(&self) -> usize {
        self.history_length.max(1)
    }

    /// Writes the history as one batch row: `hist_obs` is `[L, O]`, `hist_act` is `[L, A]`,
    /// real pairs first (oldest first), then zeros. Returns the number of real pairs.
    pub fn write_into(&self, hist_obs: &mut [f32], hist_act: &mut [f32]) -> Result<u32, HistoryError> {
        let (o, a) = (self.obs_dim, self.act_dim);
        fits("hist_obs", hist_obs, self.window() * o)?;
        fits("hist_act", hist_act, self.window() * a)?;
        let (real_obs, pad_obs) = hist_obs.split_at_mut(self.len * o);
        real_obs.copy_from_slice(&self.obs[..self.len * o]);
        pad_obs.fill(0.0);
        let (real_act, pad_act) = hist_act.split_at_mut(self.len * a);
        real_act.copy_from_slice(&self.act[..self.len * a]);
        pad_act.fill(0.0);
        // `len <= l`; a history past u32::MAX steps would need over 16 GiB per buffer.
        Ok(self.len as u32)
    }
}

fn fits(field: &'static str, values: &[f32], expected: usize) -> Result<(), HistoryError> {
    if values.len() == expected {
        Ok(())
    } else {
        Err(HistoryError::WrongLength { field, expected, actual: values.len() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Batch, EpisodeStore, Transition};

    /// `(o_t, a_t)` of a test episode: values that name their step.
    fn pair(t: usize) -> ([f32; 2], [f32; 1]) {
        let base = t as f32;
        ([base, base + 0.25], [base + 0.5])
    }

    fn written(history: &History) -> (Vec<f32>, Vec<f32>, u32) {
        let mut hist_obs = vec![7.0; history.window() * 2];
        let mut hist_act = vec![7.0; history.window()];
        let len = history.write_into(&mut hist_obs, &mut hist_act).unwrap();
        (hist_obs, hist_act, len)
    }

    #[test]
    fn keeps_the_last_l_pairs_oldest_first() {
        let mut history = History::new(3, 2, 1);
        for t in 0..5 {
            let (o, a) = pair(t);
            history.push(&o, &a).unwrap();
        }
        assert_eq!(history.len(), 3);
        let (o, a, len) = written(&history);
        assert_eq!(o, [2.0, 2.25, 3.0, 3.25, 4.0, 4.25]);
        assert_eq!(a, [2.5, 3.5, 4.5]);
        assert_eq!(len, 3);
    }

    #[test]
    fn pads_with_zeros_after_the_real_pairs() {
        let mut history = History::new(3, 2, 1);
        let (o, a) = pair(1);
        history.push(&o, &a).unwrap();
        assert_eq!(written(&history), (vec![1.0, 1.25, 0.0, 0.0, 0.0, 0.0], vec![1.5, 0.0, 0.0], 1));
    }

    #[test]
    fn clear_starts_an_empty_episode() {
        let mut history = History::new(2, 2, 1);
        let (o, a) = pair(4);
        history.push(&o, &a).unwrap();
        history.clear();
        assert!(history.is_empty());
        assert_eq!(written(&history), (vec![0.0; 4], vec![0.0; 2], 0));
    }

    #[test]
    fn zero_length_keeps_nothing_and_writes_one_zero_step() {
        let mut history = History::new(0, 2, 1);
        let (o, a) = pair(4);
        history.push(&o, &a).unwrap();
        assert_eq!(history.len(), 0);
        assert_eq!(written(&history), (vec![0.0; 2], vec![0.0], 0));
    }

    #[test]
    fn rejects_slices_of_the_wrong_length() {
        let mut history = History::new(2, 2, 1);
        assert_eq!(
            history.push(&[0.0], &[0.0]),
            Err(HistoryError::WrongLength { field: "obs", expected: 2, actual: 1 })
        );
        assert_eq!(
            history.push(&[0.0; 2], &[]),
            Err(HistoryError::WrongLength { field: "act", expected: 1, actual: 0 })
        );
        assert!(history.is_empty(), "a rejected push keeps nothing");
        assert_eq!(
            history.write_into(&mut [0.0; 4], &mut [0.0; 3]),
            Err(HistoryError::WrongLength { field: "hist_act", expected: 2, actual: 3 })
        );
    }

    #[test]
    fn acting_sees_the_history_training_samples() {
        const STEPS: usize = 8;
        for l in [0, 1, 3, 5, 10] {
            let mut store = EpisodeStore::new(64, 2, 1).unwrap();
            // Another episode first, so the one under test does not start at slot 0.
            let (o, a) = pair(100);
            let other = Transition { obs: &o, act: &a, reward: 0.0, next_obs: &o, terminated: true, truncated: false };
            store.insert(9, &other).unwrap();
            for t in 0..STEPS {
                let ((o, a), (o2, _)) = (pair(t), pair(t + 1));
                let transition = Transition {
                    obs: &o,
                    act: &a,
                    reward: 0.0,
                    next_obs: &o2,
                    terminated: t + 1 == STEPS,
                    truncated: false,
                };
                store.insert(1, &transition).unwrap();
            }

            let mut history = History::new(l, 2, 1);
            history.clear();
            let mut batch = Batch::new(1, l, 2, 1);
            for t in 0..STEPS {
                store.fill_row(1 + t, 0, l, &mut batch).unwrap();
                let training = (batch.hist_obs.clone(), batch.hist_act.clone(), batch.hist_len[0]);
                assert_eq!(written(&history), training, "h_t at t = {t}, l = {l}");
                let (o, a) = pair(t);
                history.push(&o, &a).unwrap();
                let training = (batch.next_hist_obs.clone(), batch.next_hist_act.clone(), batch.next_hist_len[0]);
                assert_eq!(written(&history), training, "h_(t+1) at t = {t}, l = {l}");
            }
        }
    }
}
