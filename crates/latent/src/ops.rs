//! The convolution layers as candle custom ops with their own backward.
//!
//! On the CPU, [`conv2d`] and [`conv_transpose2d`] run the im2col + GEMM kernels of
//! [`crate::kernels`] through candle's [`CustomOp2`] interface; their backward passes are the
//! same kernels (the input gradient of one layer is the forward of the other, the weight
//! gradient is [`crate::kernels::weight_grad`]). On any other device they fall back to candle's
//! own kernels with explicit padding and cropping ([`candle_conv2d`],
//! [`candle_conv_transpose2d`]), which are also the reference the tests compare against.

use std::cell::RefCell;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

use crate::kernels::{self, ConvGeometry, Scratch};

thread_local! {
    /// The kernels' column buffers, reused across layers and steps (a training step would
    /// otherwise allocate and zero megabytes of them per layer).
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::new());
}

fn with_scratch<T>(f: impl FnOnce(&mut Scratch) -> T) -> T {
    SCRATCH.with(|s| f(&mut s.borrow_mut()))
}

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
        with_scratch(|s| kernels::conv_forward_batched(g, cb, cs, x, w, &mut out, s));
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
        // The encoder's input needs no gradient: skip the largest transposed convolution.
        let dx = if x.track_op() {
            Some(grad.apply_op2_no_bwd(w, &ConvTranspose2dOp(self.0))?)
        } else {
            None
        };
        let dw = x.apply_op2_no_bwd(&grad, &WeightGradOp(self.0))?;
        Ok((dx, Some(dw)))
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
        with_scratch(|s| kernels::conv_transpose_forward_batched(g, cb, cs, x, w, &mut out, s));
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
        let dx = if x.track_op() {
            Some(grad.apply_op2_no_bwd(w, &Conv2dOp(self.0))?)
        } else {
            None
        };
        let dw = grad.apply_op2_no_bwd(x, &WeightGradOp(self.0))?;
        Ok((dx, Some(dw)))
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
        with_scratch(|s| kernels::weight_grad_batched(g, cb, cs, big, small, &mut dw, s));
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

/// Per-channel statistics of one training-mode batch norm: the batch mean, the biased batch
/// variance, and `1 / sqrt(var + eps)`.
#[derive(Clone, Debug, Default)]
struct BatchStats {
    mean: Vec<f32>,
    var: Vec<f32>,
    inv_std: Vec<f32>,
}

/// Checks `x [n, c, ...]`; returns `(n, c, pixels per channel)`.
fn channel_dims(l: &Layout, what: &str) -> candle_core::Result<(usize, usize, usize)> {
    match l.dims() {
        &[n, c, ref rest @ ..] if n > 0 && c > 0 => Ok((n, c, rest.iter().product())),
        d => candle_core::bail!("{what}: expected [n, c, ...], got {d:?}"),
    }
}

/// Sum of `v` over eight lanes (so it vectorises), in a fixed order.
fn lane_sum(v: &[f32], f: impl Fn(f32) -> f32) -> f64 {
    let mut acc = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().map(|&x| f(x)).sum();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += f(x);
        }
    }
    acc.iter().map(|&a| f64::from(a)).sum::<f64>() + f64::from(tail)
}

/// The batch statistics of `x [n, c, px]` (two passes: the mean, then the squared
/// deviations from it).
fn batch_stats(x: &[f32], n: usize, c: usize, px: usize, eps: f64) -> BatchStats {
    let count = (n * px) as f64;
    let mut stats = BatchStats::default();
    for ch in 0..c {
        let planes = || (0..n).map(move |b| &x[(b * c + ch) * px..(b * c + ch + 1) * px]);
        let mean = planes().map(|p| lane_sum(p, |v| v)).sum::<f64>() / count;
        let m = mean as f32;
        let var = planes()
            .map(|p| lane_sum(p, |v| (v - m) * (v - m)))
            .sum::<f64>()
            / count;
        stats.mean.push(m);
        stats.var.push(var as f32);
        stats.inv_std.push((1.0 / (var + eps).sqrt()) as f32);
    }
    stats
}

/// Training-mode batch norm with an optional ReLU after it, in one pass over the data:
/// `x [n, c, ...]`, `gamma [c]`, `beta [c]`. The batch statistics it used are left in `stats`
/// (for the running averages and for the backward pass).
#[derive(Clone, Debug)]
struct BatchNormReluOp {
    eps: f64,
    relu: bool,
    stats: std::sync::Arc<std::sync::Mutex<BatchStats>>,
}

/// Backward of [`BatchNormReluOp`] (`x`, the output gradient) -> `[dx | dgamma | dbeta]`
/// flattened into one vector.
#[derive(Clone, Debug)]
struct BatchNormReluBwdOp {
    relu: bool,
    stats: BatchStats,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl candle_core::CustomOp3 for BatchNormReluOp {
    fn name(&self) -> &'static str {
        "membrane-batch-norm-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, c, px) = channel_dims(l1, self.name())?;
        let x = f32_slice(s1, l1, self.name())?;
        let gamma = f32_slice(s2, l2, self.name())?;
        let beta = f32_slice(s3, l3, self.name())?;
        if gamma.len() != c || beta.len() != c {
            candle_core::bail!(
                "{}: {c} channels, gamma {} and beta {}",
                self.name(),
                gamma.len(),
                beta.len()
            )
        }
        let stats = batch_stats(x, n, c, px, self.eps);
        let mut y = vec![0.0f32; x.len()];
        for (b, (xs, ys)) in x.chunks_exact(px).zip(y.chunks_exact_mut(px)).enumerate() {
            let ch = b % c;
            let (m, s, gm, bt) = (stats.mean[ch], stats.inv_std[ch], gamma[ch], beta[ch]);
            for (o, &v) in ys.iter_mut().zip(xs) {
                let pre = (v - m) * s * gm + bt;
                *o = if self.relu { pre.max(0.0) } else { pre };
            }
        }
        *self
            .stats
            .lock()
            .map_err(|_| candle_core::Error::Msg("batch-norm statistics lock poisoned".into()))? =
            stats;
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let stats = self
            .stats
            .lock()
            .map_err(|_| candle_core::Error::Msg("batch-norm statistics lock poisoned".into()))?
            .clone();
        let c = gamma.elem_count();
        let op = BatchNormReluBwdOp {
            relu: self.relu,
            stats,
            gamma: gamma.to_vec1()?,
            beta: beta.to_vec1()?,
        };
        let packed = x.apply_op2_no_bwd(&grad.contiguous()?, &op)?;
        let len = x.elem_count();
        let dx = packed.narrow(0, 0, len)?.reshape(x.shape())?;
        let dgamma = packed.narrow(0, len, c)?;
        let dbeta = packed.narrow(0, len + c, c)?;
        Ok((Some(dx), Some(dgamma), Some(dbeta)))
    }
}

impl CustomOp2 for BatchNormReluBwdOp {
    fn name(&self) -> &'static str {
        "membrane-batch-norm-relu-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, c, px) = channel_dims(l1, self.name())?;
        if l2.dims() != l1.dims() || self.gamma.len() != c || self.stats.mean.len() != c {
            candle_core::bail!("{}: shapes disagree", self.name())
        }
        let x = f32_slice(s1, l1, self.name())?;
        let dy = f32_slice(s2, l2, self.name())?;
        let st = &self.stats;
        // The gradient after the ReLU (the ReLU passes where its input is >= 0, as candle's),
        // with the per-channel sums of it and of it times the normalised input.
        let mut g = vec![0.0f32; x.len() + 2 * c];
        let (gx, gp) = g.split_at_mut(x.len());
        let (sum_g, sum_gx) = (&mut vec![0.0f64; c], &mut vec![0.0f64; c]);
        for (b, ((xs, ds), gs)) in x
            .chunks_exact(px)
            .zip(dy.chunks_exact(px))
            .zip(gx.chunks_exact_mut(px))
            .enumerate()
        {
            let ch = b % c;
            let (m, s, gm, bt) = (st.mean[ch], st.inv_std[ch], self.gamma[ch], self.beta[ch]);
            for ((o, &v), &d) in gs.iter_mut().zip(xs).zip(ds) {
                let pre = (v - m) * s * gm + bt;
                *o = if !self.relu || pre >= 0.0 { d } else { 0.0 };
            }
            sum_g[ch] += lane_sum(gs, |v| v);
            let mut acc = [0.0f32; 8];
            let (head, tail) = gs.split_at(gs.len() - gs.len() % 8);
            let (xh, xt) = xs.split_at(head.len());
            for (gc, xc) in head.chunks_exact(8).zip(xh.chunks_exact(8)) {
                for ((a, &gv), &xv) in acc.iter_mut().zip(gc).zip(xc) {
                    *a += gv * ((xv - m) * s);
                }
            }
            let rest: f32 = tail
                .iter()
                .zip(xt)
                .map(|(&gv, &xv)| gv * ((xv - m) * s))
                .sum();
            sum_gx[ch] += acc.iter().map(|&a| f64::from(a)).sum::<f64>() + f64::from(rest);
        }
        let count = (n * px) as f32;
        for (b, (xs, gs)) in x.chunks_exact(px).zip(gx.chunks_exact_mut(px)).enumerate() {
            let ch = b % c;
            let (m, s) = (st.mean[ch], st.inv_std[ch]);
            let scale = self.gamma[ch] * s;
            let mg = sum_g[ch] as f32 / count;
            let mgx = sum_gx[ch] as f32 / count;
            for (o, &v) in gs.iter_mut().zip(xs) {
                *o = scale * (*o - mg - (v - m) * s * mgx);
            }
        }
        for ch in 0..c {
            gp[ch] = sum_gx[ch] as f32;
            gp[c + ch] = sum_g[ch] as f32;
        }
        Ok((CpuStorage::F32(g), Shape::from(x.len() + 2 * c)))
    }
}

/// Batch norm `bn` (with a ReLU after it if `relu`) on `x [n, c, ...]`: in training mode on
/// the CPU one fused op with its own backward (and the running averages updated as candle's
/// [`candle_nn::BatchNorm`] updates them); otherwise candle's batch norm (and ReLU).
pub fn batch_norm_relu(
    x: &Tensor,
    bn: &candle_nn::BatchNorm,
    train: bool,
    relu: bool,
) -> candle_core::Result<Tensor> {
    use candle_core::ModuleT;
    let fused = train && x.device().is_cpu() && x.dtype() == candle_core::DType::F32;
    let Some((gamma, beta)) = bn.weight_and_bias().filter(|_| fused) else {
        let y = bn.forward_t(x, train)?;
        return if relu { y.relu() } else { Ok(y) };
    };
    let c = x.dim(1)?;
    let count = x.elem_count() / c.max(1);
    if count < 2 {
        candle_core::bail!("batch norm in training mode needs two values per channel, got {count}")
    }
    let stats = std::sync::Arc::new(std::sync::Mutex::new(BatchStats::default()));
    let op = BatchNormReluOp {
        eps: bn.eps(),
        relu,
        stats: stats.clone(),
    };
    let y = x.contiguous()?.apply_op3(gamma, beta, op)?;
    let st = stats
        .lock()
        .map_err(|_| candle_core::Error::Msg("batch-norm statistics lock poisoned".into()))?;
    // candle's update: running = (1 - momentum) running + momentum batch, the variance's
    // batch term unbiased (count / (count - 1)).
    let momentum = bn.momentum();
    let unbias = momentum * count as f64 / (count as f64 - 1.0);
    let update = |running: &Tensor, batch: &[f32], w: f64| -> candle_core::Result<()> {
        let old = running.to_vec1::<f32>()?;
        let keep = (1.0 - momentum) as f32;
        let new: Vec<f32> = old
            .iter()
            .zip(batch)
            .map(|(&r, &b)| r * keep + b * w as f32)
            .collect();
        candle_core::Var::from_tensor(running)?.set(&Tensor::from_vec(new, c, x.device())?)
    };
    update(bn.running_mean(), &st.mean, momentum)?;
    update(bn.running_var(), &st.var, unbias)?;
    Ok(y)
}
