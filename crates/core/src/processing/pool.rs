//! Average pooling of deformation maps that skips invalid pixels.

use super::check_map;
use crate::error::{Error, Result};
use crate::frame::DeformationMap;

/// Average pooling with a `k` x `k` window and stride `k` (7 turns 175x140 into 25x20).
///
/// Each output cell is the mean of the finite values in its window; `NaN` pixels are skipped,
/// and a window with no finite pixel gives `NaN` (no information is not the same as no
/// deformation; use [`fill_invalid`] where a consumer needs finite values).
///
/// Errors: `k` is 0 or does not divide both sides of the map, or the map's buffer does not match
/// its size.
pub fn avg_pool(map: &DeformationMap, k: usize) -> Result<DeformationMap> {
    let mut out = DeformationMap {
        width: 0,
        height: 0,
        data_m: Vec::new(),
    };
    avg_pool_into(map, k, &mut out)?;
    Ok(out)
}

/// [`avg_pool`] into an existing map, reusing its buffer.
pub fn avg_pool_into(map: &DeformationMap, k: usize, out: &mut DeformationMap) -> Result<()> {
    check_map(map, "pooled deformation map")?;
    if k == 0 || !map.width.is_multiple_of(k) || !map.height.is_multiple_of(k) {
        return Err(Error::InvalidParameter {
            field: "pooling kernel".to_owned(),
            reason: format!("{k} does not divide the {}x{} map", map.width, map.height),
        });
    }
    let (ow, oh) = (map.width / k, map.height / k);
    out.width = ow;
    out.height = oh;
    out.data_m.clear();
    out.data_m.resize(ow * oh, 0.0);
    // One pass over the input in memory order; per-cell sums and counts in the output row.
    let mut sums = [0.0f32; 64];
    let mut counts = [0u32; 64];
    for oy in 0..oh {
        let out_row = &mut out.data_m[oy * ow..(oy + 1) * ow];
        // Chunks of up to 64 output columns keep the accumulators on the stack.
        for cx0 in (0..ow).step_by(64) {
            let cn = (ow - cx0).min(64);
            sums[..cn].fill(0.0);
            counts[..cn].fill(0);
            for y in oy * k..(oy + 1) * k {
                let row = &map.data_m[y * map.width + cx0 * k..y * map.width + (cx0 + cn) * k];
                for (c, cell) in row.chunks_exact(k).enumerate() {
                    for &d in cell {
                        if d.is_finite() {
                            sums[c] += d;
                            counts[c] += 1;
                        }
                    }
                }
            }
            for c in 0..cn {
                out_row[cx0 + c] = if counts[c] > 0 {
                    sums[c] / counts[c] as f32
                } else {
                    f32::NAN
                };
            }
        }
    }
    Ok(())
}

/// Replaces every non-finite value of `map` with `value`; returns how many were replaced.
pub fn fill_invalid(map: &mut DeformationMap, value: f32) -> usize {
    let mut n = 0;
    for d in map.data_m.iter_mut().filter(|d| !d.is_finite()) {
        *d = value;
        n += 1;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::{CROP_HEIGHT, CROP_WIDTH};

    #[test]
    fn pools_blocks_to_their_means() {
        // Each 7x7 block holds the value of its cell index; pooling recovers it exactly.
        let (w, h) = (CROP_WIDTH, CROP_HEIGHT);
        let data = (0..w * h)
            .map(|i| ((i / w / 7) * 25 + (i % w) / 7) as f32)
            .collect();
        let map = DeformationMap::new(w, h, data).unwrap();
        let p = avg_pool(&map, 7).unwrap();
        assert_eq!((p.width, p.height), (25, 20));
        for (i, v) in p.data_m.iter().enumerate() {
            assert_eq!(*v, i as f32);
        }
    }

    #[test]
    fn mean_of_a_ramp_window() {
        // 2x2 pooling of a 4x2 ramp 0..8: windows {0,1,4,5} and {2,3,6,7}.
        let map = DeformationMap::new(4, 2, (0..8).map(|i| i as f32).collect()).unwrap();
        let p = avg_pool(&map, 2).unwrap();
        assert_eq!(p.data_m, vec![2.5, 4.5]);
    }

    #[test]
    fn invalid_pixels_are_skipped_and_empty_windows_are_nan() {
        let nan = f32::NAN;
        #[rustfmt::skip]
        let data = vec![
            1.0, nan, nan, nan,
            3.0, nan, nan, nan,
        ];
        let p = avg_pool(&DeformationMap::new(4, 2, data).unwrap(), 2).unwrap();
        assert_eq!(p.data_m[0], 2.0);
        assert!(p.data_m[1].is_nan());
        let mut p = p;
        assert_eq!(fill_invalid(&mut p, 0.0), 1);
        assert_eq!(p.data_m, vec![2.0, 0.0]);
    }

    #[test]
    fn wide_maps_pool_across_accumulator_chunks() {
        // 130 output columns: more than one 64-column chunk.
        let (w, h) = (260, 2);
        let data = (0..w * h).map(|i| ((i % w) / 2) as f32).collect();
        let p = avg_pool(&DeformationMap::new(w, h, data).unwrap(), 2).unwrap();
        assert_eq!(p.data_m, (0..130).map(|i| i as f32).collect::<Vec<_>>());
    }

    #[test]
    fn kernel_must_divide_the_map() {
        let map = DeformationMap::zeros(175, 140);
        for k in [0, 6, 8] {
            assert!(matches!(
                avg_pool(&map, k),
                Err(Error::InvalidParameter { .. })
            ));
        }
        let mut bad = DeformationMap::zeros(14, 14);
        bad.data_m.pop();
        assert!(matches!(avg_pool(&bad, 7), Err(Error::SizeMismatch { .. })));
    }
}
