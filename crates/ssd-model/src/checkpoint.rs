//! Saving and loading weights as safetensors files.
//!
//! # Format
//!
//! One [safetensors](https://huggingface.co/docs/safetensors) file per network, readable by
//! Python's `safetensors` package. Tensors are named by their path in the module (for the U-net:
//! `down.0.layers.0.qkv.weight`, ...); linear weights are stored `[d_in, d_out]` (burn's layout,
//! the transpose of PyTorch's). The header's metadata holds strings:
//!
//! - `ssd.format`: `"ssd-model/1"`;
//! - for a [`ConditionPromptedUnet`]: `ssd.unet` (the [`UnetConfig`] as JSON) and `ssd.shape`
//!   (the [`TrajectoryShape`] as JSON), so the file alone rebuilds the network;
//! - whatever the caller adds, e.g. `ssd.normalizer` (the data normaliser's JSON).
//!
//! Files are written to a temporary sibling and renamed into place, so a crash never leaves a
//! truncated checkpoint. Loading checks every tensor's name and shape against the network.

use std::collections::BTreeMap;
use std::path::Path;

use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;

use crate::error::ModelError;
use crate::unet::{ConditionPromptedUnet, TrajectoryShape, UnetConfig};

/// The value of `ssd.format` in files we write.
pub const FORMAT: &str = "ssd-model/1";

/// String metadata stored in a checkpoint's header.
pub type Metadata = BTreeMap<String, String>;

/// Writes `module`'s weights and `metadata` to `path`, atomically.
pub fn save_weights<M: ModuleSnapshot>(
    module: &M,
    path: &Path,
    metadata: &Metadata,
) -> Result<(), ModelError> {
    let tmp = path.with_extension("safetensors.tmp");
    let mut store =
        SafetensorsStore::from_file(&tmp).overwrite(true).metadata("ssd.format", FORMAT);
    for (key, value) in metadata {
        store = store.metadata(key.clone(), value.clone());
    }
    module.save_into(&mut store).map_err(|e| checkpoint_error(path, e.to_string()))?;
    // The store writes its header from hash maps, in a different order each time: sorted, the
    // same weights give the same file, byte for byte.
    let io = |e: std::io::Error| checkpoint_error(path, e.to_string());
    let bytes = canonical_header(&std::fs::read(&tmp).map_err(io)?)
        .ok_or_else(|| checkpoint_error(path, "the written file is not safetensors".into()))?;
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// A safetensors file with its JSON header's keys sorted (at every level) and padded with
/// spaces to a multiple of 8 bytes, as the format asks; the tensor bytes are unchanged (the
/// header's offsets are relative to them). None if `bytes` is not a safetensors file.
fn canonical_header(bytes: &[u8]) -> Option<Vec<u8>> {
    fn sorted(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(map) => {
                let map: BTreeMap<String, serde_json::Value> =
                    map.into_iter().map(|(k, v)| (k, sorted(v))).collect();
                serde_json::to_value(map).expect("a map of JSON values serialises")
            }
            other => other,
        }
    }
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let header: serde_json::Value = serde_json::from_slice(bytes.get(8..8 + n)?).ok()?;
    let mut text = serde_json::to_vec(&sorted(header)).ok()?;
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Some(out)
}

/// Loads the weights in `path` into `module`, which must have exactly the stored tensors with
/// the stored shapes. On error `module` may be partly overwritten: load into a fresh module.
pub fn load_weights<M: ModuleSnapshot>(module: &mut M, path: &Path) -> Result<(), ModelError> {
    read_metadata(path)?; // a clear error for a missing or non-safetensors file
    let mut store = SafetensorsStore::from_file(path);
    let result = module.load_from(&mut store).map_err(|e| checkpoint_error(path, e.to_string()))?;
    if !result.unused.is_empty() {
        return Err(checkpoint_error(
            path,
            format!("holds tensors the network does not have: {}", result.unused.join(", ")),
        ));
    }
    Ok(())
}

/// Writes `module` to `path` in burn's pack format, which keeps its parameters' ids: a module
/// whose optimiser state is saved beside it needs them (the state is keyed by them), where
/// [`save_weights`] keeps only names and values.
pub fn save_pack<M: ModuleSnapshot>(module: &M, path: &Path) -> Result<(), ModelError> {
    let mut store = BurnpackStore::from_file(path).overwrite(true).auto_extension(false);
    module.save_into(&mut store).map_err(|e| checkpoint_error(path, e.to_string()))
}

/// Loads what [`save_pack`] wrote at `path` into `module`, which must hold every stored tensor.
pub fn load_pack<M: ModuleSnapshot>(module: &mut M, path: &Path) -> Result<(), ModelError> {
    if !path.exists() {
        return Err(checkpoint_error(path, "missing from the checkpoint".into()));
    }
    let mut store = BurnpackStore::from_file(path).auto_extension(false);
    let result = module.load_from(&mut store).map_err(|e| checkpoint_error(path, e.to_string()))?;
    if !result.unused.is_empty() {
        let names = result.unused.join(", ");
        return Err(checkpoint_error(path, format!("unexpected tensors {names}")));
    }
    Ok(())
}

/// Reads the metadata of a checkpoint without loading its tensors.
pub fn read_metadata(path: &Path) -> Result<Metadata, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| checkpoint_error(path, e.to_string()))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| checkpoint_error(path, format!("not a safetensors file: {e}")))?;
    Ok(header.metadata().clone().unwrap_or_default().into_iter().collect())
}

impl ConditionPromptedUnet {
    /// Saves the weights with the config and shape that rebuild the network, plus `extra`
    /// metadata (e.g. the normaliser).
    pub fn save(&self, path: &Path, extra: &Metadata) -> Result<(), ModelError> {
        let mut metadata = extra.clone();
        metadata.insert("ssd.unet".into(), to_json(self.config()));
        metadata.insert("ssd.shape".into(), to_json(&self.shape()));
        save_weights(self, path, &metadata)
    }

    /// Rebuilds a network saved by [`save`](Self::save) on `device`; returns it with the
    /// file's metadata.
    pub fn load(path: &Path, device: &Device) -> Result<(Self, Metadata), ModelError> {
        let metadata = read_metadata(path)?;
        let field = |key: &str| {
            metadata.get(key).ok_or_else(|| {
                checkpoint_error(
                    path,
                    format!("no {key:?} in the metadata: not a U-net checkpoint"),
                )
            })
        };
        let config: UnetConfig = serde_json::from_str(field("ssd.unet")?)
            .map_err(|e| checkpoint_error(path, format!("ssd.unet: {e}")))?;
        let shape: TrajectoryShape = serde_json::from_str(field("ssd.shape")?)
            .map_err(|e| checkpoint_error(path, format!("ssd.shape: {e}")))?;
        let mut model = config.init(&shape, device)?;
        load_weights(&mut model, path)?;
        Ok((model, metadata))
    }
}

fn to_json<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("configs serialise")
}

fn checkpoint_error(path: &Path, message: String) -> ModelError {
    ModelError::Checkpoint { path: path.to_path_buf(), message }
}
