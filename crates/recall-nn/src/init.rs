//! Seeded parameter creation, and [`Params`], the named variables of one network.
//!
//! candle's CPU generator cannot be seeded, so no parameter comes from candle's initialisers:
//! [`SeededInit`] is a `VarBuilder` backend that draws every value on the host from a
//! `ChaCha8Rng`, in the order the constructors ask for them. The constructors pass PyTorch's
//! defaults as hints (`U(-1/sqrt(fan_in), 1/sqrt(fan_in))` for `nn.Linear`,
//! `U(-1/sqrt(H), 1/sqrt(H))` for `nn.LSTM`/`nn.GRU`), so the same seed gives bitwise the same
//! network, and a network is distributed as PyTorch would initialise it.
//!
//! A network's [`Params`] then serve everything that is not a forward pass: the optimiser
//! steps them, target networks start as their [deep copy](Params::deep_copy), checkpoints
//! save and restore them, and [`Params::frozen`] builds a second view of the same network
//! whose forward passes record no gradients (a target network, or the critic inside the
//! actor loss) but see every update, because they share the variables' storage.

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::{DType, Device, Result, Shape, Tensor, Var, bail};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A `VarBuilder` backend creating each requested parameter once, drawn from a seeded stream.
pub struct SeededInit {
    rng: Mutex<ChaCha8Rng>,
    vars: Mutex<Vec<(String, Var)>>,
}

impl SeededInit {
    pub fn new(rng: ChaCha8Rng) -> Self {
        Self { rng: Mutex::new(rng), vars: Mutex::new(Vec::new()) }
    }

    /// A builder to pass to a network constructor.
    pub fn builder(&self) -> VarBuilder<'_> {
        VarBuilder::from_backend(Box::new(self), DType::F32, Device::Cpu)
    }

    /// The parameters created so far.
    pub fn into_params(self) -> Params {
        Params::new(self.vars.into_inner().expect("the variable lock is never poisoned"))
    }
}

impl SimpleBackend for &SeededInit {
    fn get(&self, shape: Shape, name: &str, init: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        if dtype != DType::F32 {
            bail!("`{name}`: recall-nn keeps its parameters in f32, not {dtype:?}");
        }
        let mut vars = self.vars.lock().expect("the variable lock is never poisoned");
        if vars.iter().any(|(n, _)| n == name) {
            bail!("parameter `{name}` was requested twice; every network owns its own parameters");
        }
        let count = shape.elem_count();
        let values: Vec<f32> = match init {
            Init::Uniform { lo, up } => {
                let mut rng = self.rng.lock().expect("the generator lock is never poisoned");
                let (lo, up) = (lo as f32, up as f32);
                (0..count).map(|_| rng.random_range(lo..up)).collect()
            }
            Init::Const(value) => vec![value as f32; count],
            other => bail!(
                "`{name}`: recall-nn draws parameters only from seeded uniform or constant initialisers, not {other:?}"
            ),
        };
        let var = Var::from_vec(values, shape, dev)?;
        vars.push((name.to_string(), var.clone()));
        Ok(var.into_inner())
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        bail!("`{name}`: a seeded initialiser needs the parameter's shape")
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.vars.lock().expect("the variable lock is never poisoned").iter().any(|(n, _)| n == name)
    }
}

/// The variables of one network, sorted by name.
#[derive(Debug, Clone)]
pub struct Params {
    vars: Vec<(String, Var)>,
}

impl Params {
    fn new(mut vars: Vec<(String, Var)>) -> Self {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        Self { vars }
    }

    /// `(name, variable)` in name order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = (&str, &Var)> {
        self.vars.iter().map(|(n, v)| (n.as_str(), v))
    }

    /// A builder handing out detached views of these variables: a network built from it
    /// computes with the current values and records no gradients.
    pub fn frozen(&self) -> VarBuilder<'static> {
        let views: HashMap<String, Tensor> =
            self.vars.iter().map(|(n, v)| (n.clone(), v.as_detached_tensor())).collect();
        VarBuilder::from_tensors(views, DType::F32, &Device::Cpu)
    }

    /// New variables with the same names and values (a target network's start).
    pub fn deep_copy(&self) -> Result<Params> {
        let vars = self
            .vars
            .iter()
            .map(|(n, v)| Ok((n.clone(), Var::from_tensor(&v.as_detached_tensor())?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Params { vars })
    }

    /// Whether every value is finite.
    pub fn all_finite(&self) -> Result<bool> {
        for (_, v) in &self.vars {
            if !crate::kernels::with_host(v.as_tensor(), |x| x.iter().all(|x| x.is_finite()))? {
                return Ok(false);
            }
        }
        Ok(true)
    }
}
