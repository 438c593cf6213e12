//! Batched inference on plain `f32` weights: batch norms folded into the layers before them,
//! the normalisation folded into the decoder's last layer, GEMMs on caller-owned buffers.

use candle_core::Tensor;

use crate::checkpoint::Normalisation;
use crate::kernels::{self, ConvGeometry};
use crate::{Architecture, Autoencoder, LatentError, MAP_LEN, MAP_SIDES};

/// Samples decoded together: the decoder's column buffers for this many samples stay in the
/// L2 cache.
const CHUNK: usize = 16;

/// One convolution-like layer with its folded bias.
#[derive(Clone, Debug)]
struct Layer {
    geometry: ConvGeometry,
    c_small: usize,
    c_big: usize,
    /// `[c_small, c_big * kh * kw]`.
    weight: Vec<f32>,
    /// Per output channel.
    bias: Vec<f32>,
}

/// The autoencoder for inference: `encode_into` K maps, `decode_into` K latents, in metres, into
/// caller-owned buffers. Immutable and `Sync`; the scratch lives in a [`Workspace`].
#[derive(Clone, Debug)]
pub struct Codec {
    arch: Architecture,
    norm: Normalisation,
    encoder: [Layer; 3],
    /// `[latent, flat]`.
    enc_linear_w: Vec<f32>,
    enc_linear_b: Vec<f32>,
    /// `[flat, latent]` with `bn0` folded.
    dec_linear_w: Vec<f32>,
    dec_linear_b: Vec<f32>,
    /// Transposed convolutions (c_small = input channels, c_big = output channels).
    tconv1: Layer,
    tconv2: Layer,
}

/// Scratch buffers of a [`Codec`]; reused across calls (they grow once, on the first call that
/// needs them, and never shrink).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    a: Vec<f32>,
    b: Vec<f32>,
    cols: Vec<f32>,
}

impl Workspace {
    /// Empty scratch; the first call sizes it.
    pub fn new() -> Self {
        Self::default()
    }

    fn ensure(&mut self, a: usize, b: usize, cols: usize) {
        for (v, n) in [(&mut self.a, a), (&mut self.b, b), (&mut self.cols, cols)] {
            if v.len() < n {
                v.resize(n, 0.0);
            }
        }
    }
}

fn tensor_vec(t: &BTreeMapRef, name: &str) -> Result<Vec<f32>, LatentError> {
    let tensor = t.get(name).ok_or_else(|| LatentError::Architecture {
        reason: format!("missing tensor {name}"),
    })?;
    Ok(tensor.flatten_all()?.to_vec1::<f32>()?)
}

type BTreeMapRef = std::collections::BTreeMap<String, Tensor>;

/// Batch-norm scale and shift (`y = s x + t`) of the batch norm at `prefix`.
fn bn_fold(t: &BTreeMapRef, prefix: &str) -> Result<(Vec<f32>, Vec<f32>), LatentError> {
    let gamma = tensor_vec(t, &format!("{prefix}.weight"))?;
    let beta = tensor_vec(t, &format!("{prefix}.bias"))?;
    let mean = tensor_vec(t, &format!("{prefix}.running_mean"))?;
    let var = tensor_vec(t, &format!("{prefix}.running_var"))?;
    let s: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(g, v)| g / (v + 1e-5).sqrt())
        .collect();
    let shift = beta
        .iter()
        .zip(&mean)
        .zip(&s)
        .map(|((b, m), s)| b - m * s)
        .collect();
    Ok((s, shift))
}

impl Codec {
    /// Extracts the weights of a model (its evaluation-mode function) with the map
    /// normalisation it was trained with.
    pub fn new(model: &Autoencoder, norm: Normalisation) -> Result<Self, LatentError> {
        let arch = model.architecture().clone();
        let t = model.tensors()?;
        let kk = arch.kernel * arch.kernel;
        let eg = arch.encoder_geometries()?;
        let mut cin = MAP_SIDES;
        let mut encoder = Vec::new();
        for (i, g) in eg.into_iter().enumerate() {
            let c = arch.encoder_channels[i];
            let mut weight = tensor_vec(&t, &format!("encoder.conv{}.weight", i + 1))?;
            let (s, shift) = bn_fold(&t, &format!("encoder.bn{}", i + 1))?;
            for (row, sc) in weight.chunks_exact_mut(cin * kk).zip(&s) {
                row.iter_mut().for_each(|w| *w *= sc);
            }
            encoder.push(Layer {
                geometry: g,
                c_small: c,
                c_big: cin,
                weight,
                bias: shift,
            });
            cin = c;
        }
        let encoder: [Layer; 3] = encoder.try_into().map_err(|_| LatentError::Architecture {
            reason: "encoder has not three layers".into(),
        })?;

        let [g1, g2] = arch.decoder_geometries()?;
        let [d0, d1] = arch.decoder_channels;
        let mut dec_linear_w = tensor_vec(&t, "decoder.linear.weight")?;
        let mut dec_linear_b = tensor_vec(&t, "decoder.linear.bias")?;
        let (s0, t0) = bn_fold(&t, "decoder.bn0")?;
        let pix0 = g1.small_len();
        for (row, (w, b)) in dec_linear_w
            .chunks_exact_mut(arch.latent_dim)
            .zip(dec_linear_b.iter_mut())
            .enumerate()
        {
            let c = row / pix0;
            w.iter_mut().for_each(|v| *v *= s0[c]);
            *b = *b * s0[c] + t0[c];
        }
        let mut w1 = tensor_vec(&t, "decoder.tconv1.weight")?;
        let (s1, t1) = bn_fold(&t, "decoder.bn1")?;
        for (i, w) in w1.iter_mut().enumerate() {
            *w *= s1[(i / kk) % d1];
        }
        let mut w2 = tensor_vec(&t, "decoder.tconv2.weight")?;
        w2.iter_mut().for_each(|w| *w *= norm.std_m);
        let b2 = tensor_vec(&t, "decoder.tconv2.bias")?
            .iter()
            .map(|b| b * norm.std_m + norm.mean_m)
            .collect();
        Ok(Self {
            norm,
            encoder,
            enc_linear_w: tensor_vec(&t, "encoder.linear.weight")?,
            enc_linear_b: tensor_vec(&t, "encoder.linear.bias")?,
            dec_linear_w,
            dec_linear_b,
            tconv1: Layer {
                geometry: g1,
                c_small: d0,
                c_big: d1,
                weight: w1,
                bias: t1,
            },
            tconv2: Layer {
                geometry: g2,
                c_small: d1,
                c_big: MAP_SIDES,
                weight: w2,
                bias: b2,
            },
            arch,
        })
    }

    /// The architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.arch
    }

    /// The map normalisation.
    pub fn normalisation(&self) -> Normalisation {
        self.norm
    }

    /// Decodes `latents` (K x latent_dim) into `out` (K x 2 x 20 x 25, metres). Allocates
    /// nothing once `ws` has been sized by a call with at least 16 samples.
    pub fn decode_into(
        &self,
        latents: &[f32],
        out: &mut [f32],
        ws: &mut Workspace,
    ) -> Result<(), LatentError> {
        let l = self.arch.latent_dim;
        if !latents.len().is_multiple_of(l) {
            return Err(LatentError::Length {
                what: "latents",
                len: latents.len(),
                expected: format!("a multiple of {l}"),
            });
        }
        let k = latents.len() / l;
        if out.len() != k * MAP_LEN {
            return Err(LatentError::Length {
                what: "decoded maps",
                len: out.len(),
                expected: format!("{}", k * MAP_LEN),
            });
        }
        let (t1, t2) = (&self.tconv1, &self.tconv2);
        let flat0 = self.dec_linear_b.len();
        let big1 = t1.c_big * t1.geometry.big_len();
        let cols = (t1.geometry.col_rows(t1.c_big) * t1.geometry.small_len())
            .max(t2.geometry.col_rows(t2.c_big) * t2.geometry.small_len());
        ws.ensure(flat0.max(MAP_LEN) * CHUNK, big1 * CHUNK, cols * CHUNK);
        for (z, o) in latents
            .chunks(l * CHUNK)
            .zip(out.chunks_mut(MAP_LEN * CHUNK))
        {
            let b = z.len() / l;
            // Linear (bn0 folded) + ReLU: h0 [flat0][b].
            let h0 = &mut ws.a[..flat0 * b];
            kernels::gemm(flat0, b, l, &self.dec_linear_w, false, z, true, h0, false);
            for (row, bias) in h0.chunks_exact_mut(b).zip(&self.dec_linear_b) {
                row.iter_mut().for_each(|v| *v = (*v + bias).max(0.0));
            }
            // Transposed conv 1 (bn1 folded) + ReLU: h1 [d1][pix1][b].
            let h1 = &mut ws.b[..big1 * b];
            Self::tconv_batched(t1, b, h0, h1, &mut ws.cols, true);
            // Transposed conv 2 with the normalisation folded: [2][pix2][b].
            let h2 = &mut ws.a[..MAP_LEN * b];
            Self::tconv_batched(t2, b, h1, h2, &mut ws.cols, false);
            for (j, sample) in o.chunks_exact_mut(MAP_LEN).enumerate() {
                for (p, v) in sample.iter_mut().enumerate() {
                    *v = h2[p * b + j];
                }
            }
        }
        Ok(())
    }

    /// `big = act(col2im(W^T small) + bias)` for `b` samples stored batch-innermost.
    fn tconv_batched(
        layer: &Layer,
        b: usize,
        small: &[f32],
        big: &mut [f32],
        cols: &mut [f32],
        relu: bool,
    ) {
        let g = &layer.geometry;
        let rows = g.col_rows(layer.c_big);
        let cols = &mut cols[..rows * g.small_len() * b];
        kernels::gemm(
            rows,
            g.small_len() * b,
            layer.c_small,
            &layer.weight,
            true,
            small,
            false,
            cols,
            false,
        );
        big.fill(0.0);
        kernels::col2im_add_batched(g, layer.c_big, b, cols, big);
        for (plane, bias) in big.chunks_exact_mut(g.big_len() * b).zip(&layer.bias) {
            if relu {
                plane.iter_mut().for_each(|v| *v = (*v + bias).max(0.0));
            } else {
                plane.iter_mut().for_each(|v| *v += bias);
            }
        }
    }

    /// Encodes `maps` (K x 2 x 20 x 25, metres) into `latents` (K x latent_dim). Allocates
    /// nothing once `ws` has been sized by an earlier call.
    pub fn encode_into(
        &self,
        maps: &[f32],
        latents: &mut [f32],
        ws: &mut Workspace,
    ) -> Result<(), LatentError> {
        let l = self.arch.latent_dim;
        if !maps.len().is_multiple_of(MAP_LEN) {
            return Err(LatentError::Length {
                what: "maps",
                len: maps.len(),
                expected: format!("a multiple of {MAP_LEN}"),
            });
        }
        let k = maps.len() / MAP_LEN;
        if latents.len() != k * l {
            return Err(LatentError::Length {
                what: "latents",
                len: latents.len(),
                expected: format!("{}", k * l),
            });
        }
        let biggest = self
            .encoder
            .iter()
            .map(|e| e.c_small * e.geometry.small_len())
            .max()
            .unwrap_or(0)
            .max(MAP_LEN);
        let cols = self
            .encoder
            .iter()
            .map(|e| e.geometry.col_rows(e.c_big) * e.geometry.small_len())
            .max()
            .unwrap_or(0);
        ws.ensure(biggest, biggest, cols);
        let inv_std = 1.0 / self.norm.std_m;
        for (x, z) in maps.chunks_exact(MAP_LEN).zip(latents.chunks_exact_mut(l)) {
            for (d, s) in ws.a[..MAP_LEN].iter_mut().zip(x) {
                *d = (s - self.norm.mean_m) * inv_std;
            }
            let mut len = MAP_LEN;
            for e in &self.encoder {
                let g = &e.geometry;
                let out_len = e.c_small * g.small_len();
                let cols = &mut ws.cols[..g.col_rows(e.c_big) * g.small_len()];
                kernels::conv_forward(
                    g,
                    e.c_big,
                    e.c_small,
                    &ws.a[..len],
                    &e.weight,
                    &mut ws.b[..out_len],
                    cols,
                );
                for (plane, bias) in ws.b[..out_len].chunks_exact_mut(g.small_len()).zip(&e.bias) {
                    plane.iter_mut().for_each(|v| *v = (*v + bias).max(0.0));
                }
                std::mem::swap(&mut ws.a, &mut ws.b);
                len = out_len;
            }
            kernels::gemm(
                l,
                1,
                len,
                &self.enc_linear_w,
                false,
                &ws.a[..len],
                false,
                z,
                false,
            );
            z.iter_mut()
                .zip(&self.enc_linear_b)
                .for_each(|(v, b)| *v += b);
        }
        Ok(())
    }
}
