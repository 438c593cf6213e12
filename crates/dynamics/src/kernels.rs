//! Inference-time dense layers: `y = x W^T + b` over a batch of rows, written into
//! caller-owned buffers, so the controller's hot loop allocates nothing.
//!
//! The product is a register-blocked loop in safe Rust (the `gemm` crate that candle uses
//! allocates packing buffers on every call, which the hot loop must not).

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
    pub(crate) fn from_torch(
        out_dim: usize,
        in_dim: usize,
        w: &[f32],
        bias: Option<&[f32]>,
    ) -> Self {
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
        gemm_rows(
            &x[..rows * self.in_dim],
            rows,
            self.in_dim,
            &self.w_t,
            self.out_dim,
            out,
        );
        if relu {
            for v in out.iter_mut() {
                *v = v.max(0.0);
            }
        }
    }
}

/// Rows per register block.
const MR: usize = 4;
/// Columns per register block (two SSE vectors, one AVX vector).
const NR: usize = 8;

/// `c += a b` for row-major `a` (`m x k`), `b` (`k x n`), `c` (`m x n`), single-threaded, in
/// safe Rust: 4 x 8 register blocks that the compiler vectorises; no allocation.
///
/// # Panics
/// If a slice length does not match its shape.
pub(crate) fn gemm_rows(a: &[f32], m: usize, k: usize, b: &[f32], n: usize, c: &mut [f32]) {
    assert_eq!(a.len(), m * k, "gemm lhs length");
    assert_eq!(b.len(), k * n, "gemm rhs length");
    assert_eq!(c.len(), m * n, "gemm dst length");
    let n_full = n / NR * NR;
    let mut r = 0;
    while r + MR <= m {
        let rows: [&[f32]; MR] = std::array::from_fn(|i| &a[(r + i) * k..(r + i + 1) * k]);
        let mut col = 0;
        while col < n_full {
            let mut acc = [[0.0f32; NR]; MR];
            for (kk, brow) in b.chunks_exact(n).enumerate() {
                let w: &[f32; NR] = brow[col..col + NR].try_into().expect("block width");
                for i in 0..MR {
                    let x = rows[i][kk];
                    for j in 0..NR {
                        acc[i][j] += x * w[j];
                    }
                }
            }
            for (i, acc_row) in acc.iter().enumerate() {
                let out = &mut c[(r + i) * n + col..(r + i) * n + col + NR];
                for (o, v) in out.iter_mut().zip(acc_row) {
                    *o += v;
                }
            }
            col += NR;
        }
        for i in 0..MR {
            tail_columns(rows[i], b, n, n_full, &mut c[(r + i) * n..(r + i + 1) * n]);
        }
        r += MR;
    }
    for row in r..m {
        let x = &a[row * k..(row + 1) * k];
        let out = &mut c[row * n..(row + 1) * n];
        for (kk, brow) in b.chunks_exact(n).enumerate() {
            let xv = x[kk];
            for (o, w) in out[..n_full].iter_mut().zip(&brow[..n_full]) {
                *o += xv * w;
            }
        }
        tail_columns(x, b, n, n_full, out);
    }
}

/// Columns `from..n` of one output row.
fn tail_columns(x: &[f32], b: &[f32], n: usize, from: usize, out: &mut [f32]) {
    if from == n {
        return;
    }
    for (kk, brow) in b.chunks_exact(n).enumerate() {
        let xv = x[kk];
        for (o, w) in out[from..].iter_mut().zip(&brow[from..]) {
            *o += xv * w;
        }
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
        let last = if n % 2 == 1 {
            &self.scratch[0]
        } else {
            &self.scratch[1]
        };
        &last[..rows * self.out_dim()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_matches_naive() {
        for (m, k, n) in [(7, 5, 3), (9, 13, 21), (4, 3, 16), (1, 1, 1)] {
            check(m, k, n);
        }
    }

    fn check(m: usize, k: usize, n: usize) {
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
