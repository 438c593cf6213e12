//! The sampling noise (a full-covariance Gaussian) and box bounds.

use crate::error::{MppiError, Result};

/// Relative tolerance of the symmetry check of a covariance matrix.
const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// A `dim x dim` covariance matrix (symmetric positive definite), with its Cholesky factor
/// and inverse computed once at construction.
///
/// This is pytorch_mppi's `noise_sigma`: despite the name it is a covariance, so
/// `Covariance::diagonal(&[10.0])` samples with a standard deviation of `sqrt(10)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Covariance {
    dim: usize,
    matrix: Vec<f64>,
    cholesky_lower: Vec<f64>,
    inverse: Vec<f64>,
}

impl Covariance {
    /// A full covariance from its row-major `dim x dim` values.
    ///
    /// Fails if the shape is wrong, the matrix is not symmetric (to a relative 1e-9) or not
    /// positive definite.
    pub fn full(dim: usize, matrix: &[f64]) -> Result<Self> {
        if dim == 0 {
            return Err(MppiError::InvalidParameter {
                name: "noise_sigma dim",
                requirement: "at least 1",
                value: 0.0,
            });
        }
        if matrix.len() != dim * dim {
            return Err(MppiError::Shape {
                what: "noise_sigma",
                expected: dim * dim,
                got: matrix.len(),
            });
        }
        for row in 0..dim {
            for col in (row + 1)..dim {
                let (a, b) = (matrix[row * dim + col], matrix[col * dim + row]);
                let scale = a.abs().max(b.abs()).max(f64::MIN_POSITIVE);
                let symmetric = (a - b).abs() <= SYMMETRY_TOLERANCE * scale;
                // A NaN fails this test too.
                if !symmetric {
                    return Err(MppiError::NotSymmetric {
                        row,
                        col,
                        value: a,
                        mirror: b,
                    });
                }
            }
        }
        let cholesky_lower = cholesky(dim, matrix)?;
        let inverse = inverse_from_cholesky(dim, &cholesky_lower);
        Ok(Self {
            dim,
            matrix: matrix.to_vec(),
            cholesky_lower,
            inverse,
        })
    }

    /// A diagonal covariance with the given variances.
    pub fn diagonal(variances: &[f64]) -> Result<Self> {
        let dim = variances.len();
        let mut matrix = vec![0.0; dim * dim];
        for (i, v) in variances.iter().enumerate() {
            matrix[i * dim + i] = *v;
        }
        Self::full(dim, &matrix)
    }

    /// `variance` times the `dim x dim` identity.
    pub fn isotropic(dim: usize, variance: f64) -> Result<Self> {
        Self::diagonal(&vec![variance; dim])
    }

    /// The dimension (the action dimension `nu`).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The row-major matrix.
    pub fn matrix(&self) -> &[f64] {
        &self.matrix
    }

    /// The row-major lower Cholesky factor `L`, with `L L^T = Sigma`.
    pub fn cholesky_lower(&self) -> &[f64] {
        &self.cholesky_lower
    }

    /// The row-major inverse `Sigma^-1`.
    pub fn inverse(&self) -> &[f64] {
        &self.inverse
    }

    /// Whether every off-diagonal entry is zero.
    pub fn is_diagonal(&self) -> bool {
        let n = self.dim;
        (0..n).all(|i| (0..n).all(|j| i == j || self.matrix[i * n + j] == 0.0))
    }

    /// Replaces `z` by `mu + L z` (both of length `dim`).
    #[inline]
    pub(crate) fn transform_in_place(&self, mu: &[f64], z: &mut [f64]) {
        let n = self.dim;
        // Row i of L z reads z[..=i] only: going down from the last row keeps them unread.
        for i in (0..n).rev() {
            let row = &self.cholesky_lower[i * n..i * n + i + 1];
            let acc: f64 = row.iter().zip(&z[..=i]).map(|(l, zj)| l * zj).sum();
            z[i] = mu[i] + acc;
        }
    }

    /// Writes `mu + L z` into `out` (all of length `dim`).
    #[inline]
    pub(crate) fn transform(&self, mu: &[f64], z: &[f64], out: &mut [f64]) {
        let n = self.dim;
        for i in 0..n {
            let row = &self.cholesky_lower[i * n..i * n + i + 1];
            let mut acc = mu[i];
            for (l, zj) in row.iter().zip(z) {
                acc += l * zj;
            }
            out[i] = acc;
        }
    }
}

/// Cholesky-Banachiewicz: row-major lower factor of a symmetric positive definite matrix.
fn cholesky(n: usize, a: &[f64]) -> Result<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut sum = a[i * n + j];
            for k in 0..j {
                sum -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if !(sum > 0.0 && sum.is_finite()) {
                    return Err(MppiError::NotPositiveDefinite {
                        index: i,
                        pivot: sum,
                    });
                }
                l[i * n + i] = sum.sqrt();
            } else {
                l[i * n + j] = sum / l[j * n + j];
            }
        }
    }
    Ok(l)
}

/// `(L L^T)^-1` by solving `L L^T X = I` column by column.
fn inverse_from_cholesky(n: usize, l: &[f64]) -> Vec<f64> {
    let mut inv = vec![0.0; n * n];
    let mut y = vec![0.0; n];
    for col in 0..n {
        // Forward: L y = e_col.
        for i in 0..n {
            let mut s = if i == col { 1.0 } else { 0.0 };
            for k in 0..i {
                s -= l[i * n + k] * y[k];
            }
            y[i] = s / l[i * n + i];
        }
        // Backward: L^T x = y.
        for i in (0..n).rev() {
            let mut s = y[i];
            for k in (i + 1)..n {
                s -= l[k * n + i] * inv[k * n + col];
            }
            inv[i * n + col] = s / l[i * n + i];
        }
    }
    // Symmetrise away the rounding so that u^T Sigma^-1 e == e^T Sigma^-1 u exactly.
    for i in 0..n {
        for j in (i + 1)..n {
            let m = 0.5 * (inv[i * n + j] + inv[j * n + i]);
            inv[i * n + j] = m;
            inv[j * n + i] = m;
        }
    }
    inv
}

/// Per-dimension box bounds `min[i] <= u[i] <= max[i]` (pytorch_mppi's `u_min`/`u_max`).
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    min: Vec<f64>,
    max: Vec<f64>,
}

impl Bounds {
    /// Bounds from the lower and upper values of each dimension.
    ///
    /// Infinite values are allowed (an unbounded side); NaN and `min > max` are not.
    pub fn new(min: Vec<f64>, max: Vec<f64>) -> Result<Self> {
        if min.len() != max.len() {
            return Err(MppiError::Shape {
                what: "bounds max",
                expected: min.len(),
                got: max.len(),
            });
        }
        if min.is_empty() {
            return Err(MppiError::Shape {
                what: "bounds min",
                expected: 1,
                got: 0,
            });
        }
        for (dim, (lo, hi)) in min.iter().zip(&max).enumerate() {
            let ordered = lo <= hi;
            // A NaN fails this test too.
            if !ordered {
                return Err(MppiError::InvalidBounds {
                    dim,
                    min: *lo,
                    max: *hi,
                });
            }
        }
        Ok(Self { min, max })
    }

    /// `-max <= u <= max` (pytorch_mppi's default when only `u_max` is given).
    pub fn symmetric(max: &[f64]) -> Result<Self> {
        Self::new(max.iter().map(|m| -m).collect(), max.to_vec())
    }

    /// The lower bounds.
    pub fn min(&self) -> &[f64] {
        &self.min
    }

    /// The upper bounds.
    pub fn max(&self) -> &[f64] {
        &self.max
    }

    /// The number of dimensions.
    pub fn dim(&self) -> usize {
        self.min.len()
    }

    /// Whether `u` lies within the bounds.
    pub fn contains(&self, u: &[f64]) -> bool {
        u.len() == self.dim()
            && u.iter()
                .zip(self.min.iter().zip(&self.max))
                .all(|(x, (lo, hi))| lo <= x && x <= hi)
    }

    /// Clamps `u` into the bounds, in place.
    #[inline]
    pub fn clamp(&self, u: &mut [f64]) {
        for (x, (lo, hi)) in u.iter_mut().zip(self.min.iter().zip(&self.max)) {
            *x = x.clamp(*lo, *hi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_and_inverse_of_a_full_covariance() {
        let sigma = [4.0, 2.0, 0.4, 2.0, 2.0, 0.5, 0.4, 0.5, 3.0];
        let c = Covariance::full(3, &sigma).unwrap();
        let l = c.cholesky_lower();
        for i in 0..3 {
            for j in 0..3 {
                let llt: f64 = (0..3).map(|k| l[i * 3 + k] * l[j * 3 + k]).sum();
                assert!((llt - sigma[i * 3 + j]).abs() < 1e-12);
                let eye: f64 = (0..3)
                    .map(|k| sigma[i * 3 + k] * c.inverse()[k * 3 + j])
                    .sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((eye - want).abs() < 1e-12, "({i},{j}) {eye}");
            }
        }
    }

    #[test]
    fn rejects_bad_covariances_and_bounds() {
        assert!(matches!(
            Covariance::full(2, &[1.0, 0.5, 0.4, 1.0]),
            Err(MppiError::NotSymmetric { row: 0, col: 1, .. })
        ));
        assert!(matches!(
            Covariance::full(2, &[1.0, 2.0, 2.0, 1.0]),
            Err(MppiError::NotPositiveDefinite { index: 1, .. })
        ));
        assert!(matches!(
            Covariance::diagonal(&[1.0, f64::NAN]),
            Err(MppiError::NotPositiveDefinite { index: 1, .. })
        ));
        assert!(matches!(
            Covariance::full(2, &[1.0]),
            Err(MppiError::Shape { expected: 4, .. })
        ));
        assert!(matches!(
            Bounds::new(vec![1.0], vec![0.0]),
            Err(MppiError::InvalidBounds { dim: 0, .. })
        ));
        assert!(Bounds::new(vec![f64::NAN], vec![0.0]).is_err());
        let b = Bounds::symmetric(&[2.0, f64::INFINITY]).unwrap();
        let mut u = [3.0, -1e300];
        b.clamp(&mut u);
        assert_eq!(u, [2.0, -1e300]);
        assert!(b.contains(&u));
    }
}
