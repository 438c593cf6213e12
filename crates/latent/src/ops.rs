//! The convolution layers as candle custom ops with their own backward.
//!
//! On the CPU, [`conv2d`] and [`conv_transpose2d`] run the im2col + GEMM kernels of
//! [`crate::kernels`] through candle's [`CustomOp2`] interface; their backward passes are the
//! same kernels (the input gradient of one layer is the forward of the other, the weight
//! gradient is [`crate::kernels::weight_grad_batched`]). On any other device they fall back to
//! candle's own kernels with explicit padding and cropping ([`candle_conv2d`],
//! [`candle_conv_transpose2d`]), which are also the reference the tests compare against.
//!
//! For training, [`conv_bn_relu`] (convolution + batch norm + ReLU) and [`batch_norm_relu`]
//! (batch norm + ReLU) are single ops with their own backward on plain slices: candle's
//! training-mode batch norm is about ten full-size tensor ops, each with a gradient that its
//! gradient store allocates, zeroes and adds, which cost more than the convolutions themselves
//! on these small maps (see docs/learning.md). In evaluation mode they are candle's ops.

use std::cell::RefCell;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor};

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

/// `max(0, gamma (x - mean) / std + beta)` (without the `max` unless `relu`) of `x [n, c, px]`.
fn bn_relu_forward(
    x: &[f32],
    c: usize,
    px: usize,
    stats: &BatchStats,
    gamma: &[f32],
    beta: &[f32],
    relu: bool,
) -> Vec<f32> {
    let mut y = vec![0.0f32; x.len()];
    for (b, (xs, ys)) in x.chunks_exact(px).zip(y.chunks_exact_mut(px)).enumerate() {
        let ch = b % c;
        let (m, s, gm, bt) = (stats.mean[ch], stats.inv_std[ch], gamma[ch], beta[ch]);
        for (o, &v) in ys.iter_mut().zip(xs) {
            let pre = (v - m) * s * gm + bt;
            *o = if relu { pre.max(0.0) } else { pre };
        }
    }
    y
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

impl CustomOp3 for BatchNormReluOp {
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
        let y = bn_relu_forward(x, c, px, &stats, gamma, beta, self.relu);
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

/// The backward of the training-mode batch norm (+ ReLU) of `bn`'s statistics and parameters
/// on `x [n, c, px]` with output gradient `dy`: writes `[dx | dgamma | dbeta]` into `g`
/// (`x.len() + 2 c` long).
fn bn_relu_backward(
    x: &[f32],
    dy: &[f32],
    (n, c, px): (usize, usize, usize),
    bn: &BatchNormReluBwdOp,
    g: &mut [f32],
) {
    let st = &bn.stats;
    // The gradient after the ReLU (the ReLU passes where its input is >= 0, as candle's),
    // with the per-channel sums of it and of it times the normalised input.
    let (gx, gp) = g.split_at_mut(x.len());
    let (sum_g, sum_gx) = (&mut vec![0.0f64; c], &mut vec![0.0f64; c]);
    for (b, ((xs, ds), gs)) in x
        .chunks_exact(px)
        .zip(dy.chunks_exact(px))
        .zip(gx.chunks_exact_mut(px))
        .enumerate()
    {
        let ch = b % c;
        let (m, s, gm, bt) = (st.mean[ch], st.inv_std[ch], bn.gamma[ch], bn.beta[ch]);
        for ((o, &v), &d) in gs.iter_mut().zip(xs).zip(ds) {
            let pre = (v - m) * s * gm + bt;
            *o = if !bn.relu || pre >= 0.0 { d } else { 0.0 };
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
        let scale = bn.gamma[ch] * s;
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
        let mut g = vec![0.0f32; x.len() + 2 * c];
        bn_relu_backward(x, dy, (n, c, px), self, &mut g);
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
    update_running(bn, &st, count, x.device())?;
    Ok(y)
}

/// candle's update of `bn`'s running averages from one batch of `count` values per channel:
/// `running = (1 - momentum) running + momentum batch`, the variance's batch term unbiased
/// (`count / (count - 1)`).
fn update_running(
    bn: &candle_nn::BatchNorm,
    stats: &BatchStats,
    count: usize,
    device: &candle_core::Device,
) -> candle_core::Result<()> {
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
        candle_core::Var::from_tensor(running)?.set(&Tensor::from_vec(new, batch.len(), device)?)
    };
    update(bn.running_mean(), &stats.mean, momentum)?;
    update(bn.running_var(), &stats.var, unbias)
}

/// What [`ConvBnReluOp`]'s forward keeps for its backward: the convolution's output and the
/// batch statistics.
#[derive(Debug, Default)]
struct ConvBnSaved {
    pre: Vec<f32>,
    stats: BatchStats,
}

/// A convolution (or a transposed one) followed by a training-mode batch norm and an optional
/// ReLU, as one op: `x`, the weight, `[gamma | beta]`. The convolution's output never becomes
/// a tensor of candle's graph, so neither it nor its gradient is allocated, zeroed and summed
/// there.
#[derive(Clone, Debug)]
struct ConvBnReluOp {
    geometry: ConvGeometry,
    transposed: bool,
    eps: f64,
    relu: bool,
    saved: std::sync::Arc<std::sync::Mutex<ConvBnSaved>>,
}

/// Backward of [`ConvBnReluOp`] (`x`, the weight, the output gradient) ->
/// `[dx (when wanted) | dweight | dgamma | dbeta]` flattened into one vector.
#[derive(Clone, Debug)]
struct ConvBnReluBwdOp {
    geometry: ConvGeometry,
    transposed: bool,
    want_dx: bool,
    bn: BatchNormReluBwdOp,
    saved: std::sync::Arc<std::sync::Mutex<ConvBnSaved>>,
}

fn poisoned() -> candle_core::Error {
    candle_core::Error::Msg("saved activations lock poisoned".into())
}

/// Checks `x` and the weight of a [`ConvBnReluOp`]; returns `(n, c_out, c_big, c_small)`.
fn conv_bn_dims(
    g: &ConvGeometry,
    transposed: bool,
    l1: &Layout,
    l2: &Layout,
    what: &str,
) -> candle_core::Result<[usize; 4]> {
    let (cs, cb) = weight_dims(g, l2, what)?;
    let (n, cin) = if transposed {
        map_dims(l1, g.small_h, g.small_w, what)?
    } else {
        map_dims(l1, g.big_h, g.big_w, what)?
    };
    let (want, cout) = if transposed { (cs, cb) } else { (cb, cs) };
    if cin != want {
        candle_core::bail!("{what}: input has {cin} channels, weight expects {want}")
    }
    Ok([n, cout, cb, cs])
}

impl CustomOp3 for ConvBnReluOp {
    fn name(&self) -> &'static str {
        "membrane-conv-batch-norm-relu"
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
        let g = &self.geometry;
        let [n, cout, cb, cs] = conv_bn_dims(g, self.transposed, l1, l2, self.name())?;
        let x = f32_slice(s1, l1, self.name())?;
        let w = f32_slice(s2, l2, self.name())?;
        let gb = f32_slice(s3, l3, self.name())?;
        if gb.len() != 2 * cout {
            candle_core::bail!(
                "{}: {cout} channels, {} batch-norm parameters",
                self.name(),
                gb.len()
            )
        }
        let (out_h, out_w) = if self.transposed {
            (g.big_h, g.big_w)
        } else {
            (g.small_h, g.small_w)
        };
        let px = out_h * out_w;
        let mut pre = vec![0.0f32; n * cout * px];
        with_scratch(|s| {
            if self.transposed {
                kernels::conv_transpose_forward_batched(g, cb, cs, x, w, &mut pre, s)
            } else {
                kernels::conv_forward_batched(g, cb, cs, x, w, &mut pre, s)
            }
        });
        let stats = batch_stats(&pre, n, cout, px, self.eps);
        let (gamma, beta) = gb.split_at(cout);
        let y = bn_relu_forward(&pre, cout, px, &stats, gamma, beta, self.relu);
        *self.saved.lock().map_err(|_| poisoned())? = ConvBnSaved { pre, stats };
        Ok((CpuStorage::F32(y), Shape::from((n, cout, out_h, out_w))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        gb: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let gb_v = gb.to_vec1::<f32>()?;
        let c = gb_v.len() / 2;
        let stats = self.saved.lock().map_err(|_| poisoned())?.stats.clone();
        let want_dx = x.track_op();
        let op = ConvBnReluBwdOp {
            geometry: self.geometry,
            transposed: self.transposed,
            want_dx,
            bn: BatchNormReluBwdOp {
                relu: self.relu,
                stats,
                gamma: gb_v[..c].to_vec(),
                beta: gb_v[c..].to_vec(),
            },
            saved: self.saved.clone(),
        };
        let packed = x.apply_op3_no_bwd(w, &grad.contiguous()?, &op)?;
        let (nx, nw) = (x.elem_count(), w.elem_count());
        let at = if want_dx { nx } else { 0 };
        let dx = if want_dx {
            Some(packed.narrow(0, 0, nx)?.reshape(x.shape())?)
        } else {
            None
        };
        let dw = packed.narrow(0, at, nw)?.reshape(w.shape())?;
        let dgb = packed.narrow(0, at + nw, 2 * c)?;
        Ok((dx, Some(dw), Some(dgb)))
    }
}

impl CustomOp3 for ConvBnReluBwdOp {
    fn name(&self) -> &'static str {
        "membrane-conv-batch-norm-relu-bwd"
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
        let g = &self.geometry;
        let [n, cout, cb, cs] = conv_bn_dims(g, self.transposed, l1, l2, self.name())?;
        let x = f32_slice(s1, l1, self.name())?;
        let w = f32_slice(s2, l2, self.name())?;
        let dy = f32_slice(s3, l3, self.name())?;
        let saved = self.saved.lock().map_err(|_| poisoned())?;
        if saved.pre.len() != dy.len() || self.bn.gamma.len() != cout {
            candle_core::bail!("{}: shapes disagree with the forward pass", self.name())
        }
        let px = dy.len() / (n * cout).max(1);
        let mut dpre = vec![0.0f32; dy.len() + 2 * cout];
        bn_relu_backward(&saved.pre, dy, (n, cout, px), &self.bn, &mut dpre);
        drop(saved);
        let (dpre, dgb) = dpre.split_at(dy.len());
        let nx = if self.want_dx { x.len() } else { 0 };
        let mut out = vec![0.0f32; nx + w.len() + 2 * cout];
        let (dx, rest) = out.split_at_mut(nx);
        let (dw, out_gb) = rest.split_at_mut(w.len());
        out_gb.copy_from_slice(dgb);
        with_scratch(|s| {
            if self.transposed {
                // x is the small map, the output the big one.
                if self.want_dx {
                    kernels::conv_forward_batched(g, cb, cs, dpre, w, dx, s);
                }
                kernels::weight_grad_batched(g, cb, cs, dpre, x, dw, s);
            } else {
                if self.want_dx {
                    kernels::conv_transpose_forward_batched(g, cb, cs, dpre, w, dx, s);
                }
                kernels::weight_grad_batched(g, cb, cs, x, dpre, dw, s);
            }
        });
        Ok((CpuStorage::F32(out), Shape::from(nx + w.len() + 2 * cout)))
    }
}

/// Convolution `w` of geometry `g` (transposed if `transposed`), then batch norm `bn`, then a
/// ReLU if `relu`: in training mode on the CPU one fused op with its own backward (the running
/// averages updated as candle's [`candle_nn::BatchNorm`] updates them); otherwise [`conv2d`] or
/// [`conv_transpose2d`] and [`batch_norm_relu`].
pub fn conv_bn_relu(
    x: &Tensor,
    w: &Tensor,
    g: &ConvGeometry,
    transposed: bool,
    bn: &candle_nn::BatchNorm,
    train: bool,
    relu: bool,
) -> candle_core::Result<Tensor> {
    let fused = train && x.device().is_cpu() && x.dtype() == candle_core::DType::F32;
    let Some((gamma, beta)) = bn.weight_and_bias().filter(|_| fused) else {
        let y = if transposed {
            conv_transpose2d(x, w, g)?
        } else {
            conv2d(x, w, g)?
        };
        return batch_norm_relu(&y, bn, train, relu);
    };
    let (n, px) = if transposed {
        (x.dim(0)?, g.big_len())
    } else {
        (x.dim(0)?, g.small_len())
    };
    let count = n * px;
    if count < 2 {
        candle_core::bail!("batch norm in training mode needs two values per channel, got {count}")
    }
    let saved = std::sync::Arc::new(std::sync::Mutex::new(ConvBnSaved::default()));
    let op = ConvBnReluOp {
        geometry: *g,
        transposed,
        eps: bn.eps(),
        relu,
        saved: saved.clone(),
    };
    let gb = Tensor::cat(&[gamma, beta], 0)?;
    let y = x.contiguous()?.apply_op3(&w.contiguous()?, &gb, op)?;
    let saved = saved.lock().map_err(|_| poisoned())?;
    update_running(bn, &saved.stats, count, x.device())?;
    Ok(y)
}
