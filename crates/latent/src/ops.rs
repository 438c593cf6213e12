//! The convolution layers as candle custom ops with their own backward.
//!
//! On the CPU, [`conv2d`] and [`conv_transpose2d`] run the im2col + GEMM kernels of
//! [`crate::kernels`] through candle's [`CustomOp2`] interface; their backward passes are the
//! same kernels (the input gradient of one layer is the forward of the other, the weight
//! gradient is [`crate::kernels::weight_grad`]). On any other device they fall back to candle's
//! own kernels with explicit padding and cropping ([`candle_conv2d`],
//! [`candle_conv_transpose2d`]), which are also the reference the tests compare against.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

use crate::kernels::{self, ConvGeometry};

/// The f32 data of a contiguous CPU tensor argument.
fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(data) = s else {
        candle_core::bail!("{what}: expected f32 data, got {:?}", s.dtype())
    };
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{what}: expected a contiguous tensor"),
    }
}

/// Checks a weight `[c_small, c_big, kh, kw]` against the geometry; returns `(c_small, c_big)`.
fn weight_dims(g: &ConvGeometry, l: &Layout, what: &str) -> candle_core::Result<(usize, usize)> {
    match l.dims() {
        &[cs, cb, kh, kw] if kh == g.kernel_h && kw == g.kernel_w => Ok((cs, cb)),
        d => candle_core::bail!(
            "{what}: weight of shape {d:?}, expected [c_small, c_big, {}, {}]",
            g.kernel_h,
            g.kernel_w
        ),
    }
}

/// Checks a map `[n, c, h, w]`; returns `(n, c)`.
fn map_dims(l: &Layout, h: usize, w: usize, what: &str) -> candle_core::Result<(usize, usize)> {
    match l.dims() {
        &[n, c, mh, mw] if mh == h && mw == w => Ok((n, c)),
        d => candle_core::bail!("{what}: map of shape {d:?}, expected [n, c, {h}, {w}]"),
    }
}

/// Convolution big -> small (`x [n, c_big, big_h, big_w]`, `w [c_small, c_big, kh, kw]`).
#[derive(Clone, Copy, Debug)]
pub struct Conv2dOp(pub ConvGeometry);

/// Transposed convolution small -> big (`x [n, c_small, small_h, small_w]`,
/// `w [c_small, c_big, kh, kw]`).
#[derive(Clone, Copy, Debug)]
pub struct ConvTranspose2dOp(pub ConvGeometry);

/// Weight gradient (`big [n, c_big, big_h, big_w]`, `small [n, c_small, small_h, small_w]`)
/// -> `[c_small, c_big, kh, kw]`.
#[derive(Clone, Copy, Debug)]
pub struct WeightGradOp(pub ConvGeometry);

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "membrane-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.0;
        let (n, cb) = map_dims(l1, g.big_h, g.big_w, self.name())?;
        let (cs, cbw) = weight_dims(g, l2, self.name())?;
        if cb != cbw {
            candle_core::bail!(
                "{}: input has {cb} channels, weight expects {cbw}",
                self.name()
            )
        }
        let x = f32_slice(s1, l1, self.name())?;
        let w = f32_slice(s2, l2, self.name())?;
        let mut out = vec![0.0f32; n * cs * g.small_len()];
        let mut cols = vec![0.0f32; g.col_rows(cb) * g.small_len()];
        kernels::conv_forward(g, cb, cs, x, w, &mut out, &mut cols);
        Ok((
            CpuStorage::F32(out),
            Shape::from((n, cs, g.small_h, g.small_w)),
        ))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let dx = grad.apply_op2_no_bwd(w, &ConvTranspose2dOp(self.0))?;
        let dw = x.apply_op2_no_bwd(&grad, &WeightGradOp(self.0))?;
        Ok((Some(dx), Some(dw)))
    }
}

impl CustomOp2 for ConvTranspose2dOp {
    fn name(&self) -> &'static str {
        "membrane-conv-transpose2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.0;
        let (n, cs) = map_dims(l1, g.small_h, g.small_w, self.name())?;
        let (csw, cb) = weight_dims(g, l2, self.name())?;
        if cs != csw {
            candle_core::bail!(
                "{}: input has {cs} channels, weight expects {csw}",
                self.name()
            )
        }
        let x = f32_slice(s1, l1, self.name())?;
        let w = f32_slice(s2, l2, self.name())?;
        let mut out = vec![0.0f32; n * cb * g.big_len()];
        let mut cols = vec![0.0f32; g.col_rows(cb) * g.small_len()];
        kernels::conv_transpose_forward(g, cb, cs, x, w, &mut out, &mut cols);
        Ok((CpuStorage::F32(out), Shape::from((n, cb, g.big_h, g.big_w))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let dx = grad.apply_op2_no_bwd(w, &Conv2dOp(self.0))?;
        let dw = grad.apply_op2_no_bwd(x, &WeightGradOp(self.0))?;
        Ok((Some(dx), Some(dw)))
    }
}

impl CustomOp2 for WeightGradOp {
    fn name(&self) -> &'static str {
        "membrane-conv-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.0;
        let (n, cb) = map_dims(l1, g.big_h, g.big_w, self.name())?;
        let (ns, cs) = map_dims(l2, g.small_h, g.small_w, self.name())?;
        if n != ns {
            candle_core::bail!("{}: batch {n} against {ns}", self.name())
        }
        let big = f32_slice(s1, l1, self.name())?;
        let small = f32_slice(s2, l2, self.name())?;
        let mut dw = vec![0.0f32; cs * g.col_rows(cb)];
        let mut cols = vec![0.0f32; g.col_rows(cb) * g.small_len()];
        kernels::weight_grad(g, cb, cs, big, small, &mut dw, &mut cols);
        Ok((
            CpuStorage::F32(dw),
            Shape::from((cs, cb, g.kernel_h, g.kernel_w)),
        ))
    }
}

/// Convolution big -> small: our kernels on the CPU, candle's elsewhere.
pub fn conv2d(x: &Tensor, w: &Tensor, g: &ConvGeometry) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() {
        x.contiguous()?.apply_op2(&w.contiguous()?, Conv2dOp(*g))
    } else {
        candle_conv2d(x, w, g)
    }
}

/// Transposed convolution small -> big: our kernels on the CPU, candle's elsewhere.
pub fn conv_transpose2d(x: &Tensor, w: &Tensor, g: &ConvGeometry) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() {
        x.contiguous()?
            .apply_op2(&w.contiguous()?, ConvTranspose2dOp(*g))
    } else {
        candle_conv_transpose2d(x, w, g)
    }
}

/// Pads (or crops) `len` to `[before .. before + len + after]` along `dim`, `after` possibly
/// negative.
fn pad_or_crop(x: &Tensor, dim: usize, before: usize, after: isize) -> candle_core::Result<Tensor> {
    let x = x.pad_with_zeros(dim, before, after.max(0) as usize)?;
    if after < 0 {
        let len = x.dim(dim)? - after.unsigned_abs();
        x.narrow(dim, 0, len)
    } else {
        Ok(x)
    }
}

/// The same convolution with candle's kernels: explicit (asymmetric) zero padding, then an
/// unpadded candle `conv2d` (square strides only).
pub fn candle_conv2d(x: &Tensor, w: &Tensor, g: &ConvGeometry) -> candle_core::Result<Tensor> {
    if g.stride_h != g.stride_w {
        candle_core::bail!(
            "candle's conv2d has one stride, geometry has {:?}",
            (g.stride_h, g.stride_w)
        )
    }
    let reach_h = (g.small_h - 1) * g.stride_h + g.kernel_h;
    let reach_w = (g.small_w - 1) * g.stride_w + g.kernel_w;
    let after_h = reach_h as isize - (g.big_h + g.pad_top) as isize;
    let after_w = reach_w as isize - (g.big_w + g.pad_left) as isize;
    let x = pad_or_crop(x, 2, g.pad_top, after_h)?;
    let x = pad_or_crop(&x, 3, g.pad_left, after_w)?;
    x.conv2d(w, 0, g.stride_h, 1, 1)
}

/// The same transposed convolution with candle's kernels: an unpadded candle
/// `conv_transpose2d`, then cropping the leading padding and padding or cropping the end to the
/// big size (per axis, so the rows' and the columns' output padding may differ).
pub fn candle_conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    g: &ConvGeometry,
) -> candle_core::Result<Tensor> {
    if g.stride_h != g.stride_w {
        candle_core::bail!(
            "candle's conv_transpose2d has one stride, geometry has {:?}",
            (g.stride_h, g.stride_w)
        )
    }
    let full = x.conv_transpose2d(w, 0, 0, g.stride_h, 1)?;
    let (full_h, full_w) = (full.dim(2)?, full.dim(3)?);
    let full = full.narrow(2, g.pad_top, full_h - g.pad_top)?;
    let full = full.narrow(3, g.pad_left, full_w - g.pad_left)?;
    let after_h = g.big_h as isize - (full_h - g.pad_top) as isize;
    let after_w = g.big_w as isize - (full_w - g.pad_left) as isize;
    let full = pad_or_crop(&full, 2, 0, after_h)?;
    pad_or_crop(&full, 3, 0, after_w)
}
