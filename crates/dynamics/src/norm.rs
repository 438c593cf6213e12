//! Per-feature normalisation with statistics from the training split, stored with the model.

use serde::{Deserialize, Serialize};

/// Below this standard deviation a feature is treated as constant (scale 1).
const MIN_STD: f32 = 1e-8;

/// `x_norm = (x - mean) / std` per feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Per-feature mean (zero for scale-only normalisers).
    pub mean: Vec<f32>,
    /// Per-feature scale (never zero).
    pub std: Vec<f32>,
}

impl Normaliser {
    /// The identity on `dim` features.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Statistics of the rows of `data` (`rows x dim`, row-major). With `centre == false` the
    /// mean is zero and the scale is the root mean square, so the map stays linear (no bias).
    pub fn fit(data: &[f32], dim: usize, centre: bool) -> Self {
        let rows = data.len().checked_div(dim).unwrap_or(0);
        let mut mean = vec![0.0f64; dim];
        if centre && rows > 0 {
            for row in data.chunks_exact(dim) {
                for (m, &x) in mean.iter_mut().zip(row) {
                    *m += f64::from(x);
                }
            }
            for m in &mut mean {
                *m /= rows as f64;
            }
        }
        let mut var = vec![0.0f64; dim];
        for row in data.chunks_exact(dim) {
            for ((v, &x), &m) in var.iter_mut().zip(row).zip(&mean) {
                let d = f64::from(x) - m;
                *v += d * d;
            }
        }
        let std = var
            .iter()
            .map(|&v| {
                let s = if rows > 0 {
                    (v / rows as f64).sqrt() as f32
                } else {
                    1.0
                };
                if s.is_finite() && s > MIN_STD { s } else { 1.0 }
            })
            .collect();
        Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        }
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Whether the statistics are finite, positive-scaled and of one length.
    pub fn is_valid(&self) -> bool {
        self.mean.len() == self.std.len()
            && self.mean.iter().all(|m| m.is_finite())
            && self.std.iter().all(|s| s.is_finite() && *s > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_centres_and_scales() {
        let data = [1.0, 10.0, 3.0, 10.0];
        let n = Normaliser::fit(&data, 2, true);
        assert_eq!(n.mean, vec![2.0, 10.0]);
        assert_eq!(n.std, vec![1.0, 1.0]);
        let s = Normaliser::fit(&data, 2, false);
        assert_eq!(s.mean, vec![0.0, 0.0]);
        assert!((s.std[0] - 5.0f32.sqrt()).abs() < 1e-6);
        assert!((s.std[1] - 10.0).abs() < 1e-6);
    }
}
