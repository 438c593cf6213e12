//! Strokes rasterised as a camera at the board's resolution sees them: a pixel is inked when
//! the stroke covers at least half of its area (so a mask's area is the stroke's, unbiased),
//! counted on an 8 x 8 grid of sub-pixel samples, and a line narrower than 1.3 pixels is seen
//! 1.3 pixels wide (a thin dark line darkens the pixels it crosses beyond its own width). The
//! simulator's ink and the drawing score's goal mask share this rule, so that a perfect
//! drawing scores 1 whatever the line's width or where it runs across the pixel grid.
//!
//! A rule on pixel centres alone makes the score of a line narrower than a pixel a matter of
//! alignment: a 0.8 mm line along a pixel boundary sets the two rows whose centres lie exactly
//! on its edge, and the same line drawn 10 um beside it sets one of them (coverage 0.5 for a
//! drawing a tenth of the ink's width off).

/// Sub-pixel samples along each side of a pixel.
pub const SUBSAMPLES: usize = 8;

/// A pixel is inked when at least this many of its `SUBSAMPLES^2` samples are (half).
pub const INKED_SAMPLES: u32 = 32;

/// The smallest stroke radius, pixels: a line narrower than 1.3 pixels is seen that wide, so
/// that one along a pixel boundary covers 65 % of the pixels on both sides and keeps them
/// both within 0.15 px of play, and one through pixel centres sets one pixel across.
pub const MIN_RADIUS_PX: f64 = 0.65;

/// The sub-pixel samples of a mask of `width_px` x `height_px` pixels of `resolution_m`,
/// row-major, origin at the mask's centre; [`SubpixelCover::stroke`] sets them and the pixels
/// they ink in `data`.
#[derive(Debug, Clone, PartialEq)]
pub struct SubpixelCover {
    width_px: usize,
    height_px: usize,
    resolution_m: f64,
    cover: Vec<u64>,
}

impl SubpixelCover {
    /// No sample set.
    pub fn new(width_px: usize, height_px: usize, resolution_m: f64) -> Self {
        Self {
            width_px,
            height_px,
            resolution_m,
            cover: vec![0; width_px * height_px],
        }
    }

    /// Samples from whole pixels: every sample of a set pixel set, none of the others.
    pub fn from_pixels(
        width_px: usize,
        height_px: usize,
        resolution_m: f64,
        data: &[bool],
    ) -> Self {
        Self {
            width_px,
            height_px,
            resolution_m,
            cover: data.iter().map(|&d| if d { u64::MAX } else { 0 }).collect(),
        }
    }

    /// Clears every sample.
    pub fn clear(&mut self) {
        self.cover.iter_mut().for_each(|c| *c = 0);
    }

    /// Sets the samples within `radius_m` (at least [`MIN_RADIUS_PX`]) of the segment
    /// `a`-`b` (metres, origin at the mask's centre, x along columns, y along rows): a stroke
    /// with round ends. Every pixel that reaches [`INKED_SAMPLES`] is set in `data` (the
    /// mask's pixels, row-major, `width_px * height_px` long); a pixel once set stays set.
    pub fn stroke(&mut self, data: &mut [bool], a: [f64; 2], b: [f64; 2], radius_m: f64) {
        debug_assert_eq!(data.len(), self.cover.len());
        let res = self.resolution_m;
        let radius = radius_m.max(MIN_RADIUS_PX * res);
        let half = [
            0.5 * self.width_px as f64 * res,
            0.5 * self.height_px as f64 * res,
        ];
        let lo = |i: usize| ((a[i].min(b[i]) - radius + half[i]) / res).floor().max(0.0) as usize;
        let hi = |i: usize, n: usize| {
            (((a[i].max(b[i]) + radius + half[i]) / res).ceil().max(0.0) as usize).min(n)
        };
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let r2 = radius * radius;
        let step = res / SUBSAMPLES as f64;
        for row in lo(1)..hi(1, self.height_px) {
            for col in lo(0)..hi(0, self.width_px) {
                let i = row * self.width_px + col;
                let mut bits = self.cover[i];
                if bits == u64::MAX {
                    continue;
                }
                let x0 = col as f64 * res - half[0];
                let y0 = row as f64 * res - half[1];
                for sy in 0..SUBSAMPLES {
                    for sx in 0..SUBSAMPLES {
                        let bit = 1u64 << (sy * SUBSAMPLES + sx);
                        if bits & bit != 0 {
                            continue;
                        }
                        let px = x0 + (sx as f64 + 0.5) * step;
                        let py = y0 + (sy as f64 + 0.5) * step;
                        let t = if len2 > 0.0 {
                            (((px - a[0]) * dx + (py - a[1]) * dy) / len2).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        let (ex, ey) = (px - a[0] - t * dx, py - a[1] - t * dy);
                        if ex * ex + ey * ey <= r2 {
                            bits |= bit;
                        }
                    }
                }
                self.cover[i] = bits;
                if bits.count_ones() >= INKED_SAMPLES {
                    data[i] = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(y_m: f64, width_m: f64) -> Vec<bool> {
        let (w, h) = (40, 20);
        let mut data = vec![false; w * h];
        let mut c = SubpixelCover::new(w, h, 0.001);
        c.stroke(&mut data, [-0.015, y_m], [0.015, y_m], 0.5 * width_m);
        data
    }

    fn rows_inked_in_column(data: &[bool], col: usize) -> usize {
        data.iter().skip(col).step_by(40).filter(|d| **d).count()
    }

    #[test]
    fn a_thin_line_inks_the_same_pixels_a_little_off_a_pixel_boundary() {
        // 0.8 mm on the boundary between two rows, seen 1.3 mm wide, covers 65 % of each:
        // both inked, and 30 um off still both (the centre rule set one of them).
        let on = line(0.0, 0.0008);
        let off = line(0.00003, 0.0008);
        assert_eq!(on, off);
        assert_eq!(rows_inked_in_column(&on, 20), 2);
    }

    #[test]
    fn a_line_through_pixel_centres_inks_one_row_per_pixel_of_width() {
        // 3 mm centred on a row: that row and one either side fully, the next ones not at
        // all: three rows; 0.3 mm off, 70 % and 30 % of the next ones: still three.
        assert_eq!(rows_inked_in_column(&line(0.0005, 0.003), 20), 3);
        assert_eq!(rows_inked_in_column(&line(0.0008, 0.003), 20), 3);
        // A thin line through pixel centres: one row.
        assert_eq!(rows_inked_in_column(&line(0.0005, 0.0008), 20), 1);
    }

    #[test]
    fn short_strokes_add_up_to_the_whole_line() {
        // The simulator inks a substep at a time: pieces ending mid-pixel, each covering
        // less than a quarter of a pixel, ink what the whole stroke inks.
        let (w, h) = (40, 20);
        let whole = line(0.0, 0.0008);
        let mut data = vec![false; w * h];
        let mut c = SubpixelCover::new(w, h, 0.001);
        let xs: Vec<f64> = (0..=300).map(|k| -0.015 + 1e-4 * k as f64).collect();
        for p in xs.windows(2) {
            c.stroke(&mut data, [p[0], 0.0], [p[1], 0.0], 0.0004);
        }
        assert_eq!(data, whole);
    }
}
