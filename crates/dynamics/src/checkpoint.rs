//! Checkpoints: the weights as safetensors (PyTorch `state_dict` names and layouts: `net.0.weight`
//! is `out x in`) plus a JSON config beside it (same stem) with the architecture, the
//! normalisation, the training data's hash and the versions that wrote it.
//!
//! From PyTorch: `safetensors.torch.load_file("bubble-dynamics.safetensors")` gives a state dict
//! whose `net.*` entries load into `nn.Sequential(nn.Linear(44, 200), nn.ReLU(), nn.Linear(200,
//! 200), nn.ReLU(), nn.Linear(200, 30))`; `tool_head.*` is the 10-d embedding layer and
//! `pointnet.*` the frozen trunk (`point.0/2/4` the shared per-point layers, `feature` the layer
//! after the max pool).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use crate::learned::{LearnedDynamics, LearnedKind, LearnedParts, ModelMeta};
use crate::nn::{LinearT, Mlp};
use crate::norm::Normaliser;
use crate::pointnet::{PointNet, PointNetConfig};
use crate::robot_model::GraspFrame;
use crate::{EMBEDDING_DIM, Error, Result};

/// The format tag of dynamics checkpoints.
pub const FORMAT: &str = "membrane-dynamics";
/// The format tag of PointNet checkpoints.
pub const POINTNET_FORMAT: &str = "membrane-pointnet";
/// The version of both formats this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The candle version this crate is built against.
pub const CANDLE_VERSION: &str = "0.11";

/// The architecture part of a checkpoint's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Input width.
    pub input_dim: usize,
    /// Hidden widths (empty for the linear model).
    pub hidden: Vec<usize>,
    /// Output width.
    pub output_dim: usize,
    /// Whether the layers have biases.
    pub bias: bool,
    /// Whether outputs are changes over the current state.
    pub residual: bool,
    /// Input blocks in order, `name:width`.
    pub input_layout: Vec<String>,
    /// Output blocks in order.
    pub output_layout: Vec<String>,
    /// The PointNet trunk's sizes.
    pub pointnet: PointNetConfig,
}

/// Who wrote a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WrittenBy {
    /// membrane-dynamics version.
    pub membrane_dynamics: String,
    /// candle version.
    pub candle: String,
}

/// The JSON config of a dynamics checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointConfig {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Which model.
    pub kind: LearnedKind,
    /// Sizes and layouts.
    pub architecture: Architecture,
    /// Input normalisation (`input_dim` features).
    pub input_normalisation: Normaliser,
    /// Output normalisation (`output_dim` features).
    pub output_normalisation: Normaliser,
    /// Whether the grasp-pose output is applied.
    pub use_pose_correction: bool,
    /// The rotation vector (world frame) of the reference orientation the grasp-pose inputs
    /// are expressed in ([`crate::robot_model::GraspFrame`]); zero, the world frame, when
    /// absent (checkpoints written before it existed).
    #[serde(default)]
    pub grasp_rotation_reference: [f32; 3],
    /// Provenance.
    pub meta: ModelMeta,
    /// Versions.
    pub written_by: WrittenBy,
    /// Tensor names and shapes in the safetensors file.
    pub tensors: BTreeMap<String, Vec<usize>>,
}

/// The JSON path beside a safetensors path.
pub fn config_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

fn ckpt_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn layout(kind: LearnedKind) -> (Vec<String>, Vec<String>) {
    let blocks: &[&str] = match kind.state_kind() {
        crate::StateKind::Latent => &["latent:15", "tool_pose_y_z_theta:3"],
        crate::StateKind::ToolPose => &["tool_pose_y_z_theta:3"],
    };
    let delta = if kind.residual() { "delta_" } else { "" };
    let mut input: Vec<String> = blocks.iter().map(|b| b.to_string()).collect();
    input.extend([
        "wrench:6".into(),
        "grasp_pose:6".into(),
        "tool_embedding:10".into(),
        "action:4".into(),
    ]);
    let mut output: Vec<String> = blocks.iter().map(|b| format!("{delta}{b}")).collect();
    output.push(format!("{delta}wrench:6"));
    if kind.has_pose_output() {
        output.push("grasp_pose_correction:6".into());
    }
    (input, output)
}

fn expected_tensors(kind: LearnedKind, arch: &Architecture) -> Vec<(String, Vec<usize>)> {
    let mut out = PointNet::expected_shapes(&arch.pointnet, "pointnet");
    out.push((
        "tool_head.weight".into(),
        vec![EMBEDDING_DIM, arch.pointnet.feature_dim],
    ));
    out.push(("tool_head.bias".into(), vec![EMBEDDING_DIM]));
    let mut dims = vec![arch.input_dim];
    dims.extend(&arch.hidden);
    dims.push(arch.output_dim);
    for (i, w) in dims.windows(2).enumerate() {
        out.push((format!("net.{}.weight", 2 * i), vec![w[1], w[0]]));
        if kind.has_bias() {
            out.push((format!("net.{}.bias", 2 * i), vec![w[1]]));
        }
    }
    out
}

/// Writes `named` with the checkpoint metadata through the workspace's one safetensors writer
/// (`membrane_latent::checkpoint::write_safetensors`).
fn write_safetensors(
    path: &Path,
    named: &[(String, Tensor)],
    format: &str,
) -> Result<BTreeMap<String, Vec<usize>>> {
    membrane_latent::checkpoint::write_safetensors(
        path,
        named,
        &[("format", "pt"), ("membrane_format", format)],
    )
    .map_err(|e| match e {
        membrane_latent::LatentError::Checkpoint { reason, .. } => ckpt_err(path, reason),
        e => ckpt_err(path, e.to_string()),
    })
}

/// Reads a safetensors file and checks it holds exactly `expected` (names, f32, shapes).
fn read_checked(
    path: &Path,
    expected: &[(String, Vec<usize>)],
) -> Result<BTreeMap<String, Tensor>> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.display().to_string(),
        source,
    })?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| {
        ckpt_err(
            path,
            format!("not a complete safetensors file (truncated or corrupt): {e}"),
        )
    })?;
    let mut out = BTreeMap::new();
    for (name, shape) in expected {
        let view = st.tensor(name).map_err(|_| {
            ckpt_err(
                path,
                format!("tensor {name} missing: the file holds another architecture"),
            )
        })?;
        if view.dtype() != Dtype::F32 {
            return Err(ckpt_err(
                path,
                format!("tensor {name} is {:?}, expected F32", view.dtype()),
            ));
        }
        if view.shape() != shape.as_slice() {
            return Err(ckpt_err(
                path,
                format!(
                    "tensor {name} has shape {:?}, the architecture needs {shape:?}",
                    view.shape()
                ),
            ));
        }
        let values: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(ckpt_err(
                path,
                format!("tensor {name}: non-finite value at {i}"),
            ));
        }
        let t = Tensor::from_vec(values, shape.as_slice(), &Device::Cpu)
            .map_err(|e| ckpt_err(path, format!("tensor {name}: {e}")))?;
        out.insert(name.clone(), t);
    }
    if let Some(extra) = st
        .names()
        .into_iter()
        .find(|n| !expected.iter().any(|(e, _)| e == *n))
    {
        return Err(ckpt_err(
            path,
            format!("unexpected tensor {extra}: the file holds another architecture"),
        ));
    }
    Ok(out)
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| ckpt_err(path, format!("config: {e}")))
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| ckpt_err(path, e.to_string()))?;
    std::fs::write(path, text).map_err(|source| Error::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Writes `model` to `weights` (safetensors) and its config beside it (`.json`).
pub fn save(model: &LearnedDynamics, weights: &Path) -> Result<()> {
    let p = model.parts();
    let kind = p.kind;
    let (input_layout, output_layout) = layout(kind);
    let named = model.named_tensors();
    let tensors = write_safetensors(weights, &named, FORMAT)?;
    let config = CheckpointConfig {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        kind,
        architecture: Architecture {
            input_dim: kind.input_dim(),
            hidden: p.hidden.clone(),
            output_dim: kind.output_dim(),
            bias: kind.has_bias(),
            residual: kind.residual(),
            input_layout,
            output_layout,
            pointnet: p.pointnet.config().clone(),
        },
        input_normalisation: p.input_norm.clone(),
        output_normalisation: p.output_norm.clone(),
        use_pose_correction: p.use_pose_correction,
        grasp_rotation_reference: p.grasp_frame.rotation_vector(),
        meta: model.meta.clone(),
        written_by: WrittenBy {
            membrane_dynamics: env!("CARGO_PKG_VERSION").into(),
            candle: CANDLE_VERSION.into(),
        },
        tensors,
    };
    write_json(&config_path(weights), &config)
}

/// Loads a model from `weights` and its JSON config. With `expected`, a checkpoint of another
/// model is an error; so is a config whose architecture disagrees with the model kind, or a
/// weights file whose tensors disagree with the config.
pub fn load(weights: &Path, expected: Option<LearnedKind>) -> Result<LearnedDynamics> {
    let cfg_path = config_path(weights);
    let cfg: CheckpointConfig = read_json(&cfg_path)?;
    let bad = |reason: String| Err(ckpt_err(&cfg_path, reason));
    if cfg.format != FORMAT || cfg.format_version != FORMAT_VERSION {
        return bad(format!(
            "format {:?} version {}, expected {FORMAT:?} version {FORMAT_VERSION}",
            cfg.format, cfg.format_version
        ));
    }
    let kind = cfg.kind;
    if let Some(e) = expected
        && e != kind
    {
        return bad(format!(
            "holds a {} model, expected {}",
            kind.name(),
            e.name()
        ));
    }
    let a = &cfg.architecture;
    if a.input_dim != kind.input_dim()
        || a.output_dim != kind.output_dim()
        || a.bias != kind.has_bias()
        || a.residual != kind.residual()
        || (!kind.has_bias() && !a.hidden.is_empty())
    {
        return bad(format!(
            "architecture {}x{:?}x{} (bias {}) is not that of a {} model ({}x..x{}, bias {})",
            a.input_dim,
            a.hidden,
            a.output_dim,
            a.bias,
            kind.name(),
            kind.input_dim(),
            kind.output_dim(),
            kind.has_bias()
        ));
    }
    if cfg.input_normalisation.dim() != a.input_dim
        || cfg.output_normalisation.dim() != a.output_dim
        || !cfg.input_normalisation.is_valid()
        || !cfg.output_normalisation.is_valid()
    {
        return bad("normalisation: wrong width or non-finite / non-positive values".into());
    }
    if !cfg.grasp_rotation_reference.iter().all(|v| v.is_finite()) {
        return bad(format!(
            "grasp_rotation_reference {:?} is not finite",
            cfg.grasp_rotation_reference
        ));
    }
    let mut tensors = read_checked(weights, &expected_tensors(kind, a))?;
    let mut take = |name: &str| -> Result<Tensor> {
        tensors
            .remove(name)
            .ok_or_else(|| ckpt_err(weights, format!("tensor {name} missing")))
    };
    let pointnet = PointNet::from_named(&a.pointnet, "pointnet", &mut take)?;
    let head = LinearT {
        w: take("tool_head.weight")?,
        b: Some(take("tool_head.bias")?),
    };
    let n_layers = a.hidden.len() + 1;
    let mut layers = Vec::with_capacity(n_layers);
    for i in 0..n_layers {
        layers.push(LinearT {
            w: take(&format!("net.{}.weight", 2 * i))?,
            b: if kind.has_bias() {
                Some(take(&format!("net.{}.bias", 2 * i))?)
            } else {
                None
            },
        });
    }
    let parts = LearnedParts {
        kind,
        hidden: a.hidden.clone(),
        pointnet,
        head,
        mlp: Mlp { layers },
        input_norm: cfg.input_normalisation,
        output_norm: cfg.output_normalisation,
        use_pose_correction: cfg.use_pose_correction && kind.has_pose_output(),
        grasp_frame: GraspFrame::from_rotation_vector(cfg.grasp_rotation_reference),
    };
    LearnedDynamics::from_parts(parts, cfg.meta)
}

/// The JSON config of a PointNet checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointNetCheckpoint {
    /// Always [`POINTNET_FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Sizes.
    pub config: PointNetConfig,
    /// Pre-training report.
    pub report: crate::pointnet::PretrainReport,
    /// Versions.
    pub written_by: WrittenBy,
}

/// Writes a pre-trained PointNet trunk (`trunk.*` tensors) and its config.
pub fn save_pointnet(
    net: &PointNet,
    report: &crate::pointnet::PretrainReport,
    weights: &Path,
) -> Result<()> {
    let mut named = Vec::new();
    net.named("trunk", &mut named);
    write_safetensors(weights, &named, POINTNET_FORMAT)?;
    write_json(
        &config_path(weights),
        &PointNetCheckpoint {
            format: POINTNET_FORMAT.into(),
            format_version: FORMAT_VERSION,
            config: net.config().clone(),
            report: report.clone(),
            written_by: WrittenBy {
                membrane_dynamics: env!("CARGO_PKG_VERSION").into(),
                candle: CANDLE_VERSION.into(),
            },
        },
    )
}

/// Loads a PointNet trunk written by [`save_pointnet`].
pub fn load_pointnet(weights: &Path) -> Result<(PointNet, crate::pointnet::PretrainReport)> {
    let cfg_path = config_path(weights);
    let cfg: PointNetCheckpoint = read_json(&cfg_path)?;
    if cfg.format != POINTNET_FORMAT || cfg.format_version != FORMAT_VERSION {
        return Err(ckpt_err(
            &cfg_path,
            format!("format {:?}, expected {POINTNET_FORMAT:?}", cfg.format),
        ));
    }
    let mut tensors = read_checked(weights, &PointNet::expected_shapes(&cfg.config, "trunk"))?;
    let mut take = |name: &str| -> Result<Tensor> {
        tensors
            .remove(name)
            .ok_or_else(|| ckpt_err(weights, format!("tensor {name} missing")))
    };
    Ok((
        PointNet::from_named(&cfg.config, "trunk", &mut take)?,
        cfg.report,
    ))
}
