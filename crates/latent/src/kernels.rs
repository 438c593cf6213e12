//! Convolution kernels on plain `f32` slices: im2col / col2im and GEMM (faer's, single-threaded).
//!
//! One [`ConvGeometry`] describes a 2-D convolution from a *big* map (`big_h x big_w`) to a
//! *small* map (`small_h x small_w`) with a `kernel_h x kernel_w` window, per-axis strides and
//! per-axis leading padding (the trailing padding is whatever the sizes imply, so asymmetric
//! padding and non-square maps are exact). The same geometry read backwards is the transposed
//! convolution from the small map to the big one, which is the adjoint of the convolution.
//!
//! Weights have one layout for both directions: `[c_small, c_big, kernel_h, kernel_w]`. For a
//! convolution that is PyTorch's `Conv2d` weight `[out, in, kh, kw]`; for a transposed
//! convolution it is PyTorch's `ConvTranspose2d` weight `[in, out, kh, kw]`.
//!
//! Three primitives cover forward and backward of both layers:
//! - [`conv_forward`]: small = W x im2col(big) (convolution forward, transposed-convolution
//!   input gradient);
//! - [`conv_transpose_forward`]: big = col2im(W^T x small) (transposed-convolution forward,
//!   convolution input gradient);
//! - [`weight_grad`]: dW = sum over the batch of small x im2col(big)^T (the weight gradient of
//!   both).

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};

use crate::LatentError;

/// The geometry of one convolution between a big and a small map (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvGeometry {
    /// Kernel rows.
    pub kernel_h: usize,
    /// Kernel columns.
    pub kernel_w: usize,
    /// Row stride (on the big map).
    pub stride_h: usize,
    /// Column stride (on the big map).
    pub stride_w: usize,
    /// Zero rows added before the big map's first row.
    pub pad_top: usize,
    /// Zero columns added before the big map's first column.
    pub pad_left: usize,
    /// Big map rows.
    pub big_h: usize,
    /// Big map columns.
    pub big_w: usize,
    /// Small map rows.
    pub small_h: usize,
    /// Small map columns.
    pub small_w: usize,
}

impl ConvGeometry {
    /// The geometry of PyTorch's `Conv2d(kernel, stride, padding)` on a `big_h x big_w` map:
    /// symmetric padding, the small size `(big + 2 pad - kernel) / stride + 1` (rounded down).
    pub fn conv(
        big_h: usize,
        big_w: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
    ) -> Result<Self, LatentError> {
        if stride == 0 || kernel == 0 || big_h + 2 * pad < kernel || big_w + 2 * pad < kernel {
            return Err(LatentError::Geometry {
                reason: format!(
                    "conv of a {big_h}x{big_w} map with kernel {kernel}, stride {stride}, padding {pad} has no output"
                ),
            });
        }
        let geometry = Self {
            kernel_h: kernel,
            kernel_w: kernel,
            stride_h: stride,
            stride_w: stride,
            pad_top: pad,
            pad_left: pad,
            big_h,
            big_w,
            small_h: (big_h + 2 * pad - kernel) / stride + 1,
            small_w: (big_w + 2 * pad - kernel) / stride + 1,
        };
        geometry.validate()?;
        Ok(geometry)
    }

    /// The geometry of a transposed convolution from `small_h x small_w` to exactly
    /// `big_h x big_w` with symmetric padding `pad` (PyTorch's `ConvTranspose2d` with the
    /// `output_padding` that [`ConvGeometry::output_padding`] returns).
    pub fn transposed(
        small_h: usize,
        small_w: usize,
        big_h: usize,
        big_w: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
    ) -> Result<Self, LatentError> {
        let geometry = Self {
            kernel_h: kernel,
            kernel_w: kernel,
            stride_h: stride,
            stride_w: stride,
            pad_top: pad,
            pad_left: pad,
            big_h,
            big_w,
            small_h,
            small_w,
        };
        geometry.validate()?;
        let (op_h, op_w) = geometry.output_padding();
        if op_h >= stride.max(1) || op_w >= stride.max(1) {
            return Err(LatentError::Geometry {
                reason: format!(
                    "a transposed conv from {small_h}x{small_w} cannot reach {big_h}x{big_w} with kernel {kernel}, stride {stride}, padding {pad}"
                ),
            });
        }
        Ok(geometry)
    }

    /// Checks that the sizes are consistent: strides and kernel at least 1, padding smaller
    /// than the kernel, every window starting inside the padded map and the implied trailing
    /// padding non-negative up to rounding (PyTorch's floor).
    pub fn validate(&self) -> Result<(), LatentError> {
        let bad = |reason: String| Err(LatentError::Geometry { reason });
        if self.kernel_h == 0 || self.kernel_w == 0 || self.stride_h == 0 || self.stride_w == 0 {
            return bad(format!("zero kernel or stride in {self:?}"));
        }
        if self.pad_top >= self.kernel_h || self.pad_left >= self.kernel_w {
            return bad(format!("padding not smaller than the kernel in {self:?}"));
        }
        if self.small_h == 0 || self.small_w == 0 || self.big_h == 0 || self.big_w == 0 {
            return bad(format!("empty map in {self:?}"));
        }
        let reach_h = (self.small_h - 1) * self.stride_h + self.kernel_h;
        let reach_w = (self.small_w - 1) * self.stride_w + self.kernel_w;
        // The last window must start inside the map plus its leading padding, and the trailing
        // padding the sizes imply must be smaller than the kernel.
        if (self.small_h - 1) * self.stride_h >= self.big_h + self.pad_top
            || (self.small_w - 1) * self.stride_w >= self.big_w + self.pad_left
            || reach_h >= self.big_h + self.pad_top + self.kernel_h
            || reach_w >= self.big_w + self.pad_left + self.kernel_w
        {
            return bad(format!("windows leave the padded map in {self:?}"));
        }
        Ok(())
    }

    /// PyTorch's `output_padding` per axis (rows, columns) for the transposed convolution:
    /// `big - ((small - 1) stride - 2 pad + kernel)`, zero when that is negative.
    pub fn output_padding(&self) -> (usize, usize) {
        let base_h =
            ((self.small_h - 1) * self.stride_h + self.kernel_h).saturating_sub(2 * self.pad_top);
        let base_w =
            ((self.small_w - 1) * self.stride_w + self.kernel_w).saturating_sub(2 * self.pad_left);
        (
            self.big_h.saturating_sub(base_h),
            self.big_w.saturating_sub(base_w),
        )
    }

    /// Rows of the column matrix for `c_big` big-map channels: `c_big * kernel_h * kernel_w`.
    pub fn col_rows(&self, c_big: usize) -> usize {
        c_big * self.kernel_h * self.kernel_w
    }

    /// Pixels of the small map.
    pub fn small_len(&self) -> usize {
        self.small_h * self.small_w
    }

    /// Pixels of the big map.
    pub fn big_len(&self) -> usize {
        self.big_h * self.big_w
    }

    /// Multiply-accumulates of one forward pass for one sample.
    pub fn macs(&self, c_small: usize, c_big: usize) -> usize {
        c_small * self.col_rows(c_big) * self.small_len()
    }

    /// The small-map positions `o` whose window tap `k` lands inside a big axis of length
    /// `big` (`o * stride + k - pad` in `0..big`), as a half-open range.
    #[inline]
    fn valid_range(
        small: usize,
        big: usize,
        stride: usize,
        pad: usize,
        k: usize,
    ) -> (usize, usize) {
        // o * stride + k >= pad  and  o * stride + k < big + pad.
        let lo = if pad > k {
            (pad - k).div_ceil(stride)
        } else {
            0
        };
        let hi = if big + pad > k {
            (big + pad - k).div_ceil(stride).min(small)
        } else {
            0
        };
        (lo.min(hi), hi)
    }
}

/// Writes the column matrix `[c_big * kh * kw, small_h * small_w]` (row-major) of one sample's
/// big map `[c_big, big_h, big_w]`.
pub fn im2col(g: &ConvGeometry, c_big: usize, big: &[f32], cols: &mut [f32]) {
    let (sh, sw) = (g.small_h, g.small_w);
    let n_small = sh * sw;
    debug_assert_eq!(big.len(), c_big * g.big_len());
    debug_assert_eq!(cols.len(), g.col_rows(c_big) * n_small);
    for c in 0..c_big {
        let plane = &big[c * g.big_len()..(c + 1) * g.big_len()];
        for ki in 0..g.kernel_h {
            let (oy_lo, oy_hi) = ConvGeometry::valid_range(sh, g.big_h, g.stride_h, g.pad_top, ki);
            for kj in 0..g.kernel_w {
                let (ox_lo, ox_hi) =
                    ConvGeometry::valid_range(sw, g.big_w, g.stride_w, g.pad_left, kj);
                let row = (c * g.kernel_h + ki) * g.kernel_w + kj;
                let dst = &mut cols[row * n_small..(row + 1) * n_small];
                for oy in 0..sh {
                    let line = &mut dst[oy * sw..(oy + 1) * sw];
                    if oy < oy_lo || oy >= oy_hi || ox_lo >= ox_hi {
                        line.fill(0.0);
                        continue;
                    }
                    let iy = oy * g.stride_h + ki - g.pad_top;
                    let src = &plane[iy * g.big_w..(iy + 1) * g.big_w];
                    line[..ox_lo].fill(0.0);
                    line[ox_hi..].fill(0.0);
                    let ix0 = ox_lo * g.stride_w + kj - g.pad_left;
                    if g.stride_w == 1 {
                        line[ox_lo..ox_hi].copy_from_slice(&src[ix0..ix0 + (ox_hi - ox_lo)]);
                    } else {
                        for (o, v) in line[ox_lo..ox_hi].iter_mut().enumerate() {
                            *v = src[ix0 + o * g.stride_w];
                        }
                    }
                }
            }
        }
    }
}

/// Adds the column matrix `[c_big * kh * kw, small_h * small_w]` back into one sample's big
/// map `[c_big, big_h, big_w]` (the adjoint of [`im2col`]).
pub fn col2im_add(g: &ConvGeometry, c_big: usize, cols: &[f32], big: &mut [f32]) {
    let (sh, sw) = (g.small_h, g.small_w);
    let n_small = sh * sw;
    debug_assert_eq!(big.len(), c_big * g.big_len());
    debug_assert_eq!(cols.len(), g.col_rows(c_big) * n_small);
    for c in 0..c_big {
        let plane = &mut big[c * g.big_len()..(c + 1) * g.big_len()];
        for ki in 0..g.kernel_h {
            let (oy_lo, oy_hi) = ConvGeometry::valid_range(sh, g.big_h, g.stride_h, g.pad_top, ki);
            for kj in 0..g.kernel_w {
                let (ox_lo, ox_hi) =
                    ConvGeometry::valid_range(sw, g.big_w, g.stride_w, g.pad_left, kj);
                if ox_lo >= ox_hi {
                    continue;
                }
                let row = (c * g.kernel_h + ki) * g.kernel_w + kj;
                let src = &cols[row * n_small..(row + 1) * n_small];
                for oy in oy_lo..oy_hi {
                    let iy = oy * g.stride_h + ki - g.pad_top;
                    let dst = &mut plane[iy * g.big_w..(iy + 1) * g.big_w];
                    let line = &src[oy * sw + ox_lo..oy * sw + ox_hi];
                    let ix0 = ox_lo * g.stride_w + kj - g.pad_left;
                    if g.stride_w == 1 {
                        for (d, s) in dst[ix0..ix0 + line.len()].iter_mut().zip(line) {
                            *d += s;
                        }
                    } else {
                        for (o, s) in line.iter().enumerate() {
                            dst[ix0 + o * g.stride_w] += s;
                        }
                    }
                }
            }
        }
    }
}

/// [`col2im_add`] for `batch` samples stored batch-innermost: `cols` is
/// `[c_big * kh * kw][small pixel][batch]`, `big` is `[c_big][big pixel][batch]`.
pub fn col2im_add_batched(
    g: &ConvGeometry,
    c_big: usize,
    batch: usize,
    cols: &[f32],
    big: &mut [f32],
) {
    let (sh, sw) = (g.small_h, g.small_w);
    let n_small = sh * sw * batch;
    let plane_len = g.big_len() * batch;
    debug_assert_eq!(big.len(), c_big * plane_len);
    debug_assert_eq!(cols.len(), g.col_rows(c_big) * n_small);
    for c in 0..c_big {
        let plane = &mut big[c * plane_len..(c + 1) * plane_len];
        for ki in 0..g.kernel_h {
            let (oy_lo, oy_hi) = ConvGeometry::valid_range(sh, g.big_h, g.stride_h, g.pad_top, ki);
            for kj in 0..g.kernel_w {
                let (ox_lo, ox_hi) =
                    ConvGeometry::valid_range(sw, g.big_w, g.stride_w, g.pad_left, kj);
                let row = (c * g.kernel_h + ki) * g.kernel_w + kj;
                let src = &cols[row * n_small..(row + 1) * n_small];
                for oy in oy_lo..oy_hi {
                    let iy = oy * g.stride_h + ki - g.pad_top;
                    for ox in ox_lo..ox_hi {
                        let ix = ox * g.stride_w + kj - g.pad_left;
                        let d = (iy * g.big_w + ix) * batch;
                        let s = (oy * sw + ox) * batch;
                        for (a, b) in plane[d..d + batch].iter_mut().zip(&src[s..s + batch]) {
                            *a += b;
                        }
                    }
                }
            }
        }
    }
}

/// `c (m x n) = a (m x k) b (k x n)` (or `c +=` with `accumulate`), all row-major slices;
/// `a_t` / `b_t` read `a` / `b` as stored transposed (`k x m` / `n x k`).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn gemm(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    a_t: bool,
    b: &[f32],
    b_t: bool,
    c: &mut [f32],
    accumulate: bool,
) {
    debug_assert_eq!(a.len(), m * k);
    debug_assert_eq!(b.len(), k * n);
    debug_assert_eq!(c.len(), m * n);
    let a = if a_t {
        MatRef::from_row_major_slice(a, k, m).transpose()
    } else {
        MatRef::from_row_major_slice(a, m, k)
    };
    let b = if b_t {
        MatRef::from_row_major_slice(b, n, k).transpose()
    } else {
        MatRef::from_row_major_slice(b, k, n)
    };
    let c = MatMut::from_row_major_slice_mut(c, m, n);
    let accum = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(c, accum, a, b, 1.0f32, Par::Seq);
}

/// Convolution forward for a batch: `small[n] = W x im2col(big[n])`.
///
/// `big` is `[batch, c_big, big_h, big_w]`, `weight` `[c_small, c_big, kh, kw]`, `small`
/// `[batch, c_small, small_h, small_w]` (overwritten); `cols` is scratch of
/// `col_rows(c_big) * small_len()`.
pub fn conv_forward(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    big: &[f32],
    weight: &[f32],
    small: &mut [f32],
    cols: &mut [f32],
) {
    let (nb, ns, kr) = (
        c_big * g.big_len(),
        c_small * g.small_len(),
        g.col_rows(c_big),
    );
    for (x, y) in big.chunks_exact(nb).zip(small.chunks_exact_mut(ns)) {
        im2col(g, c_big, x, cols);
        gemm(
            c_small,
            g.small_len(),
            kr,
            weight,
            false,
            cols,
            false,
            y,
            false,
        );
    }
}

/// Transposed-convolution forward for a batch: `big[n] = col2im(W^T x small[n])`.
///
/// Shapes as in [`conv_forward`]; `big` is overwritten.
pub fn conv_transpose_forward(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    small: &[f32],
    weight: &[f32],
    big: &mut [f32],
    cols: &mut [f32],
) {
    let (nb, ns, kr) = (
        c_big * g.big_len(),
        c_small * g.small_len(),
        g.col_rows(c_big),
    );
    for (x, y) in small.chunks_exact(ns).zip(big.chunks_exact_mut(nb)) {
        gemm(
            kr,
            g.small_len(),
            c_small,
            weight,
            true,
            x,
            false,
            cols,
            false,
        );
        y.fill(0.0);
        col2im_add(g, c_big, cols, y);
    }
}

/// The weight gradient of both layers: `dW = sum_n small[n] x im2col(big[n])^T`,
/// `[c_small, c_big * kh * kw]` (overwritten).
pub fn weight_grad(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    big: &[f32],
    small: &[f32],
    d_weight: &mut [f32],
    cols: &mut [f32],
) {
    let (nb, ns, kr) = (
        c_big * g.big_len(),
        c_small * g.small_len(),
        g.col_rows(c_big),
    );
    d_weight.fill(0.0);
    for (x, s) in big.chunks_exact(nb).zip(small.chunks_exact(ns)) {
        im2col(g, c_big, x, cols);
        gemm(
            c_small,
            kr,
            g.small_len(),
            s,
            false,
            cols,
            true,
            d_weight,
            true,
        );
    }
}

/// Column-matrix entries a chunk of the batched kernels aims for (256 KiB of `f32`): enough
/// columns for an efficient GEMM, few enough that the matrix stays in the L2 cache beside the
/// GEMM's packed panels (of 2^15 to 2^20 entries, this was the fastest training step on the
/// 2-core VM, by 10-20% over 2^18).
const CHUNK_ENTRIES: usize = 1 << 16;

/// Samples per chunk for a layer whose one-sample column matrix has `per_sample` entries.
fn chunk_samples(per_sample: usize, batch: usize) -> usize {
    (CHUNK_ENTRIES / per_sample.max(1)).clamp(1, batch.max(1))
}

/// Reusable buffers of the batched kernels ([`conv_forward_batched`],
/// [`conv_transpose_forward_batched`], [`weight_grad_batched`]): they grow to the largest
/// layer once and are reused by every later call.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    cols: Vec<f32>,
    tmp: Vec<f32>,
    padded: Vec<f32>,
}

impl Scratch {
    /// Empty buffers; the first call sizes them.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sizes the buffers for `g` with `cols` column entries and `tmp` transposed entries;
    /// returns the padded plane's width.
    fn prepare(&mut self, g: &ConvGeometry, cols: usize, tmp: usize) -> usize {
        let (ph, pw) = padded_dims(g);
        for (v, n) in [
            (&mut self.cols, cols),
            (&mut self.tmp, tmp),
            (&mut self.padded, ph * pw),
        ] {
            if v.len() < n {
                v.resize(n, 0.0);
            }
        }
        pw
    }
}

/// Rows and columns of the zero-padded big map every window of `g` lies inside.
fn padded_dims(g: &ConvGeometry) -> (usize, usize) {
    let reach_h = (g.small_h - 1) * g.stride_h + g.kernel_h;
    let reach_w = (g.small_w - 1) * g.stride_w + g.kernel_w;
    (
        reach_h.max(g.pad_top + g.big_h),
        reach_w.max(g.pad_left + g.big_w),
    )
}

/// Copies `dst.len()` values from `src` at stride `S` (`W` of them: a fixed width the compiler
/// unrolls; `W = 0` for any width, `S = 0` for the `stride` given).
#[inline(always)]
fn gather_line<const W: usize, const S: usize>(dst: &mut [f32], src: &[f32], stride: usize) {
    if W > 0 && S > 0 {
        let dst = &mut dst[..W];
        let src = &src[..(W - 1) * S + 1];
        for (o, d) in dst.iter_mut().enumerate() {
            *d = src[o * S];
        }
    } else if stride == 1 {
        dst.copy_from_slice(&src[..dst.len()]);
    } else {
        for (o, d) in dst.iter_mut().enumerate() {
            *d = src[o * stride];
        }
    }
}

/// Adds `src` into `dst` at stride `S` (the adjoint of [`gather_line`]).
#[inline(always)]
fn scatter_line<const W: usize, const S: usize>(dst: &mut [f32], src: &[f32], stride: usize) {
    if W > 0 && S > 0 {
        let src = &src[..W];
        let dst = &mut dst[..(W - 1) * S + 1];
        for (o, s) in src.iter().enumerate() {
            dst[o * S] += s;
        }
    } else {
        for (o, s) in src.iter().enumerate() {
            dst[o * stride] += s;
        }
    }
}

/// Calls `$f::<W, S>` with the small map's width and column stride fixed at compile time for
/// the widths of the shipped and the paper architectures (lines of 7, 13 or 25 values, stride
/// 1 or 2), `$f::<0, 0>` otherwise: the lines are so short that a call per line (`memcpy`)
/// would cost more than the copy.
macro_rules! dispatch_width {
    ($g:expr, $f:ident($($arg:expr),*)) => {
        match ($g.small_w, $g.stride_w) {
            (7, 1) => $f::<7, 1>($($arg),*),
            (7, 2) => $f::<7, 2>($($arg),*),
            (13, 1) => $f::<13, 1>($($arg),*),
            (13, 2) => $f::<13, 2>($($arg),*),
            (25, 1) => $f::<25, 1>($($arg),*),
            (25, 2) => $f::<25, 2>($($arg),*),
            _ => $f::<0, 0>($($arg),*),
        }
    };
}

/// [`im2col`] of one sample into columns `col0 .. col0 + small_len` of a column matrix with
/// row stride `ld`, through the zero-padded plane `padded` (`pw` wide, its border zero): every
/// line of a tap is then one copy (stride 1) or one strided gather, with no bounds logic.
#[allow(clippy::too_many_arguments)]
fn im2col_block(
    g: &ConvGeometry,
    c_big: usize,
    big: &[f32],
    padded: &mut [f32],
    pw: usize,
    cols: &mut [f32],
    ld: usize,
    col0: usize,
) {
    dispatch_width!(g, im2col_block_w(g, c_big, big, padded, pw, cols, ld, col0));
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn im2col_block_w<const W: usize, const S: usize>(
    g: &ConvGeometry,
    c_big: usize,
    big: &[f32],
    padded: &mut [f32],
    pw: usize,
    cols: &mut [f32],
    ld: usize,
    col0: usize,
) {
    let (sh, sw) = (g.small_h, g.small_w);
    let span = (sw - 1) * g.stride_w + 1;
    for (c, plane) in big.chunks_exact(g.big_len()).take(c_big).enumerate() {
        for (y, src) in plane.chunks_exact(g.big_w).enumerate() {
            let at = (y + g.pad_top) * pw + g.pad_left;
            padded[at..at + g.big_w].copy_from_slice(src);
        }
        for ki in 0..g.kernel_h {
            for kj in 0..g.kernel_w {
                let row = ((c * g.kernel_h + ki) * g.kernel_w + kj) * ld + col0;
                let dst = &mut cols[row..row + sh * sw];
                for (oy, line) in dst.chunks_exact_mut(sw).enumerate() {
                    let at = (oy * g.stride_h + ki) * pw + kj;
                    gather_line::<W, S>(line, &padded[at..at + span], g.stride_w);
                }
            }
        }
    }
}

/// [`col2im_add`] of columns `col0 .. col0 + small_len` of a column matrix with row stride
/// `ld` into one sample's big map, which is overwritten (the adjoint of [`im2col_block`]).
#[allow(clippy::too_many_arguments)]
fn col2im_block(
    g: &ConvGeometry,
    c_big: usize,
    cols: &[f32],
    ld: usize,
    col0: usize,
    padded: &mut [f32],
    pw: usize,
    big: &mut [f32],
) {
    dispatch_width!(g, col2im_block_w(g, c_big, cols, ld, col0, padded, pw, big));
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn col2im_block_w<const W: usize, const S: usize>(
    g: &ConvGeometry,
    c_big: usize,
    cols: &[f32],
    ld: usize,
    col0: usize,
    padded: &mut [f32],
    pw: usize,
    big: &mut [f32],
) {
    let (sh, sw) = (g.small_h, g.small_w);
    let span = (sw - 1) * g.stride_w + 1;
    for (c, plane) in big.chunks_exact_mut(g.big_len()).take(c_big).enumerate() {
        padded.fill(0.0);
        for ki in 0..g.kernel_h {
            for kj in 0..g.kernel_w {
                let row = ((c * g.kernel_h + ki) * g.kernel_w + kj) * ld + col0;
                let src = &cols[row..row + sh * sw];
                for (oy, line) in src.chunks_exact(sw).enumerate() {
                    let at = (oy * g.stride_h + ki) * pw + kj;
                    scatter_line::<W, S>(&mut padded[at..at + span], line, g.stride_w);
                }
            }
        }
        for (y, dst) in plane.chunks_exact_mut(g.big_w).enumerate() {
            let at = (y + g.pad_top) * pw + g.pad_left;
            dst.copy_from_slice(&padded[at..at + g.big_w]);
        }
    }
}

/// Copies samples `[b, c, px]` into `[c, b * px]` (channel-major, the samples side by side).
fn to_channel_major(src: &[f32], samples: usize, c: usize, px: usize, dst: &mut [f32]) {
    let ld = samples * px;
    for (b, sample) in src.chunks_exact(c * px).take(samples).enumerate() {
        for (o, line) in sample.chunks_exact(px).enumerate() {
            dst[o * ld + b * px..o * ld + (b + 1) * px].copy_from_slice(line);
        }
    }
}

/// The inverse of [`to_channel_major`].
fn from_channel_major(src: &[f32], samples: usize, c: usize, px: usize, dst: &mut [f32]) {
    let ld = samples * px;
    for (b, sample) in dst.chunks_exact_mut(c * px).take(samples).enumerate() {
        for (o, line) in sample.chunks_exact_mut(px).enumerate() {
            line.copy_from_slice(&src[o * ld + b * px..o * ld + (b + 1) * px]);
        }
    }
}

/// [`conv_forward`] for a whole batch at once: the column matrices of a chunk of samples side
/// by side, one GEMM per chunk. Same shapes as [`conv_forward`]; the scratch is `scratch`.
pub fn conv_forward_batched(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    big: &[f32],
    weight: &[f32],
    small: &mut [f32],
    scratch: &mut Scratch,
) {
    let batch = big.len() / (c_big * g.big_len()).max(1);
    let chunk = chunk_samples(g.col_rows(c_big) * g.small_len(), batch);
    conv_forward_chunked(g, c_big, c_small, big, weight, small, scratch, chunk);
}

#[allow(clippy::too_many_arguments)]
fn conv_forward_chunked(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    big: &[f32],
    weight: &[f32],
    small: &mut [f32],
    scratch: &mut Scratch,
    chunk: usize,
) {
    let (nb, ns, kr, px) = (
        c_big * g.big_len(),
        c_small * g.small_len(),
        g.col_rows(c_big),
        g.small_len(),
    );
    let pw = scratch.prepare(g, kr * chunk * px, c_small * chunk * px);
    let Scratch { cols, tmp, padded } = scratch;
    padded.fill(0.0);
    for (x, y) in big.chunks(chunk * nb).zip(small.chunks_mut(chunk * ns)) {
        let samples = x.len() / nb;
        let ld = samples * px;
        for (b, sample) in x.chunks_exact(nb).enumerate() {
            im2col_block(g, c_big, sample, padded, pw, cols, ld, b * px);
        }
        let out = &mut tmp[..c_small * ld];
        gemm(
            c_small,
            ld,
            kr,
            weight,
            false,
            &cols[..kr * ld],
            false,
            out,
            false,
        );
        from_channel_major(out, samples, c_small, px, y);
    }
}

/// [`conv_transpose_forward`] for a whole batch at once (one GEMM per chunk of samples). Same
/// shapes as [`conv_transpose_forward`]; `big` is overwritten.
pub fn conv_transpose_forward_batched(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    small: &[f32],
    weight: &[f32],
    big: &mut [f32],
    scratch: &mut Scratch,
) {
    let batch = small.len() / (c_small * g.small_len()).max(1);
    let chunk = chunk_samples(g.col_rows(c_big) * g.small_len(), batch);
    conv_transpose_forward_chunked(g, c_big, c_small, small, weight, big, scratch, chunk);
}

#[allow(clippy::too_many_arguments)]
fn conv_transpose_forward_chunked(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    small: &[f32],
    weight: &[f32],
    big: &mut [f32],
    scratch: &mut Scratch,
    chunk: usize,
) {
    let (nb, ns, kr, px) = (
        c_big * g.big_len(),
        c_small * g.small_len(),
        g.col_rows(c_big),
        g.small_len(),
    );
    let pw = scratch.prepare(g, kr * chunk * px, c_small * chunk * px);
    let Scratch { cols, tmp, padded } = scratch;
    for (x, y) in small.chunks(chunk * ns).zip(big.chunks_mut(chunk * nb)) {
        let samples = x.len() / ns;
        let ld = samples * px;
        let xt = &mut tmp[..c_small * ld];
        to_channel_major(x, samples, c_small, px, xt);
        let cols = &mut cols[..kr * ld];
        gemm(kr, ld, c_small, weight, true, xt, false, cols, false);
        for (b, sample) in y.chunks_exact_mut(nb).enumerate() {
            col2im_block(g, c_big, cols, ld, b * px, padded, pw, sample);
        }
    }
}

/// [`weight_grad`] for a whole batch at once (one GEMM per chunk of samples, its inner
/// dimension the chunk's pixels). Same shapes as [`weight_grad`]; `d_weight` is overwritten.
pub fn weight_grad_batched(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    big: &[f32],
    small: &[f32],
    d_weight: &mut [f32],
    scratch: &mut Scratch,
) {
    let batch = big.len() / (c_big * g.big_len()).max(1);
    let chunk = chunk_samples(g.col_rows(c_big) * g.small_len(), batch);
    weight_grad_chunked(g, c_big, c_small, big, small, d_weight, scratch, chunk);
}

#[allow(clippy::too_many_arguments)]
fn weight_grad_chunked(
    g: &ConvGeometry,
    c_big: usize,
    c_small: usize,
    big: &[f32],
    small: &[f32],
    d_weight: &mut [f32],
    scratch: &mut Scratch,
    chunk: usize,
) {
    let (nb, ns, kr, px) = (
        c_big * g.big_len(),
        c_small * g.small_len(),
        g.col_rows(c_big),
        g.small_len(),
    );
    let pw = scratch.prepare(g, kr * chunk * px, c_small * chunk * px);
    let Scratch { cols, tmp, padded } = scratch;
    padded.fill(0.0);
    d_weight.fill(0.0);
    for (x, s) in big.chunks(chunk * nb).zip(small.chunks(chunk * ns)) {
        let samples = x.len() / nb;
        let ld = samples * px;
        for (b, sample) in x.chunks_exact(nb).enumerate() {
            im2col_block(g, c_big, sample, padded, pw, cols, ld, b * px);
        }
        let st = &mut tmp[..c_small * ld];
        to_channel_major(s, samples, c_small, px, st);
        gemm(
            c_small,
            kr,
            ld,
            st,
            false,
            &cols[..kr * ld],
            true,
            d_weight,
            true,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The convolution as a direct sum, for reference.
    fn direct_conv(g: &ConvGeometry, cb: usize, cs: usize, big: &[f32], w: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; cs * g.small_len()];
        for o in 0..cs {
            for oy in 0..g.small_h {
                for ox in 0..g.small_w {
                    let mut acc = 0.0;
                    for c in 0..cb {
                        for ki in 0..g.kernel_h {
                            for kj in 0..g.kernel_w {
                                let iy = (oy * g.stride_h + ki) as isize - g.pad_top as isize;
                                let ix = (ox * g.stride_w + kj) as isize - g.pad_left as isize;
                                if iy < 0
                                    || ix < 0
                                    || iy >= g.big_h as isize
                                    || ix >= g.big_w as isize
                                {
                                    continue;
                                }
                                acc += big[(c * g.big_h + iy as usize) * g.big_w + ix as usize]
                                    * w[((o * cb + c) * g.kernel_h + ki) * g.kernel_w + kj];
                            }
                        }
                    }
                    out[(o * g.small_h + oy) * g.small_w + ox] = acc;
                }
            }
        }
        out
    }

    fn pseudo(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| {
                (((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) % 1000) as f32
                    / 500.0
                    - 1.0
            })
            .collect()
    }

    #[test]
    fn conv_forward_matches_the_direct_sum_on_non_square_strided_maps() {
        for (bh, bw, k, s, p) in [
            (20, 25, 5, 2, 2),
            (10, 13, 5, 2, 2),
            (7, 4, 3, 1, 1),
            (9, 6, 3, 2, 0),
        ] {
            let g = ConvGeometry::conv(bh, bw, k, s, p).unwrap();
            let (cb, cs) = (3, 2);
            let big = pseudo(cb * g.big_len(), 1);
            let w = pseudo(cs * g.col_rows(cb), 2);
            let mut small = vec![0.0; cs * g.small_len()];
            let mut cols = vec![0.0; g.col_rows(cb) * g.small_len()];
            conv_forward(&g, cb, cs, &big, &w, &mut small, &mut cols);
            let reference = direct_conv(&g, cb, cs, &big, &w);
            for (a, b) in small.iter().zip(&reference) {
                assert!((a - b).abs() < 1e-4, "{g:?}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn col2im_is_the_adjoint_of_im2col() {
        // <im2col(x), c> == <x, col2im(c)> for any x, c.
        let g = ConvGeometry {
            pad_top: 1,
            pad_left: 2,
            ..ConvGeometry::conv(10, 13, 5, 2, 2).unwrap()
        };
        g.validate().unwrap();
        let cb = 2;
        let x = pseudo(cb * g.big_len(), 3);
        let c = pseudo(g.col_rows(cb) * g.small_len(), 4);
        let mut cols = vec![0.0; c.len()];
        im2col(&g, cb, &x, &mut cols);
        let mut back = vec![0.0; x.len()];
        col2im_add(&g, cb, &c, &mut back);
        let lhs: f64 = cols.iter().zip(&c).map(|(a, b)| f64::from(a * b)).sum();
        let rhs: f64 = x.iter().zip(&back).map(|(a, b)| f64::from(a * b)).sum();
        assert!(
            (lhs - rhs).abs() < 1e-3 * lhs.abs().max(1.0),
            "{lhs} vs {rhs}"
        );
    }

    #[test]
    fn transposed_geometry_reaches_the_encoder_sizes() {
        let g = ConvGeometry::transposed(10, 13, 20, 25, 5, 2, 2).unwrap();
        assert_eq!(g.output_padding(), (1, 0));
        assert_eq!(ConvGeometry::conv(20, 25, 5, 2, 2).unwrap(), g);
        assert!(ConvGeometry::transposed(5, 7, 30, 25, 5, 2, 2).is_err());
        assert!(ConvGeometry::conv(3, 3, 9, 1, 0).is_err());
    }

    #[test]
    fn batched_kernels_match_the_per_sample_ones_across_chunks() {
        let asym = ConvGeometry {
            pad_top: 1,
            pad_left: 2,
            ..ConvGeometry::conv(10, 13, 5, 2, 2).unwrap()
        };
        for g in [
            ConvGeometry::conv(20, 25, 5, 2, 2).unwrap(),
            ConvGeometry::conv(20, 25, 5, 1, 2).unwrap(),
            ConvGeometry::conv(10, 13, 5, 2, 2).unwrap(),
            ConvGeometry::conv(7, 4, 3, 1, 1).unwrap(),
            ConvGeometry::conv(9, 6, 3, 2, 0).unwrap(),
            asym,
            ConvGeometry {
                pad_left: 1,
                ..ConvGeometry::conv(10, 13, 5, 2, 2).unwrap()
            },
            ConvGeometry {
                pad_top: 1,
                pad_left: 1,
                ..ConvGeometry::conv(20, 25, 5, 2, 2).unwrap()
            },
        ] {
            g.validate().unwrap();
            let (batch, cb, cs) = (7, 3, 2);
            let big = pseudo(batch * cb * g.big_len(), 5);
            let small = pseudo(batch * cs * g.small_len(), 6);
            let w = pseudo(cs * g.col_rows(cb), 7);
            let mut cols = vec![0.0; g.col_rows(cb) * g.small_len()];
            let mut want_small = vec![0.0; small.len()];
            conv_forward(&g, cb, cs, &big, &w, &mut want_small, &mut cols);
            let mut want_big = vec![0.0; big.len()];
            conv_transpose_forward(&g, cb, cs, &small, &w, &mut want_big, &mut cols);
            let mut want_dw = vec![0.0; w.len()];
            weight_grad(&g, cb, cs, &big, &small, &mut want_dw, &mut cols);
            let mut scratch = Scratch::new();
            // Chunks of 3 leave a last chunk of one sample; 7 is the whole batch.
            for chunk in [1, 3, 7] {
                let close = |a: &[f32], b: &[f32], what: &str| {
                    for (x, y) in a.iter().zip(b) {
                        assert!(
                            (x - y).abs() < 1e-4,
                            "{what} {g:?} chunk {chunk}: {x} vs {y}"
                        );
                    }
                };
                let mut got = vec![f32::NAN; small.len()];
                conv_forward_chunked(&g, cb, cs, &big, &w, &mut got, &mut scratch, chunk);
                close(&got, &want_small, "conv");
                let mut got = vec![f32::NAN; big.len()];
                conv_transpose_forward_chunked(
                    &g,
                    cb,
                    cs,
                    &small,
                    &w,
                    &mut got,
                    &mut scratch,
                    chunk,
                );
                close(&got, &want_big, "tconv");
                let mut got = vec![f32::NAN; w.len()];
                weight_grad_chunked(&g, cb, cs, &big, &small, &mut got, &mut scratch, chunk);
                close(&got, &want_dw, "weight grad");
            }
        }
    }
}
