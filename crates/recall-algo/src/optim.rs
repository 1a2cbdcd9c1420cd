//! Adam and the polyak step of target networks, fused on the host.
//!
//! [`Adam`] is PyTorch's `torch.optim.Adam` with its defaults (β1 0.9, β2 0.999, ε 1e-8, no
//! weight decay): `m ← β1 m + (1 - β1) g`, `v ← β2 v + (1 - β2) g²`,
//! `p ← p - lr (m / (1 - β1^t)) / (sqrt(v / (1 - β2^t)) + ε)`. One pass per parameter computes
//! the new moments and values into scratch buffers; they are committed only when every one of
//! them is finite, so a step that would put a NaN or an infinity into a network or into its
//! moments changes nothing and reports [`Step::NonFinite`].
//!
//! [`polyak`] moves a target network toward its trained network: `targ ← τ net + (1 - τ) targ`.
//!
//! Checkpoint names: `{prefix}exp_avg.{param}`, `{prefix}exp_avg_sq.{param}` (PyTorch's state
//! names) and the metadata `{prefix}step`.

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp1, InplaceOp2, Layout, Tensor, Var, bail};
use multiversion::multiversion;
use recall_nn::kernels::with_host;
use recall_nn::{Checkpoint, Params};

use std::time::{Duration, Instant};

use crate::AlgoError;

const BETA1: f32 = 0.9;
const BETA2: f32 = 0.999;
const EPS: f32 = 1e-8;

/// Whether an optimiser step was applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Applied,
    /// A gradient, moment or new value was not finite; nothing changed.
    NonFinite,
}

/// Adam over the parameters of one or more networks.
#[derive(Debug)]
pub struct Adam {
    lr: f32,
    /// `t`: steps applied so far.
    step: u64,
    slots: Vec<Slot>,
}

/// One parameter's optimiser state.
#[derive(Debug)]
struct Slot {
    name: String,
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
    /// Scratch for the candidate `m`, `v` and parameter values of the step in progress.
    next_m: Vec<f32>,
    next_v: Vec<f32>,
    next_p: Vec<f32>,
    /// Whether the step in progress has a gradient for this parameter (PyTorch skips
    /// parameters without one, moments included).
    pending: bool,
}

/// One parameter's values, gradient and moments before a step.
struct Current<'a> {
    p: &'a [f32],
    g: &'a [f32],
    m: &'a [f32],
    v: &'a [f32],
}

/// Where a step's candidate moments and values go.
struct Next<'a> {
    m: &'a mut [f32],
    v: &'a mut [f32],
    p: &'a mut [f32],
}

/// Writes one parameter's candidate moments and values; returns how many are not finite.
/// Compiled for AVX2+FMA beside the baseline: the same bits, in wider registers.
#[multiversion(targets("x86_64+avx+avx2+fma"))]
fn adam_candidates(now: Current, next: Next, step_size: f32, inv_sqrt_c2: f32) -> u32 {
    // Equal-length slices let the compiler drop bounds checks and vectorise.
    let n = now.p.len();
    let (p, g, m, v) = (now.p, &now.g[..n], &now.m[..n], &now.v[..n]);
    let (next_m, next_v, next_p) = (&mut next.m[..n], &mut next.v[..n], &mut next.p[..n]);
    let mut non_finite = 0u32;
    for k in 0..n {
        let m1 = BETA1 * m[k] + (1.0 - BETA1) * g[k];
        let v1 = BETA2 * v[k] + (1.0 - BETA2) * g[k] * g[k];
        let p1 = p[k] - step_size * m1 / (v1.sqrt() * inv_sqrt_c2 + EPS);
        non_finite += u32::from(!(p1.is_finite() & m1.is_finite() & v1.is_finite()));
        (next_m[k], next_v[k], next_p[k]) = (m1, v1, p1);
    }
    non_finite
}

impl Adam {
    pub fn new(params: &[&Params], lr: f64) -> Self {
        let slots = params
            .iter()
            .flat_map(|p| p.iter())
            .map(|(name, var)| {
                let n = var.elem_count();
                Slot {
                    name: name.to_string(),
                    var: var.clone(),
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                    next_m: vec![0.0; n],
                    next_v: vec![0.0; n],
                    next_p: vec![0.0; n],
                    pending: false,
                }
            })
            .collect();
        Self { lr: lr as f32, step: 0, slots }
    }

    /// Steps every parameter that has a gradient in one of `grads`, or none if any result is
    /// not finite. (Networks whose losses were backpropagated apart, as the critics on
    /// threads of their own, bring a store each.)
    pub fn step(&mut self, grads: &[&GradStore]) -> Result<Step, AlgoError> {
        let t = (self.step + 1) as i32;
        let step_size = self.lr / (1.0 - BETA1.powi(t));
        let inv_sqrt_c2 = 1.0 / (1.0 - BETA2.powi(t)).sqrt();
        let mut finite = true;
        for slot in &mut self.slots {
            slot.pending = false;
            let Some(grad) = grads.iter().find_map(|store| store.get(slot.var.as_tensor())) else { continue };
            slot.pending = true;
            let Slot { var, m, v, next_m, next_v, next_p, .. } = slot;
            let non_finite = with_host(var.as_tensor(), |p| {
                with_host(grad, |g| {
                    adam_candidates(
                        Current { p, g, m, v },
                        Next { m: next_m, v: next_v, p: next_p },
                        step_size,
                        inv_sqrt_c2,
                    )
                })
            })??;
            finite &= non_finite == 0;
        }
        if !finite {
            return Ok(Step::NonFinite);
        }
        for slot in self.slots.iter_mut().filter(|s| s.pending) {
            std::mem::swap(&mut slot.m, &mut slot.next_m);
            std::mem::swap(&mut slot.v, &mut slot.next_v);
            slot.var.as_tensor().inplace_op1(&Overwrite(&slot.next_p))?;
        }
        self.step += 1;
        Ok(Step::Applied)
    }

    /// Stores the moments and the step count under `prefix`.
    pub fn save(&self, checkpoint: &mut Checkpoint, prefix: &str) -> Result<(), AlgoError> {
        for slot in &self.slots {
            let shape = slot.var.shape();
            checkpoint.put_tensor(
                format!("{prefix}exp_avg.{}", slot.name),
                Tensor::from_slice(&slot.m, shape, slot.var.device())?,
            );
            checkpoint.put_tensor(
                format!("{prefix}exp_avg_sq.{}", slot.name),
                Tensor::from_slice(&slot.v, shape, slot.var.device())?,
            );
        }
        checkpoint.put_meta(format!("{prefix}step"), self.step);
        Ok(())
    }

    /// Restores what [`Adam::save`] stored under `prefix`.
    pub fn restore(&mut self, checkpoint: &Checkpoint, prefix: &str) -> Result<(), AlgoError> {
        for slot in &mut self.slots {
            for (state, kind) in [(&mut slot.m, "exp_avg"), (&mut slot.v, "exp_avg_sq")] {
                let name = format!("{prefix}{kind}.{}", slot.name);
                let saved = checkpoint.tensor(&name)?;
                if saved.elem_count() != state.len() {
                    return Err(AlgoError::Checkpoint(format!("optimiser state `{name}` has the wrong size")));
                }
                *state = saved.flatten_all()?.to_vec1::<f32>()?;
            }
        }
        self.step = checkpoint.meta_parsed(&format!("{prefix}step"))?;
        Ok(())
    }
}

/// `targ ← τ net + (1 - τ) targ` for every parameter (same names, same order).
pub fn polyak(target: &Params, net: &Params, tau: f64) -> Result<(), AlgoError> {
    for ((t_name, t), (n_name, n)) in target.iter().zip(net.iter()) {
        if t_name != n_name {
            return Err(AlgoError::Checkpoint(format!("target `{t_name}` does not match network `{n_name}`")));
        }
        t.as_tensor().inplace_op2(n.as_tensor(), &Polyak(tau as f32))?;
    }
    Ok(())
}

/// Overwrites a contiguous `f32` tensor with the given values.
struct Overwrite<'a>(&'a [f32]);

impl InplaceOp1 for Overwrite<'_> {
    fn name(&self) -> &'static str {
        "overwrite"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> candle_core::Result<()> {
        let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets()) else {
            bail!("overwrite: expected a contiguous f32 tensor");
        };
        data[start..end].copy_from_slice(self.0);
        Ok(())
    }
}

/// The polyak step with factor `τ`, in place on the target.
struct Polyak(f32);

impl InplaceOp2 for Polyak {
    fn name(&self) -> &'static str {
        "polyak"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        src: &CpuStorage,
        src_l: &Layout,
    ) -> candle_core::Result<()> {
        let tau = self.0;
        let (CpuStorage::F32(targ), Some((t0, t1))) = (dst, dst_l.contiguous_offsets()) else {
            bail!("polyak: expected a contiguous f32 target");
        };
        let (CpuStorage::F32(net), Some((n0, n1))) = (src, src_l.contiguous_offsets()) else {
            bail!("polyak: expected a contiguous f32 network");
        };
        if t1 - t0 != n1 - n0 {
            bail!("polyak: target and network sizes differ");
        }
        for (t, n) in targ[t0..t1].iter_mut().zip(&net[n0..n1]) {
            *t = tau * n + (1.0 - tau) * *t;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor};
    use candle_nn::Init;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use recall_nn::SeededInit;

    use super::*;

    fn params(values: &[f32]) -> Params {
        let init = SeededInit::new(ChaCha8Rng::seed_from_u64(0));
        for (k, &v) in values.iter().enumerate() {
            init.builder().get_with_hints(1, &format!("p{k}"), Init::Const(v as f64)).unwrap();
        }
        init.into_params()
    }

    fn values(p: &Params) -> Vec<f32> {
        p.iter().map(|(_, v)| v.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0]).collect()
    }

    #[test]
    fn polyak_moves_the_target_by_tau() {
        let target = params(&[1.0, -2.0]);
        let net = params(&[3.0, 2.0]);
        polyak(&target, &net, 0.25).unwrap();
        assert_eq!(values(&target), vec![0.25 * 3.0 + 0.75 * 1.0, 0.25 * 2.0 + 0.75 * -2.0]);
        assert_eq!(values(&net), vec![3.0, 2.0], "the network is untouched");
        polyak(&target, &net, 1.0).unwrap();
        assert_eq!(values(&target), values(&net));
    }

    /// Two Adam steps on `loss = p²/2` (gradient `p`) against the formula worked by hand:
    /// step 1 moves by `lr` (the bias-corrected ratio m̂/sqrt(v̂) is `sign(g)`), step 2 by
    /// `lr · m̂₂ / (sqrt(v̂₂) + ε)`.
    #[test]
    fn adam_follows_pytorchs_update() {
        let p = params(&[2.0]);
        let mut adam = Adam::new(&[&p], 0.1);
        let var = p.iter().next().unwrap().1.clone();
        let grad_step = |adam: &mut Adam| {
            let loss = (var.as_tensor().sqr().unwrap() * 0.5).unwrap().sum_all().unwrap();
            adam.step(&[&loss.backward().unwrap()]).unwrap()
        };
        assert_eq!(grad_step(&mut adam), Step::Applied);
        let p1 = values(&p)[0];
        assert!((p1 - 1.9).abs() < 1e-6, "{p1}");
        assert_eq!(grad_step(&mut adam), Step::Applied);
        let (g1, g2) = (2.0f64, f64::from(p1));
        let m = (0.9 * 0.1 * g1 + 0.1 * g2) / (1.0 - 0.81);
        let v = (0.999 * 0.001 * g1 * g1 + 0.001 * g2 * g2) / (1.0 - 0.999f64.powi(2));
        let expected = f64::from(p1) - 0.1 * m / (v.sqrt() + 1e-8);
        assert!((f64::from(values(&p)[0]) - expected).abs() < 1e-6);
        assert_eq!(adam.step, 2);
    }

    #[test]
    fn a_non_finite_gradient_changes_nothing() {
        let p = params(&[2.0, 3.0]);
        let mut adam = Adam::new(&[&p], 0.1);
        let vars: Vec<Var> = p.iter().map(|(_, v)| v.clone()).collect();
        let nan = Tensor::new(&[f32::NAN], &Device::Cpu).unwrap();
        // p0 gets a finite gradient, p1 a NaN one: neither may move.
        let loss = (vars[0].as_tensor().sum_all().unwrap() + (vars[1].as_tensor() * &nan).unwrap().sum_all().unwrap())
            .unwrap();
        assert_eq!(adam.step(&[&loss.backward().unwrap()]).unwrap(), Step::NonFinite);
        assert_eq!(values(&p), vec![2.0, 3.0]);
        assert_eq!(adam.step, 0);
        assert!(adam.slots.iter().all(|s| s.m.iter().all(|&m| m == 0.0)), "moments untouched");
    }
}

/// Wall time updates spend in each phase, summed over updates; `recall bench learner`
/// prints the shares. Forward is what remains of an update after the other two.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    pub forward: Duration,
    pub backward: Duration,
    /// Adam steps and polyak averaging.
    pub optimiser: Duration,
}

impl PhaseTimes {
    pub(crate) fn optimiser<T>(&mut self, work: impl FnOnce() -> T) -> T {
        let clock = Instant::now();
        let out = work();
        self.optimiser += clock.elapsed();
        out
    }
}

/// `work` on every item, in order: on the calling thread alone, or with `threads` ≥ 2 the
/// first item on the calling thread while a second thread takes the rest.
pub(crate) fn side_by_side<T: Sync, R: Send>(threads: usize, items: &[T], work: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let Some((first, rest)) = items.split_first() else { return Vec::new() };
    let (first, rest) = beside(threads, || work(first), || rest.iter().map(&work).collect::<Vec<_>>());
    std::iter::once(first).chain(rest).collect()
}

/// `first` and `second`: one after the other, or with `threads` ≥ 2 the second on a thread
/// of its own while the calling thread does the first.
pub(crate) fn beside<A: Send, B: Send>(
    threads: usize,
    first: impl FnOnce() -> A + Send,
    second: impl FnOnce() -> B + Send,
) -> (A, B) {
    if threads < 2 {
        let a = first();
        return (a, second());
    }
    std::thread::scope(|scope| {
        let other = scope.spawn(second);
        let a = first();
        (a, other.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
    })
}

/// Backpropagates `loss` and steps `opt` with the gradients, timing both phases.
pub(crate) fn backward_and_step(opt: &mut Adam, loss: &Tensor, phases: &mut PhaseTimes) -> Result<Step, AlgoError> {
    let clock = Instant::now();
    let grads = loss.backward()?;
    phases.backward += clock.elapsed();
    phases.optimiser(|| opt.step(&[&grads]))
}
