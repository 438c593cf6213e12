//! The tactile latent as the dynamics sees it: an encoder from pooled maps to the 15-d latent
//! and a differentiable decoder back. [`AutoencoderCodec`] wraps the trained autoencoder of
//! `membrane-latent`; [`LinearCodec`] is an orthonormal linear codec for synthetic data and tests.

use candle_core::{DType, Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{LATENT_DIM, MAP_LEN};

/// Encoder and decoder of the shared tactile latent, in evaluation mode (frozen: nothing a
/// call does may change the codec, batch-norm statistics included).
pub trait LatentCodec {
    /// Maps `[B, 1000]` (metres, layout `[side][row][col]`) to latents `[B, 15]`.
    fn encode(&self, maps: &Tensor) -> candle_core::Result<Tensor>;

    /// Latents `[B, 15]` to maps `[B, 1000]` (metres); differentiable in the latent.
    fn decode(&self, latent: &Tensor) -> candle_core::Result<Tensor>;

    /// A short description recorded in checkpoints (architecture and checkpoint hash).
    fn describe(&self) -> String;
}

/// `maps = mean + z B` with orthonormal rows `B` (`15 x 1000`), `z = (maps - mean) B^T`.
#[derive(Debug, Clone)]
pub struct LinearCodec {
    mean: Vec<f32>,
    basis: Vec<f32>,
    mean_t: Tensor,
    basis_t: Tensor,
}

impl LinearCodec {
    /// A codec with a seeded random orthonormal basis, scaled to `scale_m` metres per latent
    /// unit, around a constant mean map of `mean_m` metres.
    pub fn random(seed: u64, scale_m: f32, mean_m: f32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut basis: Vec<f32> = (0..LATENT_DIM * MAP_LEN)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        // Gram-Schmidt on the rows.
        for i in 0..LATENT_DIM {
            for j in 0..i {
                let dot: f32 = (0..MAP_LEN)
                    .map(|c| basis[i * MAP_LEN + c] * basis[j * MAP_LEN + c])
                    .sum();
                for c in 0..MAP_LEN {
                    basis[i * MAP_LEN + c] -= dot * basis[j * MAP_LEN + c];
                }
            }
            let norm: f32 = (0..MAP_LEN)
                .map(|c| basis[i * MAP_LEN + c].powi(2))
                .sum::<f32>()
                .sqrt();
            for c in 0..MAP_LEN {
                basis[i * MAP_LEN + c] /= norm;
            }
        }
        Self::new(vec![mean_m; MAP_LEN], basis, scale_m)
    }

    /// A codec from its mean map (1000) and orthonormal rows (`15 x 1000`), decoded maps
    /// scaled by `scale_m`.
    fn new(mean: Vec<f32>, mut basis: Vec<f32>, scale_m: f32) -> Self {
        for b in &mut basis {
            *b *= scale_m;
        }
        let mean_t = Tensor::from_slice(&mean, (1, MAP_LEN), &Device::Cpu).expect("shape");
        let basis_t =
            Tensor::from_slice(&basis, (LATENT_DIM, MAP_LEN), &Device::Cpu).expect("shape");
        Self {
            mean,
            basis,
            mean_t,
            basis_t,
        }
    }

    /// Decodes one latent into `maps` (length 1000).
    pub fn decode_into(&self, z: &[f32], maps: &mut [f32]) {
        maps.copy_from_slice(&self.mean);
        for (i, &zi) in z.iter().enumerate().take(LATENT_DIM) {
            for (m, &b) in maps
                .iter_mut()
                .zip(&self.basis[i * MAP_LEN..(i + 1) * MAP_LEN])
            {
                *m += zi * b;
            }
        }
    }
}

impl LatentCodec for LinearCodec {
    fn encode(&self, maps: &Tensor) -> candle_core::Result<Tensor> {
        let dev = maps.device();
        let centred = maps.broadcast_sub(&self.mean_t.to_device(dev)?)?;
        // Rows of B are orthogonal with norm scale: z = (maps - mean) B^T / scale^2.
        let scale2 = self.basis[..MAP_LEN].iter().map(|b| b * b).sum::<f32>();
        let b = self.basis_t.to_device(dev)?.to_dtype(DType::F32)?;
        centred.matmul(&b.t()?)? / f64::from(scale2)
    }

    fn decode(&self, latent: &Tensor) -> candle_core::Result<Tensor> {
        let dev = latent.device();
        latent
            .matmul(&self.basis_t.to_device(dev)?)?
            .broadcast_add(&self.mean_t.to_device(dev)?)
    }

    fn describe(&self) -> String {
        "linear-codec".to_string()
    }
}

/// The trained tactile autoencoder of `membrane-latent` as the dynamics' codec, always in
/// evaluation mode (batch-norm running statistics never move; its weights are not in any
/// dynamics optimiser, so they stay frozen while the dynamics trains through the decoder).
#[derive(Debug)]
pub struct AutoencoderCodec {
    model: membrane_latent::Autoencoder,
    norm: membrane_latent::Normalisation,
    description: String,
}

impl AutoencoderCodec {
    /// Wraps `model` with the map normalisation it was trained with; `description` (e.g. the
    /// checkpoint's architecture and data hash) goes into the dynamics checkpoints.
    pub fn new(
        model: membrane_latent::Autoencoder,
        norm: membrane_latent::Normalisation,
        description: impl Into<String>,
    ) -> Self {
        Self {
            model,
            norm,
            description: description.into(),
        }
    }

    /// The wrapped autoencoder.
    pub fn model(&self) -> &membrane_latent::Autoencoder {
        &self.model
    }

    /// The map normalisation.
    pub fn normalisation(&self) -> membrane_latent::Normalisation {
        self.norm
    }
}

fn latent_err(e: membrane_latent::LatentError) -> candle_core::Error {
    match e {
        membrane_latent::LatentError::Candle(c) => c,
        other => candle_core::Error::Msg(other.to_string()),
    }
}

impl LatentCodec for AutoencoderCodec {
    fn encode(&self, maps: &Tensor) -> candle_core::Result<Tensor> {
        self.model
            .encode_metres(maps, &self.norm)
            .map_err(latent_err)
    }

    fn decode(&self, latent: &Tensor) -> candle_core::Result<Tensor> {
        self.model
            .decode_metres(latent, &self.norm)
            .map_err(latent_err)
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}
