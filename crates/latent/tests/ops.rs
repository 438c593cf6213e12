//! The custom convolution ops against candle's kernels and against finite differences, on
//! small non-square maps with strides 1 and 2 (where candle 0.11.1's own padded stride-2 conv2d
//! backward fails).

use anyhow::Result;
use candle_core::{Device, Tensor, Var};
use membrane_latent::kernels::ConvGeometry;
use membrane_latent::ops;

fn seeded(shape: &[usize], seed: u64) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let mut s = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    let v: Vec<f32> = (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect();
    Ok(Tensor::from_vec(v, shape, &Device::Cpu)?)
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> Result<f32> {
    Ok((a - b)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?)
}

/// Geometries: (big h, big w, kernel, stride, pad).
const CASES: [(usize, usize, usize, usize, usize); 4] = [
    (7, 5, 5, 2, 2),
    (5, 8, 3, 1, 1),
    (6, 9, 5, 2, 2),
    (4, 7, 3, 2, 0),
];

#[test]
fn forward_and_gradients_match_candle() -> Result<()> {
    for (i, &(bh, bw, k, s, p)) in CASES.iter().enumerate() {
        let g = ConvGeometry::conv(bh, bw, k, s, p)?;
        let (n, cb, cs) = (2, 3, 4);
        let big = Var::from_tensor(&seeded(&[n, cb, bh, bw], 10 + i as u64)?)?;
        let small = Var::from_tensor(&seeded(&[n, cs, g.small_h, g.small_w], 20 + i as u64)?)?;
        let w = Var::from_tensor(&seeded(&[cs, cb, k, k], 30 + i as u64)?)?;
        let r_small = seeded(&[n, cs, g.small_h, g.small_w], 40 + i as u64)?;
        let r_big = seeded(&[n, cb, bh, bw], 50 + i as u64)?;

        // Convolution.
        let ours = ops::conv2d(&big, &w, &g)?;
        let theirs = ops::candle_conv2d(&big, &w, &g)?;
        assert_eq!(ours.dims(), theirs.dims());
        assert!(max_abs_diff(&ours, &theirs)? < 1e-5, "conv forward {g:?}");
        let go = (ours * &r_small)?.sum_all()?.backward()?;
        let gt = (theirs * &r_small)?.sum_all()?.backward()?;
        for (what, v) in [("input", &big), ("weight", &w)] {
            let (a, b) = (go.get(v).unwrap(), gt.get(v).unwrap());
            assert!(max_abs_diff(a, b)? < 1e-4, "conv {what} gradient {g:?}");
        }

        // Transposed convolution.
        let ours = ops::conv_transpose2d(&small, &w, &g)?;
        let theirs = ops::candle_conv_transpose2d(&small, &w, &g)?;
        assert_eq!(ours.dims(), &[n, cb, bh, bw]);
        assert_eq!(ours.dims(), theirs.dims());
        assert!(max_abs_diff(&ours, &theirs)? < 1e-5, "tconv forward {g:?}");
        let go = (ours * &r_big)?.sum_all()?.backward()?;
        let gt = (theirs * &r_big)?.sum_all()?.backward()?;
        for (what, v) in [("input", &small), ("weight", &w)] {
            let (a, b) = (go.get(v).unwrap(), gt.get(v).unwrap());
            assert!(max_abs_diff(a, b)? < 1e-4, "tconv {what} gradient {g:?}");
        }
    }
    Ok(())
}

/// Central differences of `loss` against the autograd gradient of `v`, on a few entries.
fn check_fd(v: &Var, grad: &Tensor, loss: &dyn Fn() -> Result<f64>) -> Result<()> {
    let base = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
    let grad = grad.flatten_all()?.to_vec1::<f32>()?;
    let shape = v.dims().to_vec();
    let h = 1e-2f32;
    for idx in (0..base.len()).step_by((base.len() / 7).max(1)) {
        let mut plus = base.clone();
        plus[idx] += h;
        v.set(&Tensor::from_vec(plus, shape.as_slice(), &Device::Cpu)?)?;
        let lp = loss()?;
        let mut minus = base.clone();
        minus[idx] -= h;
        v.set(&Tensor::from_vec(minus, shape.as_slice(), &Device::Cpu)?)?;
        let lm = loss()?;
        v.set(&Tensor::from_vec(
            base.clone(),
            shape.as_slice(),
            &Device::Cpu,
        )?)?;
        let fd = (lp - lm) / (2.0 * f64::from(h));
        let ad = f64::from(grad[idx]);
        assert!(
            (fd - ad).abs() < 2e-3 * (1.0 + ad.abs()),
            "entry {idx}: finite difference {fd} vs autograd {ad}"
        );
    }
    Ok(())
}

#[test]
fn gradients_match_finite_differences() -> Result<()> {
    // Asymmetric padding on a non-square map: pad top 1, left 2.
    let g = ConvGeometry {
        pad_top: 1,
        pad_left: 2,
        ..ConvGeometry::conv(7, 10, 5, 2, 2)?
    };
    g.validate()?;
    let (n, cb, cs) = (2, 2, 3);
    let big = Var::from_tensor(&seeded(&[n, cb, g.big_h, g.big_w], 1)?)?;
    let small = Var::from_tensor(&seeded(&[n, cs, g.small_h, g.small_w], 2)?)?;
    let w = Var::from_tensor(&seeded(&[cs, cb, 5, 5], 3)?)?;
    let r_small = seeded(&[n, cs, g.small_h, g.small_w], 4)?;
    let r_big = seeded(&[n, cb, g.big_h, g.big_w], 5)?;
    // A non-linear loss so the gradient depends on the point.
    let conv_loss =
        || -> Result<Tensor> { Ok((ops::conv2d(&big, &w, &g)? * &r_small)?.sqr()?.sum_all()?) };
    let tconv_loss = || -> Result<Tensor> {
        Ok((ops::conv_transpose2d(&small, &w, &g)? * &r_big)?
            .sqr()?
            .sum_all()?)
    };
    let grads = conv_loss()?.backward()?;
    let scalar = |t: Tensor| -> Result<f64> { Ok(f64::from(t.to_scalar::<f32>()?)) };
    check_fd(&big, grads.get(&big).unwrap(), &|| scalar(conv_loss()?))?;
    check_fd(&w, grads.get(&w).unwrap(), &|| scalar(conv_loss()?))?;
    let grads = tconv_loss()?.backward()?;
    check_fd(
        &small,
        grads.get(&small).unwrap(),
        &|| scalar(tconv_loss()?),
    )?;
    check_fd(&w, grads.get(&w).unwrap(), &|| scalar(tconv_loss()?))?;
    Ok(())
}

#[test]
fn wrong_shapes_are_errors() -> Result<()> {
    let g = ConvGeometry::conv(7, 5, 5, 2, 2)?;
    let x = seeded(&[1, 3, 7, 6], 1)?;
    let w = seeded(&[4, 3, 5, 5], 2)?;
    assert!(ops::conv2d(&x, &w, &g).is_err());
    let x = seeded(&[1, 2, 7, 5], 1)?;
    assert!(ops::conv2d(&x, &w, &g).is_err());
    Ok(())
}

/// A batch norm over `c` channels with seeded gamma and beta (as variables), its running
/// statistics at their identity.
fn seeded_bn(c: usize, seed: u64) -> Result<(candle_nn::BatchNorm, Var, Var)> {
    let gamma = Var::from_tensor(&seeded(&[c], seed)?.affine(0.5, 1.0)?)?;
    let beta = Var::from_tensor(&(seeded(&[c], seed + 1)? * 0.3)?)?;
    let bn = candle_nn::BatchNorm::new(
        c,
        Tensor::zeros(c, candle_core::DType::F32, &Device::Cpu)?,
        Tensor::ones(c, candle_core::DType::F32, &Device::Cpu)?,
        gamma.as_tensor().clone(),
        beta.as_tensor().clone(),
        1e-5,
    )?;
    Ok((bn, gamma, beta))
}

#[test]
fn fused_batch_norm_relu_matches_candle() -> Result<()> {
    use candle_core::ModuleT;
    for (shape, relu) in [
        ([3, 4, 5, 6], true),
        ([2, 3, 7, 1], false),
        ([5, 2, 3, 3], true),
    ] {
        let c = shape[1];
        let x = Var::from_tensor(&seeded(&shape, 60)?)?;
        let r = seeded(&shape, 61)?;
        let (ours_bn, og, ob) = seeded_bn(c, 62)?;
        let (their_bn, tg, tb) = seeded_bn(c, 62)?;
        let ours = ops::batch_norm_relu(&x, &ours_bn, true, relu)?;
        let theirs = their_bn.forward_t(&x, true)?;
        let theirs = if relu { theirs.relu()? } else { theirs };
        assert!(max_abs_diff(&ours, &theirs)? < 1e-5, "forward {shape:?}");
        for (a, b) in [
            (ours_bn.running_mean(), their_bn.running_mean()),
            (ours_bn.running_var(), their_bn.running_var()),
        ] {
            assert!(max_abs_diff(a, b)? < 1e-6, "running statistics {shape:?}");
        }
        let go = (ours * &r)?.sqr()?.sum_all()?.backward()?;
        let gt = (theirs * &r)?.sqr()?.sum_all()?.backward()?;
        for (what, a, b) in [
            ("input", x.as_tensor(), x.as_tensor()),
            ("gamma", og.as_tensor(), tg.as_tensor()),
            ("beta", ob.as_tensor(), tb.as_tensor()),
        ] {
            let (a, b) = (go.get(a).unwrap(), gt.get(b).unwrap());
            assert!(max_abs_diff(a, b)? < 1e-4, "{what} gradient {shape:?}");
        }
        // Evaluation mode is candle's batch norm on the running statistics.
        let ours = ops::batch_norm_relu(&x, &ours_bn, false, relu)?;
        let theirs = their_bn.forward_t(&x, false)?;
        let theirs = if relu { theirs.relu()? } else { theirs };
        assert!(max_abs_diff(&ours, &theirs)? < 1e-6, "evaluation {shape:?}");
    }
    Ok(())
}

#[test]
fn fused_batch_norm_relu_gradients_match_finite_differences() -> Result<()> {
    let shape = [3, 2, 4, 5];
    let x = Var::from_tensor(&seeded(&shape, 70)?)?;
    let r = seeded(&shape, 71)?;
    let (bn, gamma, beta) = seeded_bn(2, 72)?;
    let loss = || -> Result<Tensor> {
        Ok((ops::batch_norm_relu(&x, &bn, true, true)? * &r)?
            .sqr()?
            .sum_all()?)
    };
    let grads = loss()?.backward()?;
    let scalar = || -> Result<f64> { Ok(f64::from(loss()?.to_scalar::<f32>()?)) };
    check_fd(&x, grads.get(&x).unwrap(), &scalar)?;
    check_fd(&gamma, grads.get(&gamma).unwrap(), &scalar)?;
    check_fd(&beta, grads.get(&beta).unwrap(), &scalar)?;
    Ok(())
}

#[test]
fn fused_batch_norm_rejects_a_single_value_per_channel() -> Result<()> {
    let (bn, _, _) = seeded_bn(3, 80)?;
    let x = seeded(&[1, 3, 1, 1], 81)?;
    assert!(ops::batch_norm_relu(&x, &bn, true, true).is_err());
    Ok(())
}

#[test]
fn fused_conv_batch_norm_relu_matches_the_separate_ops() -> Result<()> {
    use candle_core::ModuleT;
    for (i, &(bh, bw, k, s, p)) in CASES.iter().enumerate() {
        let g = ConvGeometry::conv(bh, bw, k, s, p)?;
        let (n, cb, cs) = (3, 2, 4);
        for transposed in [false, true] {
            let seed = 100 + 10 * i as u64 + u64::from(transposed);
            let (x_shape, c_out, out_shape) = if transposed {
                ([n, cs, g.small_h, g.small_w], cb, [n, cb, bh, bw])
            } else {
                ([n, cb, bh, bw], cs, [n, cs, g.small_h, g.small_w])
            };
            let x = Var::from_tensor(&seeded(&x_shape, seed)?)?;
            let w = Var::from_tensor(&seeded(&[cs, cb, k, k], seed + 1)?)?;
            let r = seeded(&out_shape, seed + 2)?;
            let (ours_bn, og, ob) = seeded_bn(c_out, seed + 3)?;
            let (their_bn, tg, tb) = seeded_bn(c_out, seed + 3)?;
            let ours = ops::conv_bn_relu(&x, &w, &g, transposed, &ours_bn, true, true)?;
            let conv = if transposed {
                ops::conv_transpose2d(&x, &w, &g)?
            } else {
                ops::conv2d(&x, &w, &g)?
            };
            let theirs = their_bn.forward_t(&conv, true)?.relu()?;
            let what = format!("{g:?} transposed {transposed}");
            assert_eq!(ours.dims(), theirs.dims(), "{what}");
            assert!(max_abs_diff(&ours, &theirs)? < 1e-5, "forward {what}");
            for (a, b) in [
                (ours_bn.running_mean(), their_bn.running_mean()),
                (ours_bn.running_var(), their_bn.running_var()),
            ] {
                assert!(max_abs_diff(a, b)? < 1e-5, "running statistics {what}");
            }
            let go = (ours * &r)?.sqr()?.sum_all()?.backward()?;
            let gt = (theirs * &r)?.sqr()?.sum_all()?.backward()?;
            for (name, a, b) in [
                ("input", x.as_tensor(), x.as_tensor()),
                ("weight", w.as_tensor(), w.as_tensor()),
                ("gamma", og.as_tensor(), tg.as_tensor()),
                ("beta", ob.as_tensor(), tb.as_tensor()),
            ] {
                let (a, b) = (go.get(a).unwrap(), gt.get(b).unwrap());
                let scale = b.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?.max(1.0);
                assert!(max_abs_diff(a, b)? < 1e-4 * scale, "{name} gradient {what}");
            }
            // No gradient is asked for an input that is not a variable.
            let plain = x.as_tensor().detach();
            let y = ops::conv_bn_relu(&plain, &w, &g, transposed, &ours_bn, true, true)?;
            let grads = y.sum_all()?.backward()?;
            assert!(grads.get(&plain).is_none() && grads.get(&w).is_some());
        }
    }
    Ok(())
}

#[test]
fn fused_conv_batch_norm_relu_gradients_match_finite_differences() -> Result<()> {
    let g = ConvGeometry {
        pad_top: 1,
        pad_left: 2,
        ..ConvGeometry::conv(7, 10, 5, 2, 2)?
    };
    g.validate()?;
    for transposed in [false, true] {
        let (n, cb, cs) = (3, 2, 3);
        let x_shape = if transposed {
            [n, cs, g.small_h, g.small_w]
        } else {
            [n, cb, g.big_h, g.big_w]
        };
        let out_shape = if transposed {
            [n, cb, g.big_h, g.big_w]
        } else {
            [n, cs, g.small_h, g.small_w]
        };
        let x = Var::from_tensor(&seeded(&x_shape, 90)?)?;
        let w = Var::from_tensor(&seeded(&[cs, cb, 5, 5], 91)?)?;
        let r = seeded(&out_shape, 92)?;
        let (bn, gamma, beta) = seeded_bn(out_shape[1], 93)?;
        let loss = || -> Result<Tensor> {
            Ok(
                (ops::conv_bn_relu(&x, &w, &g, transposed, &bn, true, true)? * &r)?
                    .sqr()?
                    .sum_all()?,
            )
        };
        let grads = loss()?.backward()?;
        let scalar = || -> Result<f64> { Ok(f64::from(loss()?.to_scalar::<f32>()?)) };
        for v in [&x, &w, &gamma, &beta] {
            check_fd(v, grads.get(v).unwrap(), &scalar)?;
        }
    }
    Ok(())
}

#[test]
fn fused_ops_reject_wrong_shapes() -> Result<()> {
    let g = ConvGeometry::conv(6, 9, 5, 2, 2)?;
    let (bn, _, _) = seeded_bn(4, 110)?;
    let x = seeded(&[2, 3, 6, 9], 111)?;
    // Weight for 2 input channels, input with 3.
    let w = seeded(&[4, 2, 5, 5], 112)?;
    assert!(ops::conv_bn_relu(&x, &w, &g, false, &bn, true, true).is_err());
    // A map of the wrong size.
    let w = seeded(&[4, 3, 5, 5], 113)?;
    let x = seeded(&[2, 3, 7, 9], 114)?;
    assert!(ops::conv_bn_relu(&x, &w, &g, false, &bn, true, true).is_err());
    // A batch norm over another number of channels than the convolution writes.
    let (bn3, _, _) = seeded_bn(3, 115)?;
    let x = seeded(&[2, 3, 6, 9], 116)?;
    assert!(ops::conv_bn_relu(&x, &w, &g, false, &bn3, true, true).is_err());
    assert!(ops::batch_norm_relu(&seeded(&[2, 4, 3, 3], 117)?, &bn3, true, true).is_err());
    Ok(())
}
