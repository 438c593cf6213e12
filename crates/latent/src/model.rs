//! The candle autoencoder.

use std::collections::BTreeMap;

use candle_core::{DType, Device, Module, ModuleT, Tensor, Var};
use candle_nn::{BatchNorm, BatchNormConfig, Linear, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::kernels::ConvGeometry;
use crate::{LATENT_DIM, LatentError, MAP_COLS, MAP_ROWS, MAP_SIDES, ops};

/// Channel widths and strides of the autoencoder (kernels are `kernel x kernel`, padding
/// `kernel / 2`, so a stride-1 layer keeps the map size and a stride-2 layer halves it,
/// rounding up: 20 x 25 -> 10 x 13 -> 5 x 7).
///
/// Encoder: `conv(2 -> e0, s0) BN ReLU, conv(e0 -> e1, s1) BN ReLU, conv(e1 -> e2, s2) BN ReLU,
/// linear -> latent`. Decoder: `linear(latent -> d0 x h x w) BN ReLU, tconv(d0 -> d1, t0) BN
/// ReLU, tconv(d1 -> 2, t1) + bias`, where `h x w` is the map size after the strides `t1` then
/// `t0` (so the decoder retraces them back to 20 x 25 exactly). The decoder's last layer has no
/// batch norm and no ReLU: its output is the map itself in normalised units, which is negative
/// wherever a pixel lies below the training mean, and a batch norm there would impose batch
/// statistics on the reconstruction.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Output channels of the three encoder convolutions.
    pub encoder_channels: [usize; 3],
    /// Strides of the three encoder convolutions.
    pub encoder_strides: [usize; 3],
    /// Channels after the decoder's linear layer, and after its first transposed convolution.
    pub decoder_channels: [usize; 2],
    /// Strides of the two transposed convolutions.
    pub decoder_strides: [usize; 2],
    /// Kernel size (the paper: 5).
    pub kernel: usize,
    /// Latent size (the paper: 15).
    pub latent_dim: usize,
}

impl Architecture {
    /// The model the framework measurements used: encoder 16/32/64 with strides 1/1/2, decoder
    /// 64/32 with strides 1/2 (about 7 MMAC per decode).
    pub fn paper() -> Self {
        Self {
            encoder_channels: [16, 32, 64],
            encoder_strides: [1, 1, 2],
            decoder_channels: [64, 32],
            decoder_strides: [1, 2],
            kernel: 5,
            latent_dim: LATENT_DIM,
        }
    }

    /// A compact model with the decoder at `width`/`width` and both its transposed convolutions
    /// at stride 2 (5 x 7 -> 10 x 13 -> 20 x 25); encoder 16/32/32 with strides 1/2/2.
    pub fn compact(width: usize) -> Self {
        Self {
            encoder_channels: [16, 32, 32],
            encoder_strides: [1, 2, 2],
            decoder_channels: [width, width],
            decoder_strides: [2, 2],
            kernel: 5,
            latent_dim: LATENT_DIM,
        }
    }

    /// The shipped model: the compact one that fits the controller's decode budget with the
    /// least validation error (see docs/learning.md).
    pub fn shipped() -> Self {
        Self::compact(12)
    }

    /// The encoder's three convolution geometries (big = input, small = output).
    pub fn encoder_geometries(&self) -> Result<[ConvGeometry; 3], LatentError> {
        self.check()?;
        let pad = self.kernel / 2;
        let g0 = ConvGeometry::conv(
            MAP_ROWS,
            MAP_COLS,
            self.kernel,
            self.encoder_strides[0],
            pad,
        )?;
        let g1 = ConvGeometry::conv(
            g0.small_h,
            g0.small_w,
            self.kernel,
            self.encoder_strides[1],
            pad,
        )?;
        let g2 = ConvGeometry::conv(
            g1.small_h,
            g1.small_w,
            self.kernel,
            self.encoder_strides[2],
            pad,
        )?;
        Ok([g0, g1, g2])
    }

    /// The decoder's two transposed-convolution geometries, in the order they run (big =
    /// output, small = input).
    pub fn decoder_geometries(&self) -> Result<[ConvGeometry; 2], LatentError> {
        self.check()?;
        let pad = self.kernel / 2;
        let last = ConvGeometry::conv(
            MAP_ROWS,
            MAP_COLS,
            self.kernel,
            self.decoder_strides[1],
            pad,
        )?;
        let first = ConvGeometry::conv(
            last.small_h,
            last.small_w,
            self.kernel,
            self.decoder_strides[0],
            pad,
        )?;
        Ok([first, last])
    }

    /// Features the encoder's linear layer reads (`e2 x h x w`).
    pub fn encoder_flat(&self) -> Result<usize, LatentError> {
        let g = self.encoder_geometries()?[2];
        Ok(self.encoder_channels[2] * g.small_len())
    }

    /// Features the decoder's linear layer writes (`d0 x h x w`).
    pub fn decoder_flat(&self) -> Result<usize, LatentError> {
        let g = self.decoder_geometries()?[0];
        Ok(self.decoder_channels[0] * g.small_len())
    }

    /// Multiply-accumulates of one decode (linear + both transposed convolutions).
    pub fn decode_macs(&self) -> Result<usize, LatentError> {
        let [g0, g1] = self.decoder_geometries()?;
        let [d0, d1] = self.decoder_channels;
        Ok(self.latent_dim * self.decoder_flat()? + g0.macs(d0, d1) + g1.macs(d1, MAP_SIDES))
    }

    /// Multiply-accumulates of one encode.
    pub fn encode_macs(&self) -> Result<usize, LatentError> {
        let g = self.encoder_geometries()?;
        let [e0, e1, e2] = self.encoder_channels;
        Ok(g[0].macs(e0, MAP_SIDES)
            + g[1].macs(e1, e0)
            + g[2].macs(e2, e1)
            + self.latent_dim * self.encoder_flat()?)
    }

    fn check(&self) -> Result<(), LatentError> {
        let bad = |reason: String| Err(LatentError::Architecture { reason });
        if self.kernel == 0 || self.kernel.is_multiple_of(2) {
            return bad(format!("kernel {} must be odd", self.kernel));
        }
        if self.latent_dim == 0 {
            return bad("latent_dim 0".into());
        }
        let channels = self.encoder_channels.iter().chain(&self.decoder_channels);
        if channels.copied().any(|c| c == 0 || c > 4096) {
            return bad(format!("channel widths must be in 1..=4096: {self:?}"));
        }
        let strides = self.encoder_strides.iter().chain(&self.decoder_strides);
        if strides.copied().any(|s| !(1..=2).contains(&s)) {
            return bad(format!("strides must be 1 or 2: {self:?}"));
        }
        Ok(())
    }

    /// Every parameter and buffer: (PyTorch key, shape, fan-in for the initialisation; 0 for
    /// batch-norm entries, which start at their identity).
    pub fn parameter_shapes(&self) -> Result<Vec<(String, Vec<usize>, usize)>, LatentError> {
        let k = self.kernel;
        let [e0, e1, e2] = self.encoder_channels;
        let [d0, d1] = self.decoder_channels;
        let mut out = Vec::new();
        let bn = |out: &mut Vec<(String, Vec<usize>, usize)>, p: &str, c: usize| {
            for name in ["weight", "bias", "running_mean", "running_var"] {
                out.push((format!("{p}.{name}"), vec![c], 0));
            }
        };
        let mut cin = MAP_SIDES;
        for (i, c) in [e0, e1, e2].into_iter().enumerate() {
            out.push((
                format!("encoder.conv{}.weight", i + 1),
                vec![c, cin, k, k],
                cin * k * k,
            ));
            bn(&mut out, &format!("encoder.bn{}", i + 1), c);
            cin = c;
        }
        let ef = self.encoder_flat()?;
        out.push((
            "encoder.linear.weight".into(),
            vec![self.latent_dim, ef],
            ef,
        ));
        out.push(("encoder.linear.bias".into(), vec![self.latent_dim], ef));
        let df = self.decoder_flat()?;
        out.push((
            "decoder.linear.weight".into(),
            vec![df, self.latent_dim],
            self.latent_dim,
        ));
        out.push(("decoder.linear.bias".into(), vec![df], self.latent_dim));
        bn(&mut out, "decoder.bn0", d0);
        // PyTorch's ConvTranspose2d weight is [in, out, kh, kw]; its default init takes the fan-in
        // from dimension 1.
        out.push((
            "decoder.tconv1.weight".into(),
            vec![d0, d1, k, k],
            d1 * k * k,
        ));
        bn(&mut out, "decoder.bn1", d1);
        out.push((
            "decoder.tconv2.weight".into(),
            vec![d1, MAP_SIDES, k, k],
            MAP_SIDES * k * k,
        ));
        out.push((
            "decoder.tconv2.bias".into(),
            vec![MAP_SIDES],
            MAP_SIDES * k * k,
        ));
        Ok(out)
    }
}

fn bn_config() -> BatchNormConfig {
    BatchNormConfig {
        eps: 1e-5,
        remove_mean: true,
        affine: true,
        momentum: 0.1,
    }
}

/// The encoder: maps `[n, 2, 20, 25]` (normalised) to latents `[n, latent_dim]`.
#[derive(Clone, Debug)]
pub struct Encoder {
    convs: Vec<(Tensor, ConvGeometry, BatchNorm)>,
    linear: Linear,
}

impl Encoder {
    /// Builds the encoder from `vb` (scoped at `encoder`).
    pub fn new(arch: &Architecture, vb: VarBuilder) -> Result<Self, LatentError> {
        let geometries = arch.encoder_geometries()?;
        let k = arch.kernel;
        let mut convs = Vec::new();
        let mut cin = MAP_SIDES;
        for (i, (c, g)) in arch.encoder_channels.iter().zip(geometries).enumerate() {
            let w = vb
                .pp(format!("conv{}", i + 1))
                .get((*c, cin, k, k), "weight")?;
            let bn = candle_nn::batch_norm(*c, bn_config(), vb.pp(format!("bn{}", i + 1)))?;
            convs.push((w, g, bn));
            cin = *c;
        }
        let linear = candle_nn::linear(arch.encoder_flat()?, arch.latent_dim, vb.pp("linear"))?;
        Ok(Self { convs, linear })
    }
}

impl ModuleT for Encoder {
    fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let mut x = x.clone();
        for (w, g, bn) in &self.convs {
            x = ops::conv_bn_relu(&x, w, g, false, bn, train, true)?;
        }
        self.linear.forward(&x.flatten_from(1)?)
    }
}

/// The decoder: maps latents `[n, latent_dim]` to maps `[n, 2, 20, 25]` (normalised).
#[derive(Clone, Debug)]
pub struct Decoder {
    linear: Linear,
    bn0: BatchNorm,
    shape0: (usize, usize, usize),
    tconv1: (Tensor, ConvGeometry, BatchNorm),
    tconv2: (Tensor, ConvGeometry, Tensor),
}

impl Decoder {
    /// Builds the decoder from `vb` (scoped at `decoder`).
    pub fn new(arch: &Architecture, vb: VarBuilder) -> Result<Self, LatentError> {
        let [g0, g1] = arch.decoder_geometries()?;
        let [d0, d1] = arch.decoder_channels;
        let k = arch.kernel;
        let linear = candle_nn::linear(arch.latent_dim, arch.decoder_flat()?, vb.pp("linear"))?;
        let bn0 = candle_nn::batch_norm(d0, bn_config(), vb.pp("bn0"))?;
        let w1 = vb.pp("tconv1").get((d0, d1, k, k), "weight")?;
        let bn1 = candle_nn::batch_norm(d1, bn_config(), vb.pp("bn1"))?;
        let w2 = vb.pp("tconv2").get((d1, MAP_SIDES, k, k), "weight")?;
        let b2 = vb
            .pp("tconv2")
            .get(MAP_SIDES, "bias")?
            .reshape((1, MAP_SIDES, 1, 1))?;
        Ok(Self {
            linear,
            bn0,
            shape0: (d0, g0.small_h, g0.small_w),
            tconv1: (w1, g0, bn1),
            tconv2: (w2, g1, b2),
        })
    }
}

impl ModuleT for Decoder {
    fn forward_t(&self, z: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let n = z.dim(0)?;
        let (c, h, w) = self.shape0;
        let x = self.linear.forward(z)?.reshape((n, c, h, w))?;
        let x = ops::batch_norm_relu(&x, &self.bn0, train, true)?;
        let (w1, g1, bn1) = &self.tconv1;
        let x = ops::conv_bn_relu(&x, w1, g1, true, bn1, train, true)?;
        let (w2, g2, b2) = &self.tconv2;
        ops::conv_transpose2d(&x, w2, g2)?.broadcast_add(b2)
    }
}

/// The autoencoder with its parameters (a candle [`VarMap`] keyed by PyTorch's names).
pub struct Autoencoder {
    arch: Architecture,
    varmap: VarMap,
    encoder: Encoder,
    decoder: Decoder,
    device: Device,
}

impl std::fmt::Debug for Autoencoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Autoencoder")
            .field("arch", &self.arch)
            .field("device", &self.device)
            .finish()
    }
}

impl Autoencoder {
    /// A freshly initialised model (PyTorch's default initialisation, drawn from a ChaCha8 RNG
    /// seeded with `seed`; batch norms at identity).
    pub fn new(arch: &Architecture, seed: u64, device: &Device) -> Result<Self, LatentError> {
        let varmap = VarMap::new();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        {
            let mut data = varmap
                .data()
                .lock()
                .map_err(|_| LatentError::Architecture {
                    reason: "parameter map lock poisoned".into(),
                })?;
            for (name, shape, fan_in) in arch.parameter_shapes()? {
                let len: usize = shape.iter().product();
                let values: Vec<f32> = if fan_in == 0 {
                    let one = name.ends_with(".weight") || name.ends_with(".running_var");
                    vec![if one { 1.0 } else { 0.0 }; len]
                } else {
                    let bound = 1.0 / (fan_in as f32).sqrt();
                    (0..len).map(|_| rng.random_range(-bound..bound)).collect()
                };
                let t = Tensor::from_vec(values, shape, device)?;
                data.insert(name, Var::from_tensor(&t)?);
            }
        }
        Self::from_varmap(arch, varmap, device)
    }

    fn from_varmap(
        arch: &Architecture,
        varmap: VarMap,
        device: &Device,
    ) -> Result<Self, LatentError> {
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let encoder = Encoder::new(arch, vb.pp("encoder"))?;
        let decoder = Decoder::new(arch, vb.pp("decoder"))?;
        Ok(Self {
            arch: arch.clone(),
            varmap,
            encoder,
            decoder,
            device: device.clone(),
        })
    }

    /// The architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.arch
    }

    /// The device the parameters live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The parameters and batch-norm buffers (the optimiser finds gradients only for the
    /// former: the running statistics never enter a graph).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// The encoder.
    pub fn encoder(&self) -> &Encoder {
        &self.encoder
    }

    /// The decoder.
    pub fn decoder(&self) -> &Decoder {
        &self.decoder
    }

    /// Current values of every parameter and buffer, by PyTorch key.
    pub fn tensors(&self) -> Result<BTreeMap<String, Tensor>, LatentError> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| LatentError::Architecture {
                reason: "parameter map lock poisoned".into(),
            })?;
        Ok(data
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect())
    }

    /// Overwrites every parameter and buffer; the names and shapes must match exactly.
    pub fn set_tensors(&self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LatentError> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| LatentError::Architecture {
                reason: "parameter map lock poisoned".into(),
            })?;
        let bad = |reason: String| LatentError::Architecture { reason };
        if let Some(extra) = tensors.keys().find(|k| !data.contains_key(*k)) {
            return Err(bad(format!("unexpected tensor {extra}")));
        }
        for (name, var) in data.iter() {
            let t = tensors
                .get(name)
                .ok_or_else(|| bad(format!("missing tensor {name}")))?;
            if t.dims() != var.dims() {
                return Err(bad(format!(
                    "tensor {name} has shape {:?}, expected {:?}",
                    t.dims(),
                    var.dims()
                )));
            }
            var.set(&t.to_dtype(DType::F32)?.to_device(&self.device)?)?;
        }
        Ok(())
    }
}

impl Autoencoder {
    /// Encodes maps in metres (`[n, 1000]` or `[n, 2, 20, 25]`) into latents `[n, latent]`, in
    /// evaluation mode (running statistics untouched; differentiable in the maps).
    pub fn encode_metres(
        &self,
        maps_m: &Tensor,
        norm: &crate::Normalisation,
    ) -> Result<Tensor, LatentError> {
        let n = maps_m.dim(0)?;
        let x = maps_m.reshape((n, MAP_SIDES, MAP_ROWS, MAP_COLS))?;
        let x = ((x - f64::from(norm.mean_m))? / f64::from(norm.std_m))?;
        Ok(self.encoder.forward_t(&x, false)?)
    }

    /// Decodes latents `[n, latent]` into maps in metres `[n, 1000]`, in evaluation mode
    /// (running statistics untouched; differentiable in the latents).
    pub fn decode_metres(
        &self,
        latents: &Tensor,
        norm: &crate::Normalisation,
    ) -> Result<Tensor, LatentError> {
        let n = latents.dim(0)?;
        let y = self
            .decoder
            .forward_t(latents, false)?
            .reshape((n, crate::MAP_LEN))?;
        Ok(((y * f64::from(norm.std_m))? + f64::from(norm.mean_m))?)
    }
}

impl ModuleT for Autoencoder {
    fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let z = self.encoder.forward_t(x, train)?;
        self.decoder.forward_t(&z, train)
    }
}
