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
//! The matrix products are gemm's, called with candle's parameters but into buffers that are
//! not zero-filled first ([`matmul_into`]); [`matrix_kernel`] names the kernel this machine
//! runs. The elementwise loops are compiled twice, for the x86-64 baseline (SSE2) and for
//! AVX2+FMA, and `multiversion` picks one at run time: the same IEEE operations in wider
//! registers, so both give the same bits (Rust never fuses a multiply and an add by itself).

use candle_core::{CpuStorage, CustomOp3, Device, Layout, Result, Shape, Storage, Tensor, bail};
use multiversion::multiversion;

/// The matrix-product kernel gemm runs on this machine (for [`matmul_into`]), chosen at run time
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
    #[inline(always)]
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

/// Applies [`sigmoid`] to every entry. Inlined into its callers, so it runs at their
/// instruction set (the recurrence's steps are compiled for AVX2+FMA as well).
#[inline(always)]
pub fn sigmoid_in_place(xs: &mut [f32]) {
    for x in xs {
        *x = sigmoid(*x);
    }
}

/// Applies [`tanh`] to every entry; inlined like [`sigmoid_in_place`].
#[inline(always)]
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
pub(crate) fn matmul(lhs: &[f32], lhs_l: &Layout, rhs: &[f32], rhs_l: &Layout) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    matmul_into(&mut out, lhs, lhs_l, rhs, rhs_l)?;
    Ok(out)
}

/// [`matmul`] into `out`, whose allocation is reused: its old entries are dropped, never read.
///
/// This calls gemm as candle's CPU backend does (`dst = 1 · lhs rhs`, the destination not
/// read, one thread), so the products are bit-identical to candle's, but writes into memory
/// it has not zero-filled first: candle's own matmul fills every output with zeros that the
/// product then overwrites.
#[allow(unsafe_code)]
pub(crate) fn matmul_into(out: &mut Vec<f32>, lhs: &[f32], lhs_l: &Layout, rhs: &[f32], rhs_l: &Layout) -> Result<()> {
    let (m, k) = lhs_l.shape().dims2()?;
    let (k_rhs, n) = rhs_l.shape().dims2()?;
    if k != k_rhs {
        bail!("matmul: [{m}, {k}] @ [{k_rhs}, {n}]");
    }
    let lhs = addressed(lhs, lhs_l, "matmul lhs")?;
    let rhs = addressed(rhs, rhs_l, "matmul rhs")?;
    out.clear();
    if k == 0 {
        out.resize(m * n, 0.0);
        return Ok(());
    }
    out.reserve(m * n);
    let (lhs_rs, lhs_cs) = (lhs_l.stride()[0] as isize, lhs_l.stride()[1] as isize);
    let (rhs_rs, rhs_cs) = (rhs_l.stride()[0] as isize, rhs_l.stride()[1] as isize);
    // SAFETY: `addressed` checked that every entry the two layouts address lies inside its
    // slice; the destination is `m · n` entries of `out`'s spare capacity, row-major. With
    // `read_dst` false gemm writes every destination entry (k >= 1) and reads none, so all
    // `m · n` are initialised when `set_len` runs.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.spare_capacity_mut().as_mut_ptr().cast::<f32>(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            rhs_cs,
            rhs_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
        out.set_len(m * n);
    }
    Ok(())
}

/// The data from a 2-D layout's first entry on, after checking that every entry the layout
/// addresses lies inside it.
fn addressed<'a>(data: &'a [f32], layout: &Layout, what: &str) -> Result<&'a [f32]> {
    let (rows, columns) = layout.shape().dims2()?;
    let start = layout.start_offset();
    if rows * columns == 0 {
        return Ok(&data[start.min(data.len())..]);
    }
    let last = start + (rows - 1) * layout.stride()[0] + (columns - 1) * layout.stride()[1];
    if last >= data.len() {
        bail!("{what}: layout {:?} reaches past the {} entries of its storage", layout, data.len());
    }
    Ok(&data[start..])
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
#[multiversion(targets("x86_64+avx+avx2+fma"))]
pub(crate) fn column_sums(grad: &[f32], columns: usize) -> Vec<f32> {
    let mut sums = vec![0.0f32; columns];
    for row in grad.chunks_exact(columns) {
        for (s, g) in sums.iter_mut().zip(row) {
            *s += g;
        }
    }
    sums
}

/// `y += b` on every row of `y`.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn add_bias(y: &mut [f32], b: &[f32]) {
    for row in y.chunks_exact_mut(b.len()) {
        for (y, b) in row.iter_mut().zip(b) {
            *y += b;
        }
    }
}

/// `y = relu(y + b)` on every row of `y`.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn add_bias_relu(y: &mut [f32], b: &[f32]) {
    for row in y.chunks_exact_mut(b.len()) {
        for (y, b) in row.iter_mut().zip(b) {
            *y = Activation::Relu.apply(*y + b);
        }
    }
}

/// The upstream gradient `g` where the ReLU's output `y` is positive, 0 elsewhere.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn relu_mask(y: &[f32], g: &[f32]) -> Vec<f32> {
    y.iter().zip(g).map(|(&y, &g)| if y > 0.0 { g } else { 0.0 }).collect()
}

/// `a @ b`, or `a^T @ b` with `transpose_a`, of host tensors, as an untracked tensor.
fn product(a: &Tensor, transpose_a: bool, b: &Tensor) -> Result<Tensor> {
    let data = with_storage(a, |a_s, a_l| {
        let a_l = if transpose_a { a_l.transpose(0, 1)? } else { a_l.clone() };
        with_storage(b, |b_s, b_l| matmul(a_s.as_slice()?, &a_l, b_s.as_slice()?, b_l))
    })?;
    let rows = if transpose_a { a.dim(1)? } else { a.dim(0)? };
    Tensor::from_vec(data, (rows, b.dim(1)?), &Device::Cpu)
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
        let mut y = matmul(xs.as_slice()?, xl, ws.as_slice()?, &wl.transpose(0, 1)?)?;
        match self.0 {
            Activation::Identity => add_bias(&mut y, b),
            Activation::Relu => add_bias_relu(&mut y, b),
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
                let masked = with_host(res, |y| with_host(grad, |g| relu_mask(y, g)))??;
                Tensor::from_vec(masked, (rows, out_dim), &Device::Cpu)?
            }
        };
        let dx = if x.track_op() { Some(product(&g, false, w)?) } else { None };
        let dw = if w.track_op() { Some(product(&g, true, x)?) } else { None };
        let db = if b.track_op() {
            Some(Tensor::from_vec(with_host(&g, |g| column_sums(g, out_dim))?, out_dim, &Device::Cpu)?)
        } else {
            None
        };
        Ok((dx, dw, db))
    }
}

/// Inputs and comparisons for the kernels' tests.
#[cfg(test)]
pub(crate) mod test_data {
    /// Entries in [-1, 1) from a fixed linear congruential sequence.
    pub(crate) fn entries(n: usize, seed: u32) -> Vec<f32> {
        let mut state = seed;
        (0..n)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 8) as f32 / (1u32 << 23) as f32 - 1.0
            })
            .collect()
    }

    /// The bit patterns of `xs`, to compare floats exactly (NaN included).
    pub(crate) fn bits(xs: &[f32]) -> Vec<u32> {
        xs.iter().map(|x| x.to_bits()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::test_data::{bits, entries};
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

    /// An offset lhs and a transposed rhs, as the linear layer and the recurrence address
    /// them, into a reused buffer that holds garbage: candle's matmul to the bit.
    #[test]
    fn matmul_into_gives_candles_bits_in_a_reused_buffer() -> Result<()> {
        let dev = Device::Cpu;
        let (m, k, n, offset) = (37, 29, 19, 11);
        let lhs_data = entries(offset + m * k, 1);
        let rhs_data = entries(n * k, 2);
        let lhs = Tensor::from_slice(&lhs_data[offset..], (m, k), &dev)?;
        let rhs = Tensor::from_slice(&rhs_data, (n, k), &dev)?;
        let candle: Vec<f32> = lhs.matmul(&rhs.t()?)?.flatten_all()?.to_vec1()?;

        let mut out = vec![f32::NAN; 3 * m * n];
        let lhs_l = Layout::contiguous_with_offset((m, k), offset);
        let rhs_l = Layout::contiguous((n, k)).transpose(0, 1)?;
        matmul_into(&mut out, &lhs_data, &lhs_l, &rhs_data, &rhs_l)?;
        assert_eq!(bits(&out), bits(&candle));
        // A product with nothing to sum is zeros, not what the buffer held.
        let empty = Layout::contiguous((m, 0));
        matmul_into(&mut out, &[], &empty, &[], &Layout::contiguous((0, n)))?;
        assert_eq!(out, vec![0.0; m * n]);
        Ok(())
    }

    #[test]
    fn a_layout_past_its_storage_is_an_error() {
        let data = entries(12, 3);
        let err = matmul(&data, &Layout::contiguous_with_offset((3, 4), 1), &data, &Layout::contiguous((4, 3)));
        assert!(err.unwrap_err().to_string().contains("reaches past the 12 entries"));
        let err = matmul(&data, &Layout::contiguous((3, 4)), &data, &Layout::contiguous((3, 4)));
        assert!(err.unwrap_err().to_string().contains("[3, 4] @ [3, 4]"));
    }

    /// The bias and ReLU loops, dispatched (AVX2+FMA where the CPU has it), give the bits of
    /// the scalar functions compiled for the baseline.
    #[test]
    fn the_dispatched_loops_give_the_scalar_bits() {
        let (y, b) = (entries(13 * 7, 4), entries(7, 5));
        let mut biased = y.clone();
        add_bias_relu(&mut biased, &b);
        let scalar: Vec<f32> =
            y.chunks(7).flat_map(|row| row.iter().zip(&b).map(|(y, b)| Activation::Relu.apply(y + b))).collect();
        assert_eq!(bits(&biased), bits(&scalar));
        let g = entries(13 * 7, 6);
        let masked: Vec<f32> = biased.iter().zip(&g).map(|(&y, &g)| if y > 0.0 { g } else { 0.0 }).collect();
        assert_eq!(bits(&relu_mask(&biased, &g)), bits(&masked));
        let mut sums = vec![0.0f32; 7];
        g.chunks(7).for_each(|row| sums.iter_mut().zip(row).for_each(|(s, g)| *s += g));
        assert_eq!(bits(&column_sums(&g, 7)), bits(&sums));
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
