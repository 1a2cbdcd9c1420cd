//! Host kernels: elementwise functions, and the linear layer as one candle op.
//!
//! candle 0.11 on the CPU evaluates `tanh` and `exp` one scalar libm call at a time, sums a
//! gradient over the batch dimension (a bias gradient) through a generic strided reduction,
//! and records a linear layer as three graph nodes (matmul, transpose, bias add) whose
//! backward passes compute every input's gradient, each accumulated through a zero-filled
//! buffer. The kernels here avoid that: [`exp`] is a Cephes-style polynomial the compiler
//! vectorises (within 2.5e-7 relative error of `f32::exp` on its range), [`sigmoid`] and
//! [`tanh`] are built on it (`tanh(x) = 2 sigmoid(2x) - 1`), and [`linear`] computes
//! `act(x W^T + b)` as one op whose backward pass returns only the gradients that are tracked
//! (no weight gradient for a frozen network, no input gradient for data).
//!
//! | op | inputs | output |
//! | --- | --- | --- |
//! | [`linear`] | `x [N, in]`, `W [out, in]`, `b [out]` | `act(x W^T + b) [N, out]` |
//!
//! The matrix products themselves are candle's, on gemm's kernels; [`matrix_kernel`] names
//! the one this machine runs.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp3, Device, Layout, Result, Shape, Storage, Tensor, bail};

/// The matrix-product kernel candle's CPU backend runs on this machine, chosen at run time
/// as gemm 0.19 chooses (`init_gemm_fn`): `avx512f` (compiled in through gemm's `x86-v4`
/// feature), else `fma`, else `scalar`; elsewhere than x86-64, the architecture's name.
/// Each kernel sums a product's terms in its own order, so a seed and config give the same
/// learning curve only on the same kernel.
pub fn matrix_kernel() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            "avx512f"
        } else if std::arch::is_x86_feature_detected!("fma") {
            "fma"
        } else {
            "scalar"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

/// The nonlinearity applied after a bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// No nonlinearity: an output layer or the input projection of a recurrent cell.
    Identity,
    /// `max(x, 0)`, NaN kept: every hidden layer of the paper's networks.
    Relu,
}

impl Activation {
    fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            // Not `x.max(0.0)`, which would turn a NaN into 0 and hide it from the
            // non-finite checks downstream.
            Activation::Relu => {
                if x < 0.0 {
                    0.0
                } else {
                    x
                }
            }
        }
    }
}

/// `e^x` for `f32`, as a branch-free polynomial the compiler can vectorise.
///
/// Cody–Waite range reduction `x = n ln 2 + r`, `|r| <= ln 2 / 2`, then Cephes' degree-6
/// polynomial for `e^r`, scaled by `2^n` through the exponent bits. The input is clamped to
/// `[-87.3, 88.37]`, where `e^x` is a normal `f32`; NaN stays NaN.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding 1.5 * 2^23 rounds to an integer held in the low mantissa bits.
    const SHIFTER: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.37);
    let shifted = x * LOG2E + SHIFTER;
    let n = shifted - SHIFTER;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e_r = p * r * r + r + 1.0;
    let n_int = (shifted.to_bits() as i32).wrapping_sub(SHIFTER.to_bits() as i32);
    let scale = f32::from_bits((n_int.wrapping_add(127) << 23) as u32);
    e_r * scale
}

/// `1 / (1 + e^-x)`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh(x)`, computed as `2 sigmoid(2x) - 1` (absolute error below 1e-7).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    2.0 / (1.0 + exp(-2.0 * x)) - 1.0
}

/// Applies [`sigmoid`] to every entry.
pub fn sigmoid_in_place(xs: &mut [f32]) {
    for x in xs {
        *x = sigmoid(*x);
    }
}

/// Applies [`tanh`] to every entry.
pub fn tanh_in_place(xs: &mut [f32]) {
    for x in xs {
        *x = tanh(*x);
    }
}

/// `act(x W^T + b)` for `x [N, in]`, `W [out, in]`, `b [out]`, as one op with its own backward.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, activation: Activation) -> Result<Tensor> {
    x.apply_op3(w, b, LinearOp(activation))
}

/// `lhs @ rhs` for host matrices addressed by layouts (offsets and transposes allowed),
/// without copying either operand.
pub(crate) fn matmul(lhs: &CpuStorage, lhs_l: &Layout, rhs: &CpuStorage, rhs_l: &Layout) -> Result<Vec<f32>> {
    let (m, k) = lhs_l.shape().dims2()?;
    let (k_rhs, n) = rhs_l.shape().dims2()?;
    if k != k_rhs {
        bail!("matmul: [{m}, {k}] @ [{k_rhs}, {n}]");
    }
    match lhs.matmul(rhs, (1, m, n, k), lhs_l, rhs_l)? {
        CpuStorage::F32(out) => Ok(out),
        _ => bail!("matmul: expected f32 operands"),
    }
}

/// Runs `f` on a tensor's CPU storage and layout.
pub(crate) fn with_storage<R>(tensor: &Tensor, f: impl FnOnce(&CpuStorage, &Layout) -> Result<R>) -> Result<R> {
    let (storage, layout) = tensor.storage_and_layout();
    match &*storage {
        Storage::Cpu(cpu) => f(cpu, layout),
        _ => bail!("recall-nn runs on the CPU device only"),
    }
}

/// The contiguous `f32` data a layout addresses in a CPU storage.
pub(crate) fn contiguous_f32<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("{op}: expected a contiguous f32 tensor, got strides {:?}", layout.stride()),
    }
}

/// Runs `f` on a tensor's `f32` entries in row-major order, without copying when it is contiguous.
pub fn with_host<R>(tensor: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let tensor = tensor.contiguous()?;
    let (storage, layout) = tensor.storage_and_layout();
    match &*storage {
        Storage::Cpu(cpu) => Ok(f(contiguous_f32(cpu, layout, "host read")?)),
        _ => bail!("recall-nn runs on the CPU device only"),
    }
}

/// Sums the rows of `grad [N, F]` into `[F]`, in row order.
pub(crate) fn column_sums(grad: &[f32], columns: usize) -> Vec<f32> {
    let mut sums = vec![0.0f32; columns];
    for row in grad.chunks_exact(columns) {
        for (s, g) in sums.iter_mut().zip(row) {
            *s += g;
        }
    }
    sums
}

struct LinearOp(Activation);

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        match self.0 {
            Activation::Identity => "linear",
            Activation::Relu => "linear-relu",
        }
    }

    fn cpu_fwd(
        &self,
        xs: &CpuStorage,
        xl: &Layout,
        ws: &CpuStorage,
        wl: &Layout,
        bs: &CpuStorage,
        bl: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (rows, _) = xl.shape().dims2()?;
        let (out_dim, _) = wl.shape().dims2()?;
        let b = contiguous_f32(bs, bl, self.name())?;
        if b.len() != out_dim {
            bail!("{}: bias has {} entries for {out_dim} outputs", self.name(), b.len());
        }
        let mut y = matmul(xs, xl, ws, &wl.transpose(0, 1)?)?;
        for row in y.chunks_exact_mut(out_dim) {
            for (y, b) in row.iter_mut().zip(b) {
                *y = self.0.apply(*y + b);
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((rows, out_dim))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (rows, out_dim) = grad.dims2()?;
        // The gradient with respect to the pre-activation x W^T + b.
        let g = match self.0 {
            Activation::Identity => grad.contiguous()?,
            Activation::Relu => {
                let masked = with_host(res, |y| {
                    with_host(grad, |g| y.iter().zip(g).map(|(&y, &g)| if y > 0.0 { g } else { 0.0 }).collect())
                })??;
                Tensor::from_vec(masked, (rows, out_dim), &Device::Cpu)?
            }
        };
        let dx = if x.track_op() { Some(g.matmul(&w.detach())?) } else { None };
        let dw = if w.track_op() { Some(g.t()?.matmul(&x.detach())?) } else { None };
        let db = if b.track_op() {
            Some(Tensor::from_vec(with_host(&g, |g| column_sums(g, out_dim))?, out_dim, &Device::Cpu)?)
        } else {
            None
        };
        Ok((dx, dw, db))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_within_float_precision_of_libm() {
        let mut x = -87.0f32;
        while x < 88.0 {
            let (ours, libm) = (exp(x), (x as f64).exp());
            let rel = ((ours as f64 - libm) / libm).abs();
            assert!(rel < 2.5e-7, "exp({x}) = {ours}, libm {libm}, relative error {rel}");
            x += 0.0137;
        }
        assert!(exp(f32::NAN).is_nan());
        assert!(exp(-1000.0) >= 0.0 && exp(-1000.0) < 1e-37);
        assert!(exp(1000.0).is_finite());
    }

    #[test]
    fn sigmoid_and_tanh_match_f64() {
        let mut x = -30.0f32;
        while x < 30.0 {
            let s = 1.0 / (1.0 + (-(x as f64)).exp());
            assert!((sigmoid(x) as f64 - s).abs() < 1e-7, "sigmoid({x})");
            assert!((tanh(x) as f64 - (x as f64).tanh()).abs() < 2e-7, "tanh({x})");
            x += 0.0071;
        }
    }

    /// `relu(x W^T + b)` and its gradients, worked by hand for a 2×2 case.
    #[test]
    fn linear_relu_forward_and_backward() -> Result<()> {
        let dev = Device::Cpu;
        let var = |t: Tensor| candle_core::Var::from_tensor(&t);
        let x = var(Tensor::new(&[[1.0f32, 2.0], [-1.0, 0.5]], &dev)?)?;
        let w = var(Tensor::new(&[[0.5f32, -1.0], [1.0, 1.0]], &dev)?)?;
        let b = var(Tensor::new(&[0.25f32, -0.5], &dev)?)?;
        let y = linear(&x, &w, &b, Activation::Relu)?;
        // x W^T + b = [[-1.25, 2.5], [-0.75, -1.0]].
        assert_eq!(y.to_vec2::<f32>()?, vec![vec![0.0, 2.5], vec![0.0, 0.0]]);
        let grads = (y * Tensor::new(&[[1.0f32, 2.0], [3.0, 4.0]], &dev)?)?.sum_all()?.backward()?;
        // Only the (0, 1) entry is active, with upstream gradient 2.
        assert_eq!(grads.get(&x).unwrap().to_vec2::<f32>()?, vec![vec![2.0, 2.0], vec![0.0, 0.0]]);
        assert_eq!(grads.get(&w).unwrap().to_vec2::<f32>()?, vec![vec![0.0, 0.0], vec![2.0, 4.0]]);
        assert_eq!(grads.get(&b).unwrap().to_vec1::<f32>()?, vec![0.0, 2.0]);
        Ok(())
    }

    #[test]
    fn an_untracked_input_gets_no_gradient() -> Result<()> {
        let dev = Device::Cpu;
        let x = Tensor::new(&[[1.0f32, 2.0]], &dev)?;
        let w = candle_core::Var::from_tensor(&Tensor::new(&[[0.5f32, -1.0]], &dev)?)?;
        let b = Tensor::new(&[0.25f32], &dev)?;
        let grads = linear(&x, &w, &b, Activation::Identity)?.sum_all()?.backward()?;
        assert!(grads.get(&x).is_none() && grads.get(&b).is_none());
        assert_eq!(grads.get(&w).unwrap().to_vec2::<f32>()?, vec![vec![1.0, 2.0]]);
        Ok(())
    }
}
