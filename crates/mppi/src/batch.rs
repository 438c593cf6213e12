//! Shape-carrying views of flat `f64` buffers: a batch of rows, and trajectories of batches.
//!
//! Every buffer in this crate is a flat row-major `[f64]`. The views below carry its shape so
//! that models never have to guess it: a [`Batch`] is `n_rows x dim` (K states of `nx` values,
//! K actions of `nu` values, ...), a [`Trajectories`] is `horizon` batches of `n_samples x dim`
//! stored one time step after the other (time-major), so that each step is one contiguous
//! [`Batch`].

use crate::error::{MppiError, Result};

/// A read-only `n_rows x dim` row-major view of `f64` values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Batch<'a> {
    data: &'a [f64],
    n_rows: usize,
    dim: usize,
}

impl<'a> Batch<'a> {
    /// Views `data` as `n_rows` rows of `dim` values.
    ///
    /// Fails if `dim` is zero or `data.len() != n_rows * dim`.
    pub fn new(data: &'a [f64], n_rows: usize, dim: usize) -> Result<Self> {
        check_shape("batch", data.len(), n_rows, dim)?;
        Ok(Self { data, n_rows, dim })
    }

    /// Views `data` as rows of `dim` values; the number of rows is `data.len() / dim`.
    ///
    /// Fails if `dim` is zero or does not divide `data.len()`.
    pub fn from_flat(data: &'a [f64], dim: usize) -> Result<Self> {
        let n_rows = data.len().checked_div(dim).unwrap_or(0);
        Self::new(data, n_rows, dim)
    }

    pub(crate) fn from_parts(data: &'a [f64], n_rows: usize, dim: usize) -> Self {
        debug_assert!(dim > 0 && data.len() == n_rows * dim);
        Self { data, n_rows, dim }
    }

    /// The number of rows (K for a batch of samples).
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// The number of values in a row (`nx` for states, `nu` for actions).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= n_rows`, like slice indexing.
    pub fn row(&self, i: usize) -> &'a [f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The value at row `i`, column `j`.
    ///
    /// # Panics
    /// If `i >= n_rows` or `j >= dim`, like slice indexing.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        assert!(j < self.dim, "column {j} out of range for dim {}", self.dim);
        self.data[i * self.dim + j]
    }

    /// The rows, in order.
    pub fn rows(&self) -> std::slice::ChunksExact<'a, f64> {
        self.data.chunks_exact(self.dim)
    }

    /// The flat row-major values.
    pub fn as_slice(&self) -> &'a [f64] {
        self.data
    }

    /// Copies the view into an owned [`BatchBuf`].
    pub fn to_owned(&self) -> BatchBuf {
        BatchBuf {
            data: self.data.to_vec(),
            n_rows: self.n_rows,
            dim: self.dim,
        }
    }
}

/// A mutable `n_rows x dim` row-major view of `f64` values.
#[derive(Debug, PartialEq)]
pub struct BatchMut<'a> {
    data: &'a mut [f64],
    n_rows: usize,
    dim: usize,
}

impl<'a> BatchMut<'a> {
    /// Views `data` as `n_rows` rows of `dim` values.
    ///
    /// Fails if `dim` is zero or `data.len() != n_rows * dim`.
    pub fn new(data: &'a mut [f64], n_rows: usize, dim: usize) -> Result<Self> {
        check_shape("batch", data.len(), n_rows, dim)?;
        Ok(Self { data, n_rows, dim })
    }

    pub(crate) fn from_parts(data: &'a mut [f64], n_rows: usize, dim: usize) -> Self {
        debug_assert!(dim > 0 && data.len() == n_rows * dim);
        Self { data, n_rows, dim }
    }

    /// The number of rows.
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// The number of values in a row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row `i`, mutable.
    ///
    /// # Panics
    /// If `i >= n_rows`, like slice indexing.
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The rows, mutable, in order.
    pub fn rows_mut(&mut self) -> std::slice::ChunksExactMut<'_, f64> {
        self.data.chunks_exact_mut(self.dim)
    }

    /// The flat row-major values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        self.data
    }

    /// A read-only view of the same values.
    pub fn as_batch(&self) -> Batch<'_> {
        Batch::from_parts(self.data, self.n_rows, self.dim)
    }
}

/// An owned `n_rows x dim` row-major buffer (e.g. an initial nominal action sequence, T x nu).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchBuf {
    data: Vec<f64>,
    n_rows: usize,
    dim: usize,
}

impl BatchBuf {
    /// Takes `data` as `n_rows` rows of `dim` values.
    ///
    /// Fails if `dim` is zero or `data.len() != n_rows * dim`.
    pub fn new(data: Vec<f64>, n_rows: usize, dim: usize) -> Result<Self> {
        check_shape("batch", data.len(), n_rows, dim)?;
        Ok(Self { data, n_rows, dim })
    }

    /// `n_rows` copies of `row`.
    ///
    /// Fails if `row` is empty.
    pub fn repeat_row(row: &[f64], n_rows: usize) -> Result<Self> {
        let data = row.repeat(n_rows);
        Self::new(data, n_rows, row.len())
    }

    /// The number of rows.
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// The number of values in a row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// A read-only view.
    pub fn view(&self) -> Batch<'_> {
        Batch::from_parts(&self.data, self.n_rows, self.dim)
    }

    /// A mutable view.
    pub fn view_mut(&mut self) -> BatchMut<'_> {
        BatchMut::from_parts(&mut self.data, self.n_rows, self.dim)
    }

    /// The flat row-major values.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// Gives back the flat row-major values.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }
}

/// A read-only view of `n_samples` trajectories of `horizon` steps of `dim` values.
///
/// Layout is time-major: the value `i` of sample `k` at step `t` sits at
/// `(t * n_samples + k) * dim + i`, so [`Trajectories::step`] is a contiguous [`Batch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trajectories<'a> {
    data: &'a [f64],
    n_samples: usize,
    horizon: usize,
    dim: usize,
}

impl<'a> Trajectories<'a> {
    /// Views `data` as `horizon` steps of `n_samples x dim` (time-major).
    ///
    /// Fails if `dim` is zero or `data.len() != horizon * n_samples * dim`.
    pub fn new(data: &'a [f64], n_samples: usize, horizon: usize, dim: usize) -> Result<Self> {
        check_shape("trajectories", data.len(), n_samples * horizon, dim)?;
        Ok(Self {
            data,
            n_samples,
            horizon,
            dim,
        })
    }

    pub(crate) fn from_parts(
        data: &'a [f64],
        n_samples: usize,
        horizon: usize,
        dim: usize,
    ) -> Self {
        debug_assert!(dim > 0 && data.len() == n_samples * horizon * dim);
        Self {
            data,
            n_samples,
            horizon,
            dim,
        }
    }

    /// The number of trajectories.
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// The number of time steps.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The number of values at one step of one trajectory.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// All samples at step `t`.
    ///
    /// # Panics
    /// If `t >= horizon`.
    pub fn step(&self, t: usize) -> Batch<'a> {
        assert!(
            t < self.horizon,
            "step {t} out of range for horizon {}",
            self.horizon
        );
        let n = self.n_samples * self.dim;
        Batch::from_parts(&self.data[t * n..(t + 1) * n], self.n_samples, self.dim)
    }

    /// All samples at the last step (`None` if the horizon is zero).
    pub fn last_step(&self) -> Option<Batch<'a>> {
        self.horizon.checked_sub(1).map(|t| self.step(t))
    }

    /// The values of sample `k` at step `t`.
    ///
    /// # Panics
    /// If `k >= n_samples` or `t >= horizon`.
    pub fn get(&self, k: usize, t: usize) -> &'a [f64] {
        assert!(
            k < self.n_samples,
            "sample {k} out of range for {}",
            self.n_samples
        );
        self.step(t).row(k)
    }

    /// The flat time-major values.
    pub fn as_slice(&self) -> &'a [f64] {
        self.data
    }
}

/// Owned trajectories, time-major like [`Trajectories`] (e.g. the rollouts of the nominal
/// sequence for plotting).
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoriesBuf {
    data: Vec<f64>,
    n_samples: usize,
    horizon: usize,
    dim: usize,
}

impl TrajectoriesBuf {
    pub(crate) fn from_parts(data: Vec<f64>, n_samples: usize, horizon: usize, dim: usize) -> Self {
        debug_assert!(dim > 0 && data.len() == n_samples * horizon * dim);
        Self {
            data,
            n_samples,
            horizon,
            dim,
        }
    }

    /// A read-only view.
    pub fn view(&self) -> Trajectories<'_> {
        Trajectories::from_parts(&self.data, self.n_samples, self.horizon, self.dim)
    }

    /// Gives back the flat time-major values.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }
}

fn check_shape(what: &'static str, len: usize, n_rows: usize, dim: usize) -> Result<()> {
    if dim == 0 {
        return Err(MppiError::InvalidParameter {
            name: "dim",
            requirement: "at least 1",
            value: 0.0,
        });
    }
    let expected = n_rows.checked_mul(dim).ok_or(MppiError::Shape {
        what,
        expected: usize::MAX,
        got: len,
    })?;
    if len != expected {
        return Err(MppiError::Shape {
            what,
            expected,
            got: len,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batch_rows_and_shape_errors() {
        let data = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = Batch::new(&data, 3, 2).unwrap();
        assert_eq!(b.row(1), &[3.0, 4.0]);
        assert_eq!(b.get(2, 1), 6.0);
        assert_eq!(b.rows().count(), 3);
        assert!(matches!(
            Batch::new(&data, 4, 2),
            Err(MppiError::Shape {
                expected: 8,
                got: 6,
                ..
            })
        ));
        assert!(Batch::new(&data, 6, 0).is_err());
        assert_eq!(Batch::from_flat(&data, 3).unwrap().n_rows(), 2);
        assert!(Batch::from_flat(&data, 4).is_err());
    }

    #[test]
    fn trajectories_are_time_major() {
        // 2 samples, 3 steps, dim 1: value = 10 * t + k.
        let data: Vec<f64> = (0..3)
            .flat_map(|t| (0..2).map(move |k| f64::from(10 * t + k)))
            .collect();
        let tr = Trajectories::new(&data, 2, 3, 1).unwrap();
        assert_eq!(tr.get(1, 2), &[21.0]);
        assert_eq!(tr.step(1).as_slice(), &[10.0, 11.0]);
        assert_eq!(tr.last_step().unwrap().row(0), &[20.0]);
    }
}
