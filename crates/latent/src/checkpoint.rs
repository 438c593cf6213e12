//! Checkpoints: `NAME.safetensors` (every parameter and batch-norm buffer, f32, PyTorch's key
//! names) plus `NAME.json` ([`CheckpointConfig`]: architecture, normalisation, where the weights
//! came from, the versions that wrote them).
//!
//! Keys (PyTorch `state_dict` names of the module in `crates/latent/scripts/pytorch_autoencoder.py`):
//! `encoder.conv{1,2,3}.weight` `[out, in, 5, 5]`, `encoder.bn{1,2,3}.{weight,bias,running_mean,running_var}`,
//! `encoder.linear.{weight,bias}` (`[15, flat]`, flat in `[c][row][col]` order),
//! `decoder.linear.{weight,bias}`, `decoder.bn0.*`, `decoder.tconv1.weight` `[in, out, 5, 5]`,
//! `decoder.bn1.*`, `decoder.tconv2.{weight,bias}`. PyTorch's `num_batches_tracked` buffers are
//! not stored (load with `strict=False`).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::{Architecture, Autoencoder, LatentError};

/// The affine map from metres to the network's units: `x_n = (x_m - mean_m) / std_m`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    /// Mean of every training pixel (m).
    pub mean_m: f32,
    /// Standard deviation of every training pixel (m) (positive).
    pub std_m: f32,
}

impl Normalisation {
    /// The identity (for tests).
    pub fn identity() -> Self {
        Self {
            mean_m: 0.0,
            std_m: 1.0,
        }
    }

    /// Mean and standard deviation over `maps` (floored at 1e-9 m so a flat dataset stays
    /// finite).
    pub fn from_maps(maps: &[f32]) -> Self {
        let n = maps.len().max(1) as f64;
        let mean = maps.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
        let var = maps
            .iter()
            .map(|v| (f64::from(*v) - mean).powi(2))
            .sum::<f64>()
            / n;
        Self {
            mean_m: mean as f32,
            std_m: var.sqrt().max(1e-9) as f32,
        }
    }
}

/// Where the weights came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingProvenance {
    /// `fnv1a64:` and the FNV-1a 64 hash (hex) of every map's f32 little-endian bytes, in the
    /// order given to training.
    pub data_hash: String,
    /// Maps given to training (train + validation).
    pub n_maps: usize,
    /// The seed of the split, the initialisation and the shuffles.
    pub seed: u64,
    /// The epoch whose weights were kept (the lowest validation loss), 1-based.
    pub best_epoch: usize,
    /// Validation MSE in normalised units at that epoch.
    pub val_mse: f64,
    /// Validation MSE of the maps in m^2 at that epoch.
    pub val_map_mse_m2: f64,
}

/// The JSON beside the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// Always `membrane-latent`.
    pub format: String,
    /// Format version (1).
    pub format_version: u32,
    /// The model.
    pub architecture: Architecture,
    /// Map normalisation.
    pub normalisation: Normalisation,
    /// Training provenance (absent for untrained models).
    pub training: Option<TrainingProvenance>,
    /// Versions of the writer (`membrane-latent`, `candle-core`).
    pub versions: BTreeMap<String, String>,
}

/// The format name in [`CheckpointConfig::format`].
pub const FORMAT: &str = "membrane-latent";

impl CheckpointConfig {
    /// A config for `arch` written by this version.
    pub fn new(
        arch: &Architecture,
        normalisation: Normalisation,
        training: Option<TrainingProvenance>,
    ) -> Self {
        let versions = BTreeMap::from([
            (
                "membrane-latent".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
            ("candle-core".to_string(), "0.11".to_string()),
        ]);
        Self {
            format: FORMAT.into(),
            format_version: 1,
            architecture: arch.clone(),
            normalisation,
            training,
            versions,
        }
    }
}

/// FNV-1a 64 of the maps' f32 little-endian bytes, as `fnv1a64:HEX`.
pub fn data_hash(maps: &[f32]) -> String {
    let mut h = membrane_core::hash::Fnv1a64::new();
    for v in maps {
        h.write(&v.to_le_bytes());
    }
    format!("fnv1a64:{:016x}", h.finish())
}

/// The JSON path beside a weights path (`NAME.safetensors` -> `NAME.json`).
pub fn config_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LatentError + '_ {
    move |source| LatentError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn ck_err(path: &Path, reason: impl Into<String>) -> LatentError {
    LatentError::Checkpoint {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// Writes `weights` (safetensors) and its JSON config.
pub fn save(
    model: &Autoencoder,
    config: &CheckpointConfig,
    weights: &Path,
) -> Result<(), LatentError> {
    if &config.architecture != model.architecture() {
        return Err(ck_err(
            weights,
            "config architecture differs from the model's",
        ));
    }
    let tensors: Vec<(String, Tensor)> = model.tensors()?.into_iter().collect();
    write_safetensors(weights, &tensors, &[])?;
    let json = serde_json::to_string_pretty(config)
        .map_err(|e| ck_err(weights, format!("config: {e}")))?;
    let cpath = config_path(weights);
    std::fs::write(&cpath, json + "\n").map_err(io_err(&cpath))
}

/// Writes f32 `tensors` (PyTorch `state_dict` names) as a safetensors file with `metadata` in
/// its header (none when empty), the metadata's keys sorted so that the same tensors and
/// metadata give the same bytes in every process. Returns each tensor's shape by name. The one
/// safetensors writer of the workspace: the latent and the dynamics checkpoints use it.
pub fn write_safetensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: &[(&str, &str)],
) -> Result<BTreeMap<String, Vec<usize>>, LatentError> {
    let mut data: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, t) in tensors {
        let v = t
            .flatten_all()
            .and_then(|t| t.to_device(&Device::Cpu))
            .and_then(|t| t.to_dtype(DType::F32))
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| ck_err(path, format!("tensor {name}: {e}")))?;
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        data.push((name.clone(), t.dims().to_vec(), bytes));
    }
    let views = data
        .iter()
        .map(|(n, s, b)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| ck_err(path, format!("tensor {n}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let info = (!metadata.is_empty()).then(|| {
        metadata
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect::<HashMap<String, String>>()
    });
    let sort = info.is_some();
    let mut bytes = safetensors::serialize(views, info)
        .map_err(|e| ck_err(path, format!("cannot serialise: {e}")))?;
    if sort {
        // Only the metadata map comes out in a `HashMap`'s order: the tensors are written
        // sorted already.
        sort_header(&mut bytes).map_err(|e| ck_err(path, e))?;
    }
    std::fs::write(path, bytes).map_err(io_err(path))?;
    Ok(data.into_iter().map(|(n, s, _)| (n, s)).collect())
}

/// Rewrites a serialised safetensors header with its keys in sorted order, in place.
///
/// `safetensors::serialize` writes the `__metadata__` map in a `HashMap`'s order, which
/// changes from one process to the next; sorted, the same weights give the same bytes (the
/// header's length, and so every data offset, stays the same).
fn sort_header(bytes: &mut [u8]) -> std::result::Result<(), String> {
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("no header length")?;
    let n = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|e| e.to_string())?;
    let header = bytes.get_mut(8..8 + n).ok_or("header past the end")?;
    let value: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| format!("header: {e}"))?;
    let sorted: BTreeMap<String, serde_json::Value> = value
        .into_iter()
        .map(|(k, v)| {
            let v = match v {
                serde_json::Value::Object(m) if k == "__metadata__" => serde_json::to_value(
                    m.into_iter()
                        .collect::<BTreeMap<String, serde_json::Value>>(),
                )
                .unwrap_or(serde_json::Value::Null),
                v => v,
            };
            (k, v)
        })
        .collect();
    let mut text = serde_json::to_vec(&sorted).map_err(|e| format!("header: {e}"))?;
    if text.len() > n {
        return Err(format!("sorted header is {} bytes, not {n}", text.len()));
    }
    text.resize(n, b' ');
    header.copy_from_slice(&text);
    Ok(())
}

/// Reads a checkpoint: the JSON config beside `weights`, then every tensor, checked by name,
/// dtype and shape against the config's architecture. A truncated or malformed file, a missing,
/// extra or misshapen tensor are errors naming the file and the tensor.
pub fn load(
    weights: &Path,
    device: &Device,
) -> Result<(Autoencoder, CheckpointConfig), LatentError> {
    let cpath = config_path(weights);
    let text = std::fs::read_to_string(&cpath).map_err(io_err(&cpath))?;
    let config: CheckpointConfig =
        serde_json::from_str(&text).map_err(|e| ck_err(&cpath, format!("config: {e}")))?;
    if config.format != FORMAT || config.format_version != 1 {
        return Err(ck_err(
            &cpath,
            format!(
                "format {} version {}, expected {FORMAT} 1",
                config.format, config.format_version
            ),
        ));
    }
    let norm = config.normalisation;
    if !(norm.std_m.is_finite() && norm.std_m > 0.0 && norm.mean_m.is_finite()) {
        return Err(ck_err(
            &cpath,
            format!("normalisation {norm:?} must be finite with std_m > 0"),
        ));
    }
    let arch = &config.architecture;
    let expected = arch
        .parameter_shapes()
        .map_err(|e| ck_err(&cpath, e.to_string()))?;
    let bytes = std::fs::read(weights).map_err(io_err(weights))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| ck_err(weights, format!("truncated or malformed safetensors: {e}")))?;
    let mut names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
    names.sort();
    if let Some(extra) = names
        .iter()
        .find(|n| !expected.iter().any(|(e, _, _)| e == *n))
    {
        return Err(ck_err(
            weights,
            format!("unexpected tensor {extra} for architecture {arch:?}"),
        ));
    }
    let mut tensors = BTreeMap::new();
    for (name, shape, _) in &expected {
        let view = st
            .tensor(name)
            .map_err(|_| ck_err(weights, format!("missing tensor {name}")))?;
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(ck_err(
                weights,
                format!("tensor {name} is {:?}, expected F32", view.dtype()),
            ));
        }
        if view.shape() != shape.as_slice() {
            return Err(ck_err(
                weights,
                format!(
                    "tensor {name} has shape {:?}, the architecture needs {shape:?}",
                    view.shape()
                ),
            ));
        }
        let t = Tensor::from_raw_buffer(view.data(), DType::F32, shape, device)?;
        let values = t.flatten_all()?.to_vec1::<f32>()?;
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(ck_err(
                weights,
                format!("tensor {name} has a non-finite value at {i}"),
            ));
        }
        tensors.insert(name.clone(), t);
    }
    let model = Autoencoder::new(arch, 0, device)?;
    model.set_tensors(&tensors)?;
    Ok((model, config))
}

/// [`load`], and an error unless the checkpoint has architecture `expected`.
pub fn load_expecting(
    weights: &Path,
    expected: &Architecture,
    device: &Device,
) -> Result<(Autoencoder, CheckpointConfig), LatentError> {
    let cpath = config_path(weights);
    let text = std::fs::read_to_string(&cpath).map_err(io_err(&cpath))?;
    let config: CheckpointConfig =
        serde_json::from_str(&text).map_err(|e| ck_err(&cpath, format!("config: {e}")))?;
    if &config.architecture != expected {
        return Err(ck_err(
            &cpath,
            format!(
                "architecture {:?}, expected {expected:?}",
                config.architecture
            ),
        ));
    }
    load(weights, device)
}

#[cfg(test)]
mod header_tests {
    use super::*;
    use safetensors::tensor::TensorView;
    use safetensors::{Dtype, SafeTensors};

    #[test]
    fn the_header_is_written_in_sorted_order_whatever_the_maps_order() {
        let data = [0u8; 16];
        let views = vec![
            (
                "b".to_string(),
                TensorView::new(Dtype::F32, vec![2], &data[..8]).unwrap(),
            ),
            (
                "a".to_string(),
                TensorView::new(Dtype::F32, vec![2], &data[8..]).unwrap(),
            ),
        ];
        let mut info = std::collections::HashMap::new();
        for (k, v) in [
            ("zeta", "1"),
            ("alpha", "2"),
            ("mid", "3"),
            ("format", "pt"),
        ] {
            info.insert(k.to_string(), v.to_string());
        }
        let mut bytes = safetensors::serialize(views, Some(info)).unwrap();
        let before = bytes.len();
        sort_header(&mut bytes).unwrap();
        assert_eq!(bytes.len(), before);
        let text = String::from_utf8_lossy(&bytes[8..]).into_owned();
        assert!(
            text.contains(r#"{"alpha":"2","format":"pt","mid":"3","zeta":"1"}"#),
            "{text}"
        );
        // Still a valid file with the same tensors.
        let st = SafeTensors::deserialize(&bytes).unwrap();
        assert_eq!(st.tensor("a").unwrap().shape(), &[2]);
        assert_eq!(st.tensor("b").unwrap().shape(), &[2]);
        assert!(sort_header(&mut [0u8; 4]).is_err());
    }
}
