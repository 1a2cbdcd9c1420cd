//! Memory extraction (ME): Linear+ReLU layers on every history step, then an LSTM or GRU over
//! the steps; the memory is the cell output at each sample's last real step,
//! `max(len, 1) - 1` (the paper's section 4, "memory extraction").
//!
//! Parameters under the given prefix: `pre.{k}.weight`, `pre.{k}.bias`, then the cell
//! (`lstm.*` or `gru.*`) in PyTorch's layout: `weight_ih [G·H, P]`, `weight_hh [G·H, H]`,
//! `bias_ih [G·H]`, `bias_hh [G·H]`, gates in PyTorch's order (LSTM `i f g o`, GRU `r z n`),
//! every entry drawn from `U(-1/sqrt(H), 1/sqrt(H))` as `nn.LSTM`/`nn.GRU` do.
//!
//! | tensor | shape |
//! | --- | --- |
//! | history steps | `[T·B, F]`, time-major |
//! | after `pre` | `[T·B, P]` |
//! | input projection | `[T·B, G·H]` |
//! | memory | `[B, H]` |

use crate::spec::MemoryCell;
use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::input::HistorySteps;
use crate::kernels::{Activation, linear};
use crate::mlp::{Mlp, mlp};
use crate::recurrent::recurrence;

/// ME: the pre-cell layers and the recurrent cell.
#[derive(Debug, Clone)]
pub struct Memory {
    pre: Mlp,
    cell: MemoryCell,
    weight_ih: Tensor,
    weight_hh: Tensor,
    bias_ih: Tensor,
    bias_hh: Tensor,
}

/// ME for history steps of `in_dim` floats: `pre` Linear+ReLU widths, then a `cell` of
/// `hidden` units.
pub fn memory(in_dim: usize, pre: &[usize], cell: MemoryCell, hidden: usize, vb: VarBuilder) -> Result<Memory> {
    let pre = mlp(in_dim, pre, None, vb.pp("pre"))?;
    let gates = match cell {
        MemoryCell::Lstm => 4,
        MemoryCell::Gru => 3,
    };
    let vb = vb.pp(match cell {
        MemoryCell::Lstm => "lstm",
        MemoryCell::Gru => "gru",
    });
    let bound = 1.0 / (hidden as f64).sqrt();
    let init = Init::Uniform { lo: -bound, up: bound };
    Ok(Memory {
        weight_ih: vb.get_with_hints((gates * hidden, pre.out_dim()), "weight_ih", init)?,
        weight_hh: vb.get_with_hints((gates * hidden, hidden), "weight_hh", init)?,
        bias_ih: vb.get_with_hints(gates * hidden, "bias_ih", init)?,
        bias_hh: vb.get_with_hints(gates * hidden, "bias_hh", init)?,
        pre,
        cell,
    })
}

impl Memory {
    /// The extracted memory `[B, H]` of a batch of histories.
    pub(crate) fn forward(&self, history: &HistorySteps) -> Result<Tensor> {
        let x = self.pre.forward(&history.x)?;
        let xp = linear(&x, &self.weight_ih, &self.bias_ih, Activation::Identity)?;
        recurrence(self.cell, &xp, &self.weight_hh, &self.bias_hh, history.steps.clone())
    }
}

#[cfg(test)]
mod tests {
    //! The expected values come from `reference`, a plain-f64 implementation written straight
    //! from the cell equations in PyTorch's documentation of `nn.LSTM` and `nn.GRU` (no candle,
    //! no shared code with the kernels), and its gradients from central finite differences of
    //! that f64 implementation.

    use std::sync::Arc;

    use crate::spec::MemoryCell;
    use candle_core::{Device, Tensor, Var};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::memory;
    use crate::init::SeededInit;
    use crate::input::HistorySteps;

    /// Cell parameters in f64, PyTorch layout, gate-major rows.
    struct Cell64 {
        kind: MemoryCell,
        hidden: usize,
        w_ih: Vec<f64>,
        w_hh: Vec<f64>,
        b_ih: Vec<f64>,
        b_hh: Vec<f64>,
    }

    fn sigmoid(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    /// `W v` for a row-major `W` with `v.len()` columns.
    fn matvec(w: &[f64], v: &[f64]) -> Vec<f64> {
        w.chunks_exact(v.len()).map(|row| row.iter().zip(v).map(|(a, b)| a * b).sum()).collect()
    }

    /// The cell output after running over `xs`, from the equations.
    fn reference(p: &Cell64, xs: &[Vec<f64>]) -> Vec<f64> {
        let n = p.hidden;
        let (mut h, mut c) = (vec![0.0; n], vec![0.0; n]);
        for x in xs {
            let gi: Vec<f64> = matvec(&p.w_ih, x).iter().zip(&p.b_ih).map(|(a, b)| a + b).collect();
            let gh: Vec<f64> = matvec(&p.w_hh, &h).iter().zip(&p.b_hh).map(|(a, b)| a + b).collect();
            match p.kind {
                MemoryCell::Lstm => {
                    for j in 0..n {
                        let i = sigmoid(gi[j] + gh[j]);
                        let f = sigmoid(gi[n + j] + gh[n + j]);
                        let g = (gi[2 * n + j] + gh[2 * n + j]).tanh();
                        let o = sigmoid(gi[3 * n + j] + gh[3 * n + j]);
                        c[j] = f * c[j] + i * g;
                        h[j] = o * c[j].tanh();
                    }
                }
                MemoryCell::Gru => {
                    let mut next = vec![0.0; n];
                    for j in 0..n {
                        let r = sigmoid(gi[j] + gh[j]);
                        let z = sigmoid(gi[n + j] + gh[n + j]);
                        let cand = (gi[2 * n + j] + r * gh[2 * n + j]).tanh();
                        next[j] = (1.0 - z) * cand + z * h[j];
                    }
                    h = next;
                }
            }
        }
        h
    }

    fn values(t: &Tensor) -> Vec<f64> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap().into_iter().map(f64::from).collect()
    }

    /// Input 2, hidden 2, batch 2, time-major rows (step t of sample b at row 2t + b).
    /// Sample 0 runs 3 steps; sample 1 runs 2 and its third position is padding.
    const X_ROWS: [[f32; 2]; 6] = [[0.5, -1.0], [0.3, 0.8], [-0.7, 0.2], [1.1, -0.4], [0.9, 0.6], [5.0, -5.0]];
    const COEF: [[f32; 2]; 2] = [[0.7, -1.3], [0.4, 0.9]];

    /// `sum_k COEF_k m_k` of the reference memories, with every differentiable input packed
    /// in `theta` = `w_ih ++ w_hh ++ b_ih ++ b_hh ++ x` (sizes from `gh = G * 2`).
    fn reference_loss(kind: MemoryCell, theta: &[f64]) -> (f64, Vec<f64>) {
        let gh = theta.len().saturating_sub(12) / 6;
        let (w_ih, rest) = theta.split_at(2 * gh);
        let (w_hh, rest) = rest.split_at(2 * gh);
        let (b_ih, rest) = rest.split_at(gh);
        let (b_hh, x) = rest.split_at(gh);
        let p = Cell64 {
            kind,
            hidden: 2,
            w_ih: w_ih.to_vec(),
            w_hh: w_hh.to_vec(),
            b_ih: b_ih.to_vec(),
            b_hh: b_hh.to_vec(),
        };
        let row = |r: usize| x[2 * r..2 * r + 2].to_vec();
        let m0 = reference(&p, &[row(0), row(2), row(4)]);
        let m1 = reference(&p, &[row(1), row(3)]);
        let loss = (0..2).map(|j| f64::from(COEF[0][j]) * m0[j] + f64::from(COEF[1][j]) * m1[j]).sum();
        (loss, m0.into_iter().chain(m1).collect())
    }

    /// Checks the memory and the gradients of `sum_k COEF_k m_k` with respect to every
    /// parameter and the input against the f64 reference and its central differences.
    fn check_tiny_cell(kind: MemoryCell) {
        let init = SeededInit::new(ChaCha8Rng::seed_from_u64(7));
        let me = memory(2, &[], kind, 2, init.builder()).unwrap();
        let params = init.into_params();
        let prefix = match kind {
            MemoryCell::Lstm => "lstm",
            MemoryCell::Gru => "gru",
        };
        let vars: Vec<Var> = ["weight_ih", "weight_hh", "bias_ih", "bias_hh"]
            .iter()
            .map(|name| params.iter().find(|(n, _)| *n == format!("{prefix}.{name}")).unwrap().1.clone())
            .collect();
        let x = Var::from_tensor(&Tensor::new(&X_ROWS, &Device::Cpu).unwrap()).unwrap();
        let history = HistorySteps { x: x.as_tensor().clone(), steps: Arc::from(vec![3usize, 2]) };
        let out = me.forward(&history).unwrap();
        let coef = Tensor::new(&COEF, &Device::Cpu).unwrap();
        let grads = (&out * &coef).unwrap().sum_all().unwrap().backward().unwrap();

        let theta: Vec<f64> = vars.iter().chain([&x]).flat_map(|v| values(v.as_tensor())).collect();
        let (_, expected) = reference_loss(kind, &theta);
        for (got, want) in values(&out).iter().zip(&expected) {
            assert!((got - want).abs() < 2e-6, "{kind:?} memory {got} vs reference {want}");
        }
        let analytic: Vec<f64> = vars.iter().chain([&x]).flat_map(|v| values(grads.get(v).unwrap())).collect();
        let eps = 1e-6;
        for (k, got) in analytic.iter().enumerate() {
            let (mut plus, mut minus) = (theta.clone(), theta.clone());
            plus[k] += eps;
            minus[k] -= eps;
            let want = (reference_loss(kind, &plus).0 - reference_loss(kind, &minus).0) / (2.0 * eps);
            assert!((got - want).abs() < 1e-5, "{kind:?} gradient {k}: {got} vs finite difference {want}");
        }
        // The padding row (the last two inputs) gets no gradient.
        assert_eq!(&analytic[analytic.len() - 2..], &[0.0, 0.0]);
    }

    #[test]
    fn tiny_lstm_matches_the_equations() {
        check_tiny_cell(MemoryCell::Lstm);
    }

    #[test]
    fn tiny_gru_matches_the_equations() {
        check_tiny_cell(MemoryCell::Gru);
    }
}
