//! Inference-time dense layers: `y = x W^T + b` over a batch of rows, written into
//! caller-owned buffers, so the controller's hot loop allocates nothing.
//!
//! The product goes through the `gemm` crate (the one candle's CPU backend uses, with runtime
//! dispatch to the CPU's vector units). Its entry point takes raw pointers: [`gemm_rows`] is the
//! one place in this crate with `unsafe`, and it checks every length before the call.

/// One dense layer stored for inference: the weight transposed (`in x out`, row-major) so that
/// the batch product reads both operands row-major.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Dense {
    pub(crate) in_dim: usize,
    pub(crate) out_dim: usize,
    /// `w_t[i * out_dim + o] = W[o][i]`.
    pub(crate) w_t: Vec<f32>,
    /// Bias of length `out_dim`, if the layer has one.
    pub(crate) bias: Option<Vec<f32>>,
}

impl Dense {
    /// From a PyTorch-layout weight `W` (`out x in`, row-major) and an optional bias.
    pub(crate) fn from_torch(out_dim: usize, in_dim: usize, w: &[f32], bias: Option<&[f32]>) -> Self {
        let mut w_t = vec![0.0f32; in_dim * out_dim];
        for o in 0..out_dim {
            for i in 0..in_dim {
                w_t[i * out_dim + o] = w[o * in_dim + i];
            }
        }
        Self {
            in_dim,
            out_dim,
            w_t,
            bias: bias.map(<[f32]>::to_vec),
        }
    }

    /// `out[r] = x[r] W^T + b` for `rows` rows, then ReLU if `relu`.
    ///
    /// # Panics
    /// If `x` or `out` is shorter than `rows` rows (an internal invariant: callers check the
    /// batch contract first).
    pub(crate) fn forward(&self, x: &[f32], rows: usize, out: &mut [f32], relu: bool) {
        let out = &mut out[..rows * self.out_dim];
        match &self.bias {
            Some(b) => {
                for row in out.chunks_exact_mut(self.out_dim) {
                    row.copy_from_slice(b);
                }
            }
            None => out.fill(0.0),
        }
        gemm_rows(&x[..rows * self.in_dim], rows, self.in_dim, &self.w_t, self.out_dim, out);
        if relu {
            for v in out.iter_mut() {
                *v = v.max(0.0);
            }
        }
    }
}

/// `c += a b` for row-major `a` (`m x k`), `b` (`k x n`), `c` (`m x n`), single-threaded.
///
/// # Panics
/// If a slice length does not match its shape.
pub(crate) fn gemm_rows(a: &[f32], m: usize, k: usize, b: &[f32], n: usize, c: &mut [f32]) {
    assert_eq!(a.len(), m * k, "gemm lhs length");
    assert_eq!(b.len(), k * n, "gemm rhs length");
    assert_eq!(c.len(), m * n, "gemm dst length");
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    let (k_i, n_i) = (k as isize, n as isize);
    // SAFETY: the three slices hold exactly m*k, k*n and m*n f32 values (checked above), and the
    // strides describe row-major matrices of those shapes, so every index gemm forms stays in
    // bounds; `c` is borrowed mutably, so it aliases neither operand.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n_i,
            true,
            a.as_ptr(),
            1,
            k_i,
            b.as_ptr(),
            1,
            n_i,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// A stack of dense layers with ReLU between them (none after the last), and the scratch
/// buffers its forward pass writes. Scratch grows to the largest batch seen and is reused.
#[derive(Debug, Clone)]
pub(crate) struct DenseStack {
    pub(crate) layers: Vec<Dense>,
    scratch: [Vec<f32>; 2],
}

impl DenseStack {
    pub(crate) fn new(layers: Vec<Dense>) -> Self {
        Self {
            layers,
            scratch: [Vec::new(), Vec::new()],
        }
    }

    pub(crate) fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.out_dim)
    }

    /// Runs the stack on `rows` rows of `x`; the returned slice holds `rows x out_dim` values.
    pub(crate) fn forward(&mut self, x: &[f32], rows: usize) -> &[f32] {
        let widest = self.layers.iter().map(|l| l.out_dim).max().unwrap_or(0);
        for s in &mut self.scratch {
            if s.len() < rows * widest {
                s.resize(rows * widest, 0.0);
            }
        }
        let n = self.layers.len();
        let [s0, s1] = &mut self.scratch;
        for (i, layer) in self.layers.iter().enumerate() {
            let relu = i + 1 < n;
            if i == 0 {
                layer.forward(x, rows, s0, relu);
            } else if i % 2 == 1 {
                layer.forward(s0, rows, s1, relu);
            } else {
                layer.forward(s1, rows, s0, relu);
            }
        }
        let last = if n % 2 == 1 { &self.scratch[0] } else { &self.scratch[1] };
        &last[..rows * self.out_dim()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_matches_naive() {
        let (m, k, n) = (7, 5, 3);
        let w: Vec<f32> = (0..n * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..n).map(|i| i as f32 * 0.1 - 0.2).collect();
        let x: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.11).cos()).collect();
        let layer = Dense::from_torch(n, k, &w, Some(&b));
        let mut out = vec![0.0; m * n];
        layer.forward(&x, m, &mut out, false);
        for r in 0..m {
            for o in 0..n {
                let want: f32 = b[o] + (0..k).map(|i| x[r * k + i] * w[o * k + i]).sum::<f32>();
                assert!((out[r * n + o] - want).abs() < 1e-5);
            }
        }
    }
}
