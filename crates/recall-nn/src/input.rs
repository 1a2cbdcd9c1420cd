//! Network inputs: a batch of observations `o` and their histories `h`, uploaded once from the
//! replay batch's host rows and read by every network of an update (actor, critics, targets).
//!
//! The host rows follow the replay batch (see the crate documentation): history steps
//! oldest first at positions `0..len`, zeros after. Uploading rearranges them for the
//! network that reads them:
//!
//! | network | what [`Observation`] holds |
//! | --- | --- |
//! | MLP (TD3, DDPG, SAC) | `o [B, O]` |
//! | TD3-OW | `[B, O + l·F]`: `o`, then `l` window slots of `F` floats, oldest first, the newest real step in the last slot and zeros before the episode start |
//! | recurrent (LSTM-TD3) | `o [B, O]`, and the history time-major `[T·B, F]` with `T = max_b max(len_b, 1)` steps and per-sample step counts `max(len_b, 1)` |
//!
//! `F` is `O + A`, or `O` without past actions. The recurrent history keeps only the first
//! `T` window positions (no work on padding the whole batch shares) and writes zeros for
//! every position at or after `len`, so padding values never reach a network: a sample of
//! length 0 runs its one step on zeros, as the paper's dummy history. Acting uploads its
//! one history row the same way, so at `t = 0` acting and training both see the zero
//! history of length 0.

use std::sync::Arc;

use candle_core::{Device, Tensor};

use crate::NnError;
use crate::spec::{Body, NetSpec};

/// Host rows of `o` and `h` for a batch, in the replay batch's layout.
#[derive(Debug, Clone, Copy)]
pub struct ObservationRows<'a> {
    /// `[B, O]`.
    pub obs: &'a [f32],
    /// `[B, L, O]`.
    pub hist_obs: &'a [f32],
    /// `[B, L, A]`.
    pub hist_act: &'a [f32],
    /// `[B]`: real steps per history row, at most `L`.
    pub hist_len: &'a [u32],
}

/// A batch of `(o, h)` as the networks of one [`NetSpec`] read it.
#[derive(Debug, Clone)]
pub struct Observation {
    /// `[B, O]`, or for TD3-OW `[B, O + l·F]`.
    pub(crate) current: Tensor,
    /// The history for recurrent networks.
    pub(crate) history: Option<HistorySteps>,
}

/// A recurrent network's history input, time-major.
#[derive(Debug, Clone)]
pub(crate) struct HistorySteps {
    /// `[T·B, F]`: row `t·B + b` is step `t` of sample `b`.
    pub(crate) x: Tensor,
    /// `[B]`: steps sample `b` runs, `max(len_b, 1)`.
    pub(crate) steps: Arc<[usize]>,
}

impl Observation {
    /// Checks the rows against `spec` and uploads them.
    pub fn new(spec: &NetSpec, rows: ObservationRows<'_>) -> Result<Self, NnError> {
        let (o, a) = (spec.obs_dim, spec.act_dim);
        let batch = rows.hist_len.len();
        if batch == 0 {
            return Err(NnError::EmptyBatch);
        }
        let window = rows.hist_obs.len() / (batch * o).max(1);
        let check = |what: &'static str, expected: usize, actual: usize| {
            if expected == actual { Ok(()) } else { Err(NnError::InputSize { what, expected, actual }) }
        };
        check("obs", batch * o, rows.obs.len())?;
        check("hist_obs", batch * window * o, rows.hist_obs.len())?;
        check("hist_act", batch * window * a, rows.hist_act.len())?;
        if let Some(&len) = rows.hist_len.iter().find(|&&len| len as usize > window) {
            return Err(NnError::HistoryTooLong { len: len as usize, window });
        }
        let step = |b: usize, t: usize, past_actions: bool, out: &mut Vec<f32>| {
            out.extend_from_slice(&rows.hist_obs[(b * window + t) * o..][..o]);
            if past_actions {
                out.extend_from_slice(&rows.hist_act[(b * window + t) * a..][..a]);
            }
        };
        let device = Device::Cpu;
        let obs = |data: Vec<f32>, width: usize| Tensor::from_vec(data, (batch, width), &device);
        match &spec.body {
            Body::Mlp { .. } => Ok(Self { current: obs(rows.obs.to_vec(), o)?, history: None }),
            Body::Window { history_length: l, past_actions, .. } => {
                let f = spec.step_dim(*past_actions);
                let mut data = Vec::with_capacity(batch * spec.current_dim());
                for b in 0..batch {
                    data.extend_from_slice(&rows.obs[b * o..][..o]);
                    let len = rows.hist_len[b] as usize;
                    // Slot k holds step len - l + k: the newest real step sits next to o.
                    for k in 0..*l {
                        match (len + k).checked_sub(*l) {
                            Some(t) if t < len => step(b, t, *past_actions, &mut data),
                            _ => data.resize(data.len() + f, 0.0),
                        }
                    }
                }
                Ok(Self { current: obs(data, spec.current_dim())?, history: None })
            }
            Body::Recurrent(r) => {
                let f = spec.step_dim(r.past_actions);
                let steps: Arc<[usize]> = rows.hist_len.iter().map(|&len| (len as usize).max(1)).collect();
                let t_max = steps.iter().copied().max().unwrap_or(1);
                let mut x = Vec::with_capacity(t_max * batch * f);
                for t in 0..t_max {
                    for b in 0..batch {
                        if t < rows.hist_len[b] as usize {
                            step(b, t, r.past_actions, &mut x);
                        } else {
                            x.resize(x.len() + f, 0.0);
                        }
                    }
                }
                let x = Tensor::from_vec(x, (t_max * batch, f), &device)?;
                Ok(Self { current: obs(rows.obs.to_vec(), o)?, history: Some(HistorySteps { x, steps }) })
            }
        }
    }

    /// `B`: samples in the batch.
    pub fn batch_size(&self) -> usize {
        self.current.dim(0).expect("the current input is a matrix")
    }
}
