//! Small candle building blocks shared by the trainable models: linear layers with seeded
//! PyTorch-style initialisation, MLP stacks, and conversion of their weights to the
//! inference kernels and to named tensors.

use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::error::CandleContext;
use crate::kernels::Dense;

/// A linear layer `y = x W^T + b` with `W` in PyTorch layout (`out x in`).
#[derive(Debug, Clone)]
pub(crate) struct LinearT {
    pub(crate) w: Tensor,
    pub(crate) b: Option<Tensor>,
}

impl LinearT {
    pub(crate) fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let y = x.matmul(&self.w.t()?)?;
        match &self.b {
            Some(b) => y.broadcast_add(b),
            None => Ok(y),
        }
    }

    /// The layer as trainable variables (sharing storage with the returned layer).
    pub(crate) fn init(
        rng: &mut ChaCha8Rng,
        in_dim: usize,
        out_dim: usize,
        bias: bool,
        device: &Device,
    ) -> Result<(Self, Vec<Var>)> {
        // PyTorch's nn.Linear default: U(-1/sqrt(in), 1/sqrt(in)) for weight and bias.
        let bound = 1.0 / (in_dim.max(1) as f32).sqrt();
        let w: Vec<f32> = (0..in_dim * out_dim)
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        let wv = Var::from_tensor(&Tensor::from_vec(w, (out_dim, in_dim), device).ctx("init")?)
            .ctx("init")?;
        let mut vars = vec![wv.clone()];
        let b = if bias {
            let b: Vec<f32> = (0..out_dim)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let bv =
                Var::from_tensor(&Tensor::from_vec(b, out_dim, device).ctx("init")?).ctx("init")?;
            vars.push(bv.clone());
            Some(bv.as_tensor().clone())
        } else {
            None
        };
        Ok((
            Self {
                w: wv.as_tensor().clone(),
                b,
            },
            vars,
        ))
    }

    /// Trainable copies of the parameters (a fine-tune's start), and their variables.
    pub(crate) fn trainable(&self) -> Result<(Self, Vec<Var>)> {
        let wv = Var::from_tensor(&self.w.copy().ctx("fine-tune")?).ctx("fine-tune")?;
        let mut vars = vec![wv.clone()];
        let b = match &self.b {
            Some(b) => {
                let bv = Var::from_tensor(&b.copy().ctx("fine-tune")?).ctx("fine-tune")?;
                vars.push(bv.clone());
                Some(bv.as_tensor().clone())
            }
            None => None,
        };
        Ok((
            Self {
                w: wv.as_tensor().clone(),
                b,
            },
            vars,
        ))
    }

    /// Deep copies of the parameters (detached from any optimiser).
    pub(crate) fn snapshot(&self) -> Result<Self> {
        Ok(Self {
            w: self.w.copy().ctx("snapshot")?.detach(),
            b: match &self.b {
                Some(b) => Some(b.copy().ctx("snapshot")?.detach()),
                None => None,
            },
        })
    }

    /// The inference kernel for this layer.
    pub(crate) fn to_dense(&self) -> Result<Dense> {
        let (out_dim, in_dim) = self.w.dims2().ctx("weight shape")?;
        let w = flat(&self.w)?;
        let b = match &self.b {
            Some(b) => Some(flat(b)?),
            None => None,
        };
        Ok(Dense::from_torch(out_dim, in_dim, &w, b.as_deref()))
    }

    /// Named tensors `PREFIX.weight`, `PREFIX.bias`.
    pub(crate) fn named(&self, prefix: &str, out: &mut Vec<(String, Tensor)>) {
        out.push((format!("{prefix}.weight"), self.w.clone()));
        if let Some(b) = &self.b {
            out.push((format!("{prefix}.bias"), b.clone()));
        }
    }
}

/// All values of a tensor, flattened, as f32 on the CPU.
pub(crate) fn flat(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()
        .and_then(|t| t.to_device(&Device::Cpu))
        .and_then(|t| t.to_vec1::<f32>())
        .ctx("reading tensor")
}

/// An MLP: linear layers with ReLU between them.
#[derive(Debug, Clone)]
pub(crate) struct Mlp {
    pub(crate) layers: Vec<LinearT>,
}

impl Mlp {
    /// Seeded layers `dims[0] -> dims(1) -> ... -> dims[last]`.
    pub(crate) fn init(
        seed: u64,
        dims: &[usize],
        bias: bool,
        device: &Device,
    ) -> Result<(Self, Vec<Var>)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut layers = Vec::new();
        let mut vars = Vec::new();
        for w in dims.windows(2) {
            let (l, v) = LinearT::init(&mut rng, w[0], w[1], bias, device)?;
            layers.push(l);
            vars.extend(v);
        }
        Ok((Self { layers }, vars))
    }

    /// Trainable copies of every layer, and their variables.
    pub(crate) fn trainable(&self) -> Result<(Self, Vec<Var>)> {
        let mut layers = Vec::new();
        let mut vars = Vec::new();
        for l in &self.layers {
            let (l, v) = l.trainable()?;
            layers.push(l);
            vars.extend(v);
        }
        Ok((Self { layers }, vars))
    }

    pub(crate) fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if i + 1 < n {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    pub(crate) fn snapshot(&self) -> Result<Self> {
        Ok(Self {
            layers: self
                .layers
                .iter()
                .map(LinearT::snapshot)
                .collect::<Result<_>>()?,
        })
    }

    /// Names in the layout of PyTorch's `nn.Sequential(Linear, ReLU, Linear, ...)` under
    /// `prefix`: `prefix.0`, `prefix.2`, ...
    pub(crate) fn named(&self, prefix: &str, out: &mut Vec<(String, Tensor)>) {
        for (i, l) in self.layers.iter().enumerate() {
            l.named(&format!("{prefix}.{}", 2 * i), out);
        }
    }
}
