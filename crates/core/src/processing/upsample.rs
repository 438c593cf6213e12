//! Bilinear resampling of deformation maps (25x20 back to 175x140).

use super::check_map;
use crate::frame::DeformationMap;

/// Output widths and input widths up to this use the table-driven path with stack buffers.
const STACK_COLS: usize = 512;

/// Resamples `map` to `width` x `height` with bilinear interpolation.
///
/// Convention: pixel centres are aligned, as in PyTorch's
/// `interpolate(mode="bilinear", align_corners=False)` and OpenCV's `INTER_LINEAR`. Output pixel
/// `x` samples input coordinate `(x + 0.5) * in_width / width - 0.5`, clamped to the first and
/// last input pixel, so upsampling by an odd integer factor `k` puts output pixel
/// `k * i + (k - 1) / 2` exactly on input pixel `i`, and equal sizes are the identity.
///
/// `NaN` inputs are skipped: the weights of the finite neighbours are renormalised, and a pixel is
/// `NaN` only where every neighbour with a non-zero weight is `NaN`. A map whose buffer does not
/// match its size gives an all-`NaN` output.
pub fn upsample_bilinear(map: &DeformationMap, width: usize, height: usize) -> DeformationMap {
    let mut out = DeformationMap {
        width,
        height,
        data_m: Vec::new(),
    };
    upsample_bilinear_into(map, &mut out);
    out
}

/// [`upsample_bilinear`] into `out`, at the size `out.width` x `out.height`.
///
/// Allocation-free once `out.data_m` has the capacity for that size (the controller calls this
/// hundreds of times per step with the same buffer).
pub fn upsample_bilinear_into(map: &DeformationMap, out: &mut DeformationMap) {
    let (w, h) = (out.width, out.height);
    let Some(n) = w.checked_mul(h) else {
        out.width = 0;
        out.height = 0;
        out.data_m.clear();
        return;
    };
    out.data_m.resize(n, f32::NAN);
    if n == 0 {
        return;
    }
    if check_map(map, "upsampled map").is_err() || map.width == 0 || map.height == 0 {
        out.data_m.fill(f32::NAN);
        return;
    }
    let (iw, ih) = (map.width, map.height);
    let src = &map.data_m;
    if w <= STACK_COLS && iw <= STACK_COLS {
        // Column tables once, then per output row: blend the two source rows, interpolate along x.
        let mut x0s = [0u16; STACK_COLS];
        let mut x1s = [0u16; STACK_COLS];
        let mut wxs = [0.0f32; STACK_COLS];
        for x in 0..w {
            let (x0, x1, wx) = bilinear_source(x, w, iw);
            // Both below STACK_COLS, so they fit.
            x0s[x] = x0 as u16;
            x1s[x] = x1 as u16;
            wxs[x] = wx;
        }
        let mut blend = [0.0f32; STACK_COLS];
        for (y, out_row) in out.data_m.chunks_exact_mut(w).enumerate() {
            let (y0, y1, wy) = bilinear_source(y, h, ih);
            let r0 = &src[y0 * iw..(y0 + 1) * iw];
            let r1 = &src[y1 * iw..(y1 + 1) * iw];
            for ((b, &a0), &a1) in blend[..iw].iter_mut().zip(r0).zip(r1) {
                *b = a0 + wy * (a1 - a0);
            }
            for (x, o) in out_row.iter_mut().enumerate() {
                let a = blend[usize::from(x0s[x])];
                let b = blend[usize::from(x1s[x])];
                let v = a + wxs[x] * (b - a);
                *o = if v.is_nan() {
                    nan_aware(r0, r1, usize::from(x0s[x]), usize::from(x1s[x]), wxs[x], wy)
                } else {
                    v
                };
            }
        }
    } else {
        for (y, out_row) in out.data_m.chunks_exact_mut(w).enumerate() {
            let (y0, y1, wy) = bilinear_source(y, h, ih);
            let r0 = &src[y0 * iw..(y0 + 1) * iw];
            let r1 = &src[y1 * iw..(y1 + 1) * iw];
            for (x, o) in out_row.iter_mut().enumerate() {
                let (x0, x1, wx) = bilinear_source(x, w, iw);
                let a = r0[x0] + wy * (r1[x0] - r0[x0]);
                let b = r0[x1] + wy * (r1[x1] - r0[x1]);
                let v = a + wx * (b - a);
                *o = if v.is_nan() {
                    nan_aware(r0, r1, x0, x1, wx, wy)
                } else {
                    v
                };
            }
        }
    }
}

/// The two source indices and the weight of the second for output index `i` of an axis
/// resampled from `n_in` to `n_out` samples (pixel centres aligned, as [`upsample_bilinear`]).
///
/// `(i + 0.5) * n_in / n_out - 0.5`, as one division of exact integers so that source centres
/// are hit exactly. Public so that code which evaluates the upsampling lazily (the observation
/// model) gets the same coordinates bit for bit.
#[inline]
pub fn bilinear_source(i: usize, n_out: usize, n_in: usize) -> (usize, usize, f32) {
    let num = (2 * i + 1) as f64 * n_in as f64 - n_out as f64;
    let s = (num / (2 * n_out) as f64).max(0.0);
    let i0 = (s as usize).min(n_in - 1);
    let i1 = (i0 + 1).min(n_in - 1);
    let t = if i1 == i0 {
        0.0
    } else {
        (s - i0 as f64) as f32
    };
    (i0, i1, t)
}

/// Bilinear interpolation over the finite neighbours only, weights renormalised.
#[cold]
fn nan_aware(r0: &[f32], r1: &[f32], x0: usize, x1: usize, wx: f32, wy: f32) -> f32 {
    bilinear_nan_aware(r0[x0], r0[x1], r1[x0], r1[x1], wx, wy)
}

/// The bilinear value at weights `(wx, wy)` of corners `a = (x0, y0)`, `b = (x1, y0)`,
/// `c = (x0, y1)`, `d = (x1, y1)` over the finite corners only, their weights renormalised;
/// `NaN` when no corner with a non-zero weight is finite. This is [`upsample_bilinear`]'s
/// value wherever the plain blend is `NaN`, public for the same reason as [`bilinear_source`].
#[inline]
pub fn bilinear_nan_aware(a: f32, b: f32, c: f32, d: f32, wx: f32, wy: f32) -> f32 {
    let taps = [
        (a, (1.0 - wx) * (1.0 - wy)),
        (b, wx * (1.0 - wy)),
        (c, (1.0 - wx) * wy),
        (d, wx * wy),
    ];
    let (mut sum, mut weight) = (0.0f32, 0.0f32);
    for (v, wt) in taps {
        if v.is_finite() && wt > 0.0 {
            sum += v * wt;
            weight += wt;
        }
    }
    if weight > 0.0 { sum / weight } else { f32::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::processing::avg_pool;
    use proptest::prelude::*;

    fn map(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> DeformationMap {
        DeformationMap::new(w, h, (0..w * h).map(|i| f(i % w, i / w)).collect()).unwrap()
    }

    #[test]
    fn matches_half_pixel_convention() {
        // 2 -> 4 along x: samples at -0.25 (clamped), 0.25, 0.75, 1.25 (clamped).
        let m = map(2, 1, |u, _| u as f32);
        let up = upsample_bilinear(&m, 4, 1);
        assert_eq!(up.data_m, vec![0.0, 0.25, 0.75, 1.0]);
    }

    #[test]
    fn integer_factor_hits_source_centres() {
        let m = map(25, 20, |u, v| (u * 100 + v) as f32);
        let up = upsample_bilinear(&m, 175, 140);
        for (u, v) in [(0, 0), (24, 19), (12, 7), (3, 18)] {
            assert_eq!(up.get(7 * u + 3, 7 * v + 3), m.get(u, v));
        }
        // Between two centres the value is linear: 2/7 of the way from (0,0) to (1,0).
        let between = up.get(5, 3).unwrap();
        assert!((between - 100.0 * 2.0 / 7.0).abs() < 1e-3);
    }

    #[test]
    fn same_size_is_identity_and_constant_stays_constant() {
        let m = map(9, 5, |u, v| (u as f32).sin() + v as f32);
        assert_eq!(upsample_bilinear(&m, 9, 5), m);
        let c = map(25, 20, |_, _| 0.0042);
        let up = upsample_bilinear(&c, 175, 140);
        assert!(up.data_m.iter().all(|&v| v == 0.0042));
    }

    #[test]
    fn pool_then_upsample_recovers_a_linear_ramp_inside() {
        // Pooling a linear ramp gives its values at the block centres, and bilinear
        // interpolation reproduces a linear function between centres.
        let m = map(175, 140, |u, v| 1e-4 * u as f32 + 2e-4 * v as f32);
        let up = upsample_bilinear(&avg_pool(&m, 7).unwrap(), 175, 140);
        for v in 3..137 {
            for u in 3..172 {
                let (a, b) = (up.get(u, v).unwrap(), m.get(u, v).unwrap());
                assert!((a - b).abs() < 1e-5, "({u}, {v}): {a} vs {b}");
            }
        }
    }

    #[test]
    fn nan_neighbours_are_skipped() {
        let nan = f32::NAN;
        let m = DeformationMap::new(2, 2, vec![1.0, nan, 3.0, nan]).unwrap();
        let up = upsample_bilinear(&m, 4, 4);
        // Column 0 lies on the valid source column: plain interpolation along y.
        assert_eq!(up.get(0, 0), Some(1.0));
        assert_eq!(up.get(0, 3), Some(3.0));
        assert!((up.get(1, 1).unwrap() - 1.5).abs() < 1e-6);
        // Column 3 lies on the invalid source column.
        assert!(up.get(3, 0).unwrap().is_nan());
        let all_nan = DeformationMap::new(2, 1, vec![nan, nan]).unwrap();
        assert!(
            upsample_bilinear(&all_nan, 5, 3)
                .data_m
                .iter()
                .all(|v| v.is_nan())
        );
    }

    #[test]
    fn wide_outputs_take_the_generic_path_with_the_same_result() {
        let m = map(3, 2, |u, v| (u * 2 + v) as f32);
        let wide = upsample_bilinear(&m, 1200, 4);
        for x in 0..1200 {
            let s = ((x as f32 + 0.5) * 3.0 / 1200.0 - 0.5).clamp(0.0, 2.0);
            assert!((wide.get(x, 0).unwrap() - 2.0 * s).abs() < 1e-4);
        }
    }

    #[test]
    fn into_reuses_the_buffer_and_survives_bad_input() {
        let m = map(25, 20, |u, _| u as f32);
        let mut out = DeformationMap::zeros(175, 140);
        let ptr = out.data_m.as_ptr();
        upsample_bilinear_into(&m, &mut out);
        assert_eq!(out.data_m.as_ptr(), ptr);
        let mut bad = m.clone();
        bad.data_m.pop();
        upsample_bilinear_into(&bad, &mut out);
        assert!(out.data_m.iter().all(|v| v.is_nan()));
        assert_eq!(upsample_bilinear(&m, 0, 10).data_m.len(), 0);
    }

    proptest! {
        #[test]
        fn output_stays_within_input_range(
            values in proptest::collection::vec(-0.02f32..0.02, 12),
            w in 1usize..40, h in 1usize..40,
        ) {
            let m = DeformationMap::new(4, 3, values.clone()).unwrap();
            let up = upsample_bilinear(&m, w, h);
            let lo = values.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            prop_assert!(up.data_m.iter().all(|&v| v >= lo - 1e-6 && v <= hi + 1e-6));
        }
    }
}
