//! The recurrence of the memory cell (LSTM or GRU) over a history, as one candle op with a
//! hand-written backward pass (backpropagation through time).
//!
//! The input projection `x_t W_ih^T + b_ih` of every step is one matmul done by the caller;
//! this op runs the sequential part: per step one matmul `h_{t-1} W_hh^T` and the gate
//! arithmetic in vectorised loops. It is length-aware: sample `b` runs `steps[b]` steps
//! (`max(len, 1)`, see [`crate::input`]) and then keeps its state, so its output is the cell
//! output at its own last real step and padding never reaches it.
//!
//! Equations (PyTorch's gate order and biases, `σ` the sigmoid, `∘` the entrywise product):
//!
//! LSTM, `G = 4`: `[i f g o] = x W_ih^T + b_ih + h W_hh^T + b_hh`, `i f o ← σ(.)`,
//! `g ← tanh(g)`, `c' = f∘c + i∘g`, `h' = o∘tanh(c')`.
//!
//! GRU, `G = 3`: `[r z] = σ(x W_i{r,z}^T + b_i{r,z} + h W_h{r,z}^T + b_h{r,z})`,
//! `n = tanh(x W_in^T + b_in + r∘(h W_hn^T + b_hn))`, `h' = (1 - z)∘n + z∘h`.
//!
//! | tensor | shape | meaning |
//! | --- | --- | --- |
//! | `xp` (input) | `[T·B, G·H]` | input projections, time-major: row `t·B + b` |
//! | `w_hh` (input) | `[G·H, H]` | hidden-to-hidden weights |
//! | `b_hh` (input) | `[G·H]` | hidden-to-hidden bias |
//! | output | `[B, H]` | `h` after each sample's last real step |

use std::sync::{Arc, Mutex};

use crate::spec::MemoryCell;
use candle_core::{CpuStorage, CustomOp3, Device, Layout, Result, Shape, Tensor, bail};
use multiversion::multiversion;

use crate::kernels::{
    column_sums, contiguous_f32, matmul, matmul_into, sigmoid_in_place, tanh_in_place, with_host, with_storage,
};

/// Runs the cell over `xp` for the given per-sample step counts; see the module documentation.
pub(crate) fn recurrence(
    cell: MemoryCell,
    xp: &Tensor,
    w_hh: &Tensor,
    b_hh: &Tensor,
    steps: Arc<[usize]>,
) -> Result<Tensor> {
    let record = xp.track_op() || w_hh.track_op() || b_hh.track_op();
    let op = Recurrence { cell, steps, record, trace: Mutex::new(None) };
    xp.apply_op3(w_hh, b_hh, op)
}

struct Recurrence {
    cell: MemoryCell,
    /// Steps each sample runs, `max(len, 1)`; the longest is `T`.
    steps: Arc<[usize]>,
    /// Whether a backward pass can follow, so the forward pass keeps what it needs.
    record: bool,
    /// Written by the forward pass when `record`, read by the backward pass.
    trace: Mutex<Option<Trace>>,
}

/// What the backward pass needs from the forward pass.
struct Trace {
    /// `[T + 1, B, H]`: `h` before step 0 (zeros), then after every step.
    h: Vec<f32>,
    /// `[T + 1, B, H]`: the LSTM cell state, like `h`; empty for the GRU.
    c: Vec<f32>,
    /// `[T, B, S·H]`: per step and sample, the activations the cell's backward reads
    /// (LSTM `i f g o tanh(c')`, `S = 5`; GRU `r z n (h W_hn^T + b_hn)`, `S = 4`).
    saved: Vec<f32>,
}

/// Sizes of one call.
#[derive(Clone, Copy)]
struct Dims {
    batch: usize,
    steps: usize,
}

impl Recurrence {
    fn gates(&self) -> usize {
        match self.cell {
            MemoryCell::Lstm => 4,
            MemoryCell::Gru => 3,
        }
    }

    fn saved_per_unit(&self) -> usize {
        match self.cell {
            MemoryCell::Lstm => 5,
            MemoryCell::Gru => 4,
        }
    }

    fn dims(&self, rows: usize) -> Result<Dims> {
        let batch = self.steps.len();
        let steps = self.steps.iter().copied().max().unwrap_or(0);
        if batch == 0 || steps == 0 || rows != batch * steps || self.steps.contains(&0) {
            bail!("recurrence: {rows} input rows do not fit {batch} samples of 1..={steps} steps");
        }
        Ok(Dims { batch, steps })
    }
}

impl CustomOp3 for Recurrence {
    fn name(&self) -> &'static str {
        match self.cell {
            MemoryCell::Lstm => "lstm-recurrence",
            MemoryCell::Gru => "gru-recurrence",
        }
    }

    fn cpu_fwd(
        &self,
        xp_s: &CpuStorage,
        xp_l: &Layout,
        w_s: &CpuStorage,
        w_l: &Layout,
        b_s: &CpuStorage,
        b_l: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let (rows, gh) = xp_l.shape().dims2()?;
        let (w_rows, hidden) = w_l.shape().dims2()?;
        if gh != self.gates() * hidden || w_rows != gh || b_l.shape().elem_count() != gh {
            bail!("{name}: shapes xp {:?}, w_hh {:?}, b_hh {:?} disagree", xp_l.dims(), w_l.dims(), b_l.dims());
        }
        let d = self.dims(rows)?;
        let xp = contiguous_f32(xp_s, xp_l, name)?;
        let b_hh = contiguous_f32(b_s, b_l, name)?;
        let w_t = w_l.transpose(0, 1)?;
        let (bh, su) = (d.batch * hidden, self.saved_per_unit() * hidden);
        let lstm = self.cell == MemoryCell::Lstm;

        let mut h = vec![0.0f32; (d.steps + 1) * bh];
        let mut c = if lstm { vec![0.0f32; (d.steps + 1) * bh] } else { Vec::new() };
        let mut saved = vec![0.0f32; if self.record { d.steps * d.batch * su } else { su }];
        let w_hh = w_s.as_slice::<f32>()?;
        let mut hh = Vec::with_capacity(d.batch * gh);
        for t in 0..d.steps {
            // hh = h_{t-1} W_hh^T + b_hh; h_{-1} = 0, so step 0 needs no matmul.
            if t == 0 {
                (0..d.batch).for_each(|_| hh.extend_from_slice(b_hh));
            } else {
                let h_prev = Layout::contiguous_with_offset((d.batch, hidden), t * bh);
                matmul_into(&mut hh, &h, &h_prev, w_hh, &w_t)?;
                for row in hh.chunks_exact_mut(gh) {
                    for (v, b) in row.iter_mut().zip(b_hh) {
                        *v += b;
                    }
                }
            }
            // Every sample starts from its previous state; inactive samples keep it.
            let (done, next) = h.split_at_mut((t + 1) * bh);
            let h_t = &mut next[..bh];
            h_t.copy_from_slice(&done[t * bh..]);
            let mut c_t: &mut [f32] = &mut [];
            if lstm {
                let (done, next) = c.split_at_mut((t + 1) * bh);
                c_t = &mut next[..bh];
                c_t.copy_from_slice(&done[t * bh..]);
            }
            for b in (0..d.batch).filter(|&b| t < self.steps[b]) {
                let x = &xp[(t * d.batch + b) * gh..][..gh];
                let hh = &hh[b * gh..][..gh];
                let saved = if self.record { &mut saved[(t * d.batch + b) * su..][..su] } else { &mut saved[..] };
                let h_b = &mut h_t[b * hidden..][..hidden];
                if lstm {
                    lstm_step(x, hh, h_b, &mut c_t[b * hidden..][..hidden], saved);
                } else {
                    gru_step(x, hh, h_b, saved);
                }
            }
        }
        let out = h[d.steps * bh..].to_vec();
        if self.record {
            *self.trace.lock().expect("the trace lock is never poisoned") = Some(Trace { h, c, saved });
        }
        Ok((CpuStorage::F32(out), Shape::from((d.batch, hidden))))
    }

    fn bwd(
        &self,
        xp: &Tensor,
        w_hh: &Tensor,
        b_hh: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let name = self.name();
        let guard = self.trace.lock().expect("the trace lock is never poisoned");
        let Some(trace) = guard.as_ref() else { bail!("{name}: backward without a recorded forward pass") };
        let (rows, gh) = xp.dims2()?;
        let hidden = w_hh.dim(1)?;
        let d = self.dims(rows)?;
        let (bh, su) = (d.batch * hidden, self.saved_per_unit() * hidden);
        let lstm = self.cell == MemoryCell::Lstm;

        // dh and dc: the loss gradient with respect to the state after the current step.
        let mut dh = with_host(grad, |g| g.to_vec())?;
        let mut dc = vec![0.0f32; if lstm { bh } else { 0 }];
        // Gradients of the pre-activations through the input projection (d_x) and through
        // the hidden projection (d_hh); they differ only in the GRU's candidate gate.
        let mut d_x = vec![0.0f32; rows * gh];
        let mut d_hh = if lstm { Vec::new() } else { vec![0.0f32; rows * gh] };
        let mut d_prev = Vec::with_capacity(bh);
        for t in (0..d.steps).rev() {
            for b in (0..d.batch).filter(|&b| t < self.steps[b]) {
                let r = t * d.batch + b;
                let saved = &trace.saved[r * su..][..su];
                let dh_b = &mut dh[b * hidden..][..hidden];
                let d_x_b = &mut d_x[r * gh..][..gh];
                if lstm {
                    let c_prev = &trace.c[t * bh + b * hidden..][..hidden];
                    lstm_step_backward(saved, c_prev, dh_b, &mut dc[b * hidden..][..hidden], d_x_b);
                } else {
                    let h_prev = &trace.h[t * bh + b * hidden..][..hidden];
                    gru_step_backward(saved, h_prev, dh_b, d_x_b, &mut d_hh[r * gh..][..gh]);
                }
            }
            if t > 0 {
                // The path through h_{t-1} W_hh^T: dh_{t-1} += d_hh_t W_hh.
                let d_hh_t = Layout::contiguous_with_offset((d.batch, gh), t * d.batch * gh);
                let d_hidden = if lstm { &d_x } else { &d_hh };
                with_storage(w_hh, |ws, wl| matmul_into(&mut d_prev, d_hidden, &d_hh_t, ws.as_slice()?, wl))?;
                dh.iter_mut().zip(&d_prev).for_each(|(dh, p)| *dh += p);
            }
        }
        // The LSTM's hidden-projection gradients are its input-projection ones.
        let d_hidden = if lstm { &d_x } else { &d_hh };
        let dw = if w_hh.track_op() {
            // dW_hh = sum over steps t >= 1 of d_hh_t^T h_{t-1}, as one matmul over those rows.
            let later = (d.steps - 1) * d.batch;
            let dw = if later > 0 {
                let d_hh_later = Layout::contiguous_with_offset((later, gh), d.batch * gh).transpose(0, 1)?;
                let h_prev = Layout::contiguous_with_offset((later, hidden), bh);
                matmul(d_hidden, &d_hh_later, &trace.h, &h_prev)?
            } else {
                vec![0.0; gh * hidden]
            };
            Some(Tensor::from_vec(dw, (gh, hidden), &Device::Cpu)?)
        } else {
            None
        };
        let db =
            if b_hh.track_op() { Some(Tensor::from_vec(column_sums(d_hidden, gh), gh, &Device::Cpu)?) } else { None };
        let dxp = if xp.track_op() { Some(Tensor::from_vec(d_x, (rows, gh), &Device::Cpu)?) } else { None };
        Ok((dxp, dw, db))
    }
}

/// One LSTM step for one sample: `h`, `c` hold the previous state and receive the new one;
/// `saved` receives `i f g o tanh(c')`.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn lstm_step(x: &[f32], hh: &[f32], h: &mut [f32], c: &mut [f32], saved: &mut [f32]) {
    let n = h.len();
    let (gates, tanh_c) = saved.split_at_mut(4 * n);
    for ((a, x), hh) in gates.iter_mut().zip(x).zip(hh) {
        *a = x + hh;
    }
    sigmoid_in_place(&mut gates[..2 * n]);
    tanh_in_place(&mut gates[2 * n..3 * n]);
    sigmoid_in_place(&mut gates[3 * n..]);
    let (i, rest) = gates.split_at(n);
    let (f, rest) = rest.split_at(n);
    let (g, o) = rest.split_at(n);
    for j in 0..n {
        c[j] = f[j] * c[j] + i[j] * g[j];
        tanh_c[j] = c[j];
    }
    tanh_in_place(tanh_c);
    for j in 0..n {
        h[j] = o[j] * tanh_c[j];
    }
}

/// The backward of [`lstm_step`]: on entry `dh`, `dc` are the gradients with respect to the
/// new `h'`, `c'`; on exit `dc` is the gradient with respect to the previous `c` and `dh` is
/// zero (the previous `h` acts only through the hidden projection, added by the caller).
/// `d_gates` receives the gradients of the four pre-activations.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn lstm_step_backward(saved: &[f32], c_prev: &[f32], dh: &mut [f32], dc: &mut [f32], d_gates: &mut [f32]) {
    let n = dh.len();
    let (i, rest) = saved.split_at(n);
    let (f, rest) = rest.split_at(n);
    let (g, rest) = rest.split_at(n);
    let (o, tanh_c) = rest.split_at(n);
    let (di, rest) = d_gates.split_at_mut(n);
    let (df, rest) = rest.split_at_mut(n);
    let (dg, d_o) = rest.split_at_mut(n);
    for j in 0..n {
        let dc_new = dc[j] + dh[j] * o[j] * (1.0 - tanh_c[j] * tanh_c[j]);
        d_o[j] = dh[j] * tanh_c[j] * o[j] * (1.0 - o[j]);
        di[j] = dc_new * g[j] * i[j] * (1.0 - i[j]);
        df[j] = dc_new * c_prev[j] * f[j] * (1.0 - f[j]);
        dg[j] = dc_new * i[j] * (1.0 - g[j] * g[j]);
        dc[j] = dc_new * f[j];
        dh[j] = 0.0;
    }
}

/// One GRU step for one sample: `h` holds the previous state and receives the new one;
/// `saved` receives `r z n (h W_hn^T + b_hn)`.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn gru_step(x: &[f32], hh: &[f32], h: &mut [f32], saved: &mut [f32]) {
    let n = h.len();
    let (rz, rest) = saved.split_at_mut(2 * n);
    let (cand, hh_n) = rest.split_at_mut(n);
    for ((a, x), hh) in rz.iter_mut().zip(x).zip(hh) {
        *a = x + hh;
    }
    sigmoid_in_place(rz);
    hh_n.copy_from_slice(&hh[2 * n..]);
    let (r, z) = rz.split_at(n);
    for j in 0..n {
        cand[j] = x[2 * n + j] + r[j] * hh_n[j];
    }
    tanh_in_place(cand);
    for j in 0..n {
        h[j] = (1.0 - z[j]) * cand[j] + z[j] * h[j];
    }
}

/// The backward of [`gru_step`]: on entry `dh` is the gradient with respect to the new `h'`,
/// on exit the part of the gradient with respect to the previous `h` that does not go
/// through the hidden projection (`dh' ∘ z`). `d_x` receives the gradients of the input
/// projection `[r z n]`, `d_hh` those of the hidden projection (`n`'s is scaled by `r`).
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn gru_step_backward(saved: &[f32], h_prev: &[f32], dh: &mut [f32], d_x: &mut [f32], d_hh: &mut [f32]) {
    let n = dh.len();
    let (r, rest) = saved.split_at(n);
    let (z, rest) = rest.split_at(n);
    let (cand, hh_n) = rest.split_at(n);
    for j in 0..n {
        let d_cand = dh[j] * (1.0 - z[j]) * (1.0 - cand[j] * cand[j]);
        let dr = d_cand * hh_n[j] * r[j] * (1.0 - r[j]);
        let dz = dh[j] * (h_prev[j] - cand[j]) * z[j] * (1.0 - z[j]);
        d_x[j] = dr;
        d_x[n + j] = dz;
        d_x[2 * n + j] = d_cand;
        d_hh[j] = dr;
        d_hh[n + j] = dz;
        d_hh[2 * n + j] = d_cand * r[j];
        dh[j] *= z[j];
    }
}

#[cfg(test)]
mod tests {
    use super::{lstm_step, lstm_step_backward};
    use crate::kernels::test_data::{self, bits};
    use crate::kernels::{sigmoid, tanh};

    /// Entries in [-2, 2): pre-activations reach both tails of the gates.
    fn entries(n: usize, seed: u32) -> Vec<f32> {
        test_data::entries(n, seed).into_iter().map(|x| 2.0 * x).collect()
    }

    /// The LSTM step and its backward, dispatched (AVX2+FMA where the CPU has it), give the
    /// bits of the equations evaluated one unit at a time by the scalar functions.
    #[test]
    fn the_dispatched_lstm_step_gives_the_scalar_bits() {
        let n = 37;
        let (x, hh) = (entries(4 * n, 1), entries(4 * n, 2));
        let (mut h, mut c, mut saved) = (entries(n, 3), entries(n, 4), vec![0.0f32; 5 * n]);
        let c_prev = c.clone();
        lstm_step(&x, &hh, &mut h, &mut c, &mut saved);
        let pre = |gate: usize, j: usize| x[gate * n + j] + hh[gate * n + j];
        for j in 0..n {
            let (i, f, g, o) = (sigmoid(pre(0, j)), sigmoid(pre(1, j)), tanh(pre(2, j)), sigmoid(pre(3, j)));
            let c_new = f * c_prev[j] + i * g;
            assert_eq!(bits(&[c[j], h[j]]), bits(&[c_new, o * tanh(c_new)]), "unit {j}");
        }

        let (mut dh, mut dc, mut d_gates) = (entries(n, 5), entries(n, 6), vec![0.0f32; 4 * n]);
        let (dh0, dc0) = (dh.clone(), dc.clone());
        lstm_step_backward(&saved, &c_prev, &mut dh, &mut dc, &mut d_gates);
        let s = |k: usize, j: usize| saved[k * n + j];
        for j in 0..n {
            let (i, f, g, o, tc) = (s(0, j), s(1, j), s(2, j), s(3, j), s(4, j));
            let dc_new = dc0[j] + dh0[j] * o * (1.0 - tc * tc);
            let want = [
                dc_new * g * i * (1.0 - i),
                dc_new * c_prev[j] * f * (1.0 - f),
                dc_new * i * (1.0 - g * g),
                dh0[j] * tc * o * (1.0 - o),
            ];
            let got = [d_gates[j], d_gates[n + j], d_gates[2 * n + j], d_gates[3 * n + j]];
            assert_eq!(bits(&got), bits(&want), "unit {j}");
            assert_eq!(bits(&[dc[j], dh[j]]), bits(&[dc_new * f, 0.0]), "unit {j}");
        }
    }
}
