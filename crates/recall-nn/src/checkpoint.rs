//! Safetensors input and output: [`Checkpoint`], the learner's whole state in one file, and
//! actor snapshots, the bytes the learner broadcasts to rollout workers.
//!
//! A checkpoint holds named tensors (networks under their own names, target networks under
//! `target.`, optimiser moments under the optimiser's prefix) and string metadata (counters,
//! generator states), so PyTorch's `safetensors.torch.load_file` reads the networks as
//! `state_dict`s. Files are written to a temporary name and renamed, so a crash while
//! writing never replaces the last good checkpoint with a torn one.
//!
//! A snapshot is the actor's parameters alone, under their names (`actor.…`), with the
//! metadata key `format` = [`SNAPSHOT_FORMAT`].

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::str::FromStr;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use crate::NnError;
use crate::init::Params;

/// The `format` metadata of an actor snapshot.
pub const SNAPSHOT_FORMAT: &str = "recall-actor-snapshot/1";

/// Named tensors and metadata, saved together.
#[derive(Debug, Default)]
pub struct Checkpoint {
    tensors: BTreeMap<String, Tensor>,
    metadata: BTreeMap<String, String>,
}

impl Checkpoint {
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores a copy of every parameter as `{prefix}{name}`.
    pub fn put_params(&mut self, prefix: &str, params: &Params) -> Result<(), NnError> {
        for (name, var) in params.iter() {
            self.put_tensor(format!("{prefix}{name}"), var.as_detached_tensor().copy()?);
        }
        Ok(())
    }

    pub fn put_tensor(&mut self, name: impl Into<String>, tensor: Tensor) {
        self.tensors.insert(name.into(), tensor);
    }

    pub fn put_meta(&mut self, key: impl Into<String>, value: impl ToString) {
        self.metadata.insert(key.into(), value.to_string());
    }

    /// Sets every parameter from `{prefix}{name}`; the shapes must match.
    pub fn restore_params(&self, prefix: &str, params: &Params) -> Result<(), NnError> {
        for (name, var) in params.iter() {
            let key = format!("{prefix}{name}");
            let saved = self.tensor(&key)?;
            if saved.dims() != var.dims() {
                return Err(NnError::CheckpointShape {
                    name: key,
                    expected: var.dims().to_vec(),
                    found: saved.dims().to_vec(),
                });
            }
            var.set(saved)?;
        }
        Ok(())
    }

    pub fn tensor(&self, name: &str) -> Result<&Tensor, NnError> {
        self.tensors.get(name).ok_or_else(|| NnError::MissingTensor(name.to_string()))
    }

    pub fn meta(&self, key: &str) -> Result<&str, NnError> {
        self.metadata.get(key).map(String::as_str).ok_or_else(|| NnError::MissingMeta(key.to_string()))
    }

    /// Every metadata entry whose key starts with `prefix`, the prefix removed.
    pub fn meta_under(&self, prefix: &str) -> BTreeMap<String, String> {
        self.metadata
            .iter()
            .filter_map(|(key, value)| Some((key.strip_prefix(prefix)?.to_string(), value.clone())))
            .collect()
    }

    /// The metadata value under `key`, parsed.
    pub fn meta_parsed<T: FromStr>(&self, key: &str) -> Result<T, NnError> {
        let raw = self.meta(key)?;
        raw.parse().map_err(|_| NnError::BadMeta { key: key.to_string(), value: raw.to_string() })
    }

    /// Writes the file (through a temporary sibling, renamed into place).
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        let io = |reason| NnError::Io { path: path.display().to_string(), reason };
        let bytes = self.to_bytes()?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        std::fs::write(&tmp, bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a file written by [`Checkpoint::save`].
    pub fn load(path: &Path) -> Result<Self, NnError> {
        let bytes = std::fs::read(path).map_err(|reason| NnError::Io { path: path.display().to_string(), reason })?;
        Self::from_bytes(&bytes)
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>, NnError> {
        let metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        Ok(safetensors::serialize(self.tensors.iter().map(|(n, t)| (n.as_str(), t)), Some(metadata))?)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, NnError> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)?;
        let metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
        let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?.into_iter().collect();
        Ok(Self { tensors, metadata })
    }
}

/// The actor's parameters as safetensors bytes.
pub fn actor_snapshot(actor: &Params) -> Result<Vec<u8>, NnError> {
    let mut snapshot = Checkpoint::new();
    snapshot.put_params("", actor)?;
    snapshot.put_meta("format", SNAPSHOT_FORMAT);
    snapshot.to_bytes()
}

/// A builder over the parameters of a snapshot, for [`Actor::new`](crate::Actor::new) or
/// [`GaussianActor::new`](crate::GaussianActor::new); the network it builds acts only.
pub fn snapshot_builder(bytes: &[u8]) -> Result<VarBuilder<'static>, NnError> {
    let snapshot = Checkpoint::from_bytes(bytes)?;
    let format = snapshot.meta("format")?;
    if format != SNAPSHOT_FORMAT {
        return Err(NnError::BadMeta { key: "format".into(), value: format.to_string() });
    }
    let tensors: HashMap<String, Tensor> = snapshot.tensors.into_iter().collect();
    Ok(VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu))
}
