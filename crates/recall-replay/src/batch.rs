//! The training batch: the one contract between the replay store and the learner.
//!
//! A [`Batch`] is allocated once with [`Batch::new`] and refilled in place by
//! [`EpisodeStore::sample`](crate::EpisodeStore::sample), so the training loop allocates
//! nothing per update.
//!
//! # Shapes
//!
//! `B` = batch size, `l` = history length as configured (may be 0), `L` = `max(l, 1)` (the
//! [window](Batch::window)), `O` = observation size, `A` = action size. Every buffer is
//! row-major `f32` unless noted.
//!
//! | field | shape | meaning |
//! | --- | --- | --- |
//! | `obs` | `[B, O]` | `o_t` |
//! | `act` | `[B, A]` | `a_t` |
//! | `rew` | `[B]` | `r_t` |
//! | `next_obs` | `[B, O]` | `o_{t+1}` |
//! | `terminated` | `[B]` | 1.0 if `o_{t+1}` is a true terminal (no bootstrap); 0.0 otherwise, also at a time limit |
//! | `hist_obs` | `[B, L, O]` | observations of `h_t^l`, oldest first |
//! | `hist_act` | `[B, L, A]` | actions of `h_t^l`, oldest first |
//! | `hist_len` | `[B]` (`u32`) | real steps in `h_t^l`, `0..=l` |
//! | `next_hist_obs` | `[B, L, O]` | observations of `h_{t+1}^l` |
//! | `next_hist_act` | `[B, L, A]` | actions of `h_{t+1}^l` |
//! | `next_hist_len` | `[B]` (`u32`) | real steps in `h_{t+1}^l`, `0..=l` |
//!
//! # Padding (easy to overlook)
//!
//! A history row holds its real steps at positions `0..len`, oldest first, and zeros at
//! `len..L` (right padding). The memory extractor therefore reads its LSTM output at position
//! `max(len, 1) - 1`. With `l = 0` the window is one all-zero step of length 0, so the
//! network keeps the same input shapes for every `l`.
//!
//! At an episode's first step `h_t^l` is empty (length 0) and `h_{t+1}^l` is `(o_0, a_0)` with
//! length 1, as the paper's equation says (the reference code gives zeros there).

/// One training batch; see the [module documentation](self) for the shape of every field.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// `B`: rows in every buffer.
    pub batch_size: usize,
    /// `l` as configured; 0 means "no memory" and still yields a one-step zero window.
    pub history_length: usize,
    /// `O`: floats per observation.
    pub obs_dim: usize,
    /// `A`: floats per action.
    pub act_dim: usize,
    /// `[B, O]`: `o_t`.
    pub obs: Vec<f32>,
    /// `[B, A]`: `a_t`.
    pub act: Vec<f32>,
    /// `[B]`: `r_t`.
    pub rew: Vec<f32>,
    /// `[B, O]`: `o_{t+1}`.
    pub next_obs: Vec<f32>,
    /// `[B]`: 1.0 if `o_{t+1}` is a true terminal, never for a time limit.
    pub terminated: Vec<f32>,
    /// `[B, L, O]`: observations of `h_t^l`, real steps first, then zeros.
    pub hist_obs: Vec<f32>,
    /// `[B, L, A]`: actions of `h_t^l`, same layout as `hist_obs`.
    pub hist_act: Vec<f32>,
    /// `[B]`: real steps in `h_t^l`.
    pub hist_len: Vec<u32>,
    /// `[B, L, O]`: observations of `h_{t+1}^l`.
    pub next_hist_obs: Vec<f32>,
    /// `[B, L, A]`: actions of `h_{t+1}^l`.
    pub next_hist_act: Vec<f32>,
    /// `[B]`: real steps in `h_{t+1}^l`.
    pub next_hist_len: Vec<u32>,
}

impl Batch {
    /// A zeroed batch with every buffer sized for `batch_size` rows.
    pub fn new(batch_size: usize, history_length: usize, obs_dim: usize, act_dim: usize) -> Self {
        let window = history_length.max(1);
        Self {
            batch_size,
            history_length,
            obs_dim,
            act_dim,
            obs: vec![0.0; batch_size * obs_dim],
            act: vec![0.0; batch_size * act_dim],
            rew: vec![0.0; batch_size],
            next_obs: vec![0.0; batch_size * obs_dim],
            terminated: vec![0.0; batch_size],
            hist_obs: vec![0.0; batch_size * window * obs_dim],
            hist_act: vec![0.0; batch_size * window * act_dim],
            hist_len: vec![0; batch_size],
            next_hist_obs: vec![0.0; batch_size * window * obs_dim],
            next_hist_act: vec![0.0; batch_size * window * act_dim],
            next_hist_len: vec![0; batch_size],
        }
    }

    /// `L = max(l, 1)`: steps per history row.
    pub fn window(&self) -> usize {
        self.history_length.max(1)
    }

    /// The first buffer whose length disagrees with the declared sizes, as
    /// `(field, expected, actual)`; `None` when every buffer fits. The fields are public, so a
    /// caller may have resized one.
    pub(crate) fn misfit(&self) -> Option<(&'static str, usize, usize)> {
        let (b, w, o, a) = (self.batch_size, self.window(), self.obs_dim, self.act_dim);
        [
            ("obs", b * o, self.obs.len()),
            ("act", b * a, self.act.len()),
            ("rew", b, self.rew.len()),
            ("next_obs", b * o, self.next_obs.len()),
            ("terminated", b, self.terminated.len()),
            ("hist_obs", b * w * o, self.hist_obs.len()),
            ("hist_act", b * w * a, self.hist_act.len()),
            ("hist_len", b, self.hist_len.len()),
            ("next_hist_obs", b * w * o, self.next_hist_obs.len()),
            ("next_hist_act", b * w * a, self.next_hist_act.len()),
            ("next_hist_len", b, self.next_hist_len.len()),
        ]
        .into_iter()
        .find(|&(_, expected, actual)| expected != actual)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_sizes_every_buffer_from_the_window() {
        let batch = Batch::new(4, 3, 5, 2);
        assert_eq!(batch.window(), 3);
        assert_eq!(batch.obs.len(), 20);
        assert_eq!(batch.act.len(), 8);
        assert_eq!(batch.rew.len(), 4);
        assert_eq!(batch.hist_obs.len(), 4 * 3 * 5);
        assert_eq!(batch.next_hist_act.len(), 4 * 3 * 2);
        assert_eq!(batch.misfit(), None);
    }

    #[test]
    fn zero_history_length_still_has_a_one_step_window() {
        let batch = Batch::new(2, 0, 3, 1);
        assert_eq!(batch.window(), 1);
        assert_eq!(batch.hist_obs.len(), 2 * 3);
        assert_eq!(batch.next_hist_act.len(), 2);
        assert!(batch.hist_obs.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn misfit_names_a_resized_buffer() {
        let mut batch = Batch::new(2, 1, 3, 1);
        batch.next_hist_obs.push(0.0);
        assert_eq!(batch.misfit(), Some(("next_hist_obs", 6, 7)));
    }
}
