//! Linear layers and stacks of Linear+ReLU layers with an optional linear output layer: the
//! current-feature branch (CFE), the layers before the recurrent cell, the perception
//! integration (PI) of LSTM-TD3, and the whole network of the MLP baselines.
//!
//! Parameters are named after their position: `{prefix}.0`, `{prefix}.1`, … for the hidden
//! layers and `{prefix}.out` for the output layer, each with `weight [out, in]` and
//! `bias [out]` (PyTorch's layout, so a checkpoint reads like a `state_dict`).
//!
//! | tensor | shape |
//! | --- | --- |
//! | input | `[N, in]` |
//! | hidden layer `k` | `[N, hidden[k]]` |
//! | output | `[N, out]`, or `[N, hidden.last()]` without an output layer |

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::kernels::{Activation, linear as linear_op};

/// `x W^T + b`, optionally followed by a ReLU.
#[derive(Debug, Clone)]
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
}

/// A linear layer initialised as PyTorch's `nn.Linear`: weight and bias drawn from
/// `U(-1/sqrt(in), 1/sqrt(in))`.
pub fn linear(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Linear> {
    let bound = 1.0 / (in_dim as f64).sqrt();
    let init = Init::Uniform { lo: -bound, up: bound };
    let weight = vb.get_with_hints((out_dim, in_dim), "weight", init)?;
    let bias = vb.get_with_hints(out_dim, "bias", init)?;
    Ok(Linear { weight, bias })
}

impl Linear {
    /// `act(x W^T + b)`.
    pub fn forward_with(&self, x: &Tensor, activation: Activation) -> Result<Tensor> {
        linear_op(x, &self.weight, &self.bias, activation)
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, Activation::Identity)
    }
}

/// Linear+ReLU layers, then an optional linear output layer.
#[derive(Debug, Clone)]
pub struct Mlp {
    hidden: Vec<Linear>,
    out: Option<Linear>,
    out_dim: usize,
}

/// An MLP from `in_dim` through `hidden` widths to `out_dim` outputs (no output layer when
/// `None`: the last hidden layer, or the input itself when `hidden` is empty, is the output).
pub fn mlp(in_dim: usize, hidden: &[usize], out_dim: Option<usize>, vb: VarBuilder) -> Result<Mlp> {
    let mut layers = Vec::with_capacity(hidden.len());
    let mut width = in_dim;
    for (k, &h) in hidden.iter().enumerate() {
        layers.push(linear(width, h, vb.pp(k))?);
        width = h;
    }
    let out = out_dim.map(|o| linear(width, o, vb.pp("out"))).transpose()?;
    Ok(Mlp { hidden: layers, out, out_dim: out_dim.unwrap_or(width) })
}

impl Mlp {
    /// Width of the output.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for layer in &self.hidden {
            x = layer.forward_with(&x, Activation::Relu)?;
        }
        match &self.out {
            Some(out) => out.forward(&x),
            None => Ok(x),
        }
    }
}
