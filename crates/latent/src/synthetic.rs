//! Seeded synthetic deformation maps: smooth imprint blobs, for tests and benches.
//!
//! Each sample is a tool pressed between the bubbles: one to three anisotropic Gaussian
//! imprints (depth up to 8 mm, widths 1.5 to 6 pixels, any orientation), the same contact seen by
//! both bubbles (the right bubble sees it mirrored left-right, with its own depth scale and a
//! small offset), plus 0.05 mm of pixel noise. Values in metres, layout
//! `[sample][side][row][col]`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{MAP_COLS, MAP_LEN, MAP_ROWS};

/// `n` synthetic samples (`n * 2 * 20 * 25` floats), the same for the same seed.
pub fn imprint_maps(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![0.0f32; n * MAP_LEN];
    for sample in out.chunks_exact_mut(MAP_LEN) {
        let blobs = rng.random_range(1..=3);
        for _ in 0..blobs {
            let cy = rng.random_range(2.0..(MAP_ROWS as f32 - 2.0));
            let cx = rng.random_range(2.0..(MAP_COLS as f32 - 2.0));
            let sa = rng.random_range(1.5f32..6.0);
            let sb = rng.random_range(1.5f32..6.0);
            let angle = rng.random_range(0.0..std::f32::consts::PI);
            let depth_m = rng.random_range(0.5e-3f32..8e-3);
            let right_scale = rng.random_range(0.7f32..1.3);
            let (dy, dx) = (
                rng.random_range(-1.0f32..1.0),
                rng.random_range(-1.0f32..1.0),
            );
            let (s, c) = angle.sin_cos();
            for side in 0..2 {
                let plane =
                    &mut sample[side * MAP_ROWS * MAP_COLS..(side + 1) * MAP_ROWS * MAP_COLS];
                let (ccx, ccy, amp) = if side == 0 {
                    (cx, cy, depth_m)
                } else {
                    (
                        MAP_COLS as f32 - 1.0 - cx + dx,
                        cy + dy,
                        depth_m * right_scale,
                    )
                };
                let cs = if side == 0 { s } else { -s };
                for row in 0..MAP_ROWS {
                    for col in 0..MAP_COLS {
                        let (y, x) = (row as f32 - ccy, col as f32 - ccx);
                        let u = c * x + cs * y;
                        let v = -cs * x + c * y;
                        let e = 0.5 * (u * u / (sa * sa) + v * v / (sb * sb));
                        plane[row * MAP_COLS + col] += amp * (-e).exp();
                    }
                }
            }
        }
        for v in sample.iter_mut() {
            *v += rng.random_range(-5e-5f32..5e-5);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_and_smooth() {
        let a = imprint_maps(4, 7);
        assert_eq!(a, imprint_maps(4, 7));
        assert_ne!(a, imprint_maps(4, 8));
        assert_eq!(a.len(), 4 * MAP_LEN);
        let max = a.iter().copied().fold(f32::MIN, f32::max);
        assert!(max > 4e-4 && max < 0.05, "max depth {max}");
        // Smooth: neighbouring pixels differ by much less than the depth.
        let step = a
            .windows(2)
            .filter(|w| (w[0] - w[1]).abs() > 0.5 * max)
            .count();
        assert!(step < a.len() / 50, "{step} jumps");
    }
}
