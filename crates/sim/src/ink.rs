//! The ink a marker leaves on a surface: a binary mask at 1 px/mm and the width of the line.

use membrane_core::raster::SubpixelCover;
use nalgebra::Vector2;

/// A binary ink mask over a surface at a fixed resolution, row-major, rows along the surface's
/// y axis and columns along its x axis, pixel (0, 0) at the surface's (-x, -y) corner. A pixel
/// is inked when the ink covers at least a quarter of it (`membrane_core::raster`, the rule
/// of the drawing score's goal mask).
#[derive(Debug, Clone)]
pub struct InkMask {
    /// Columns.
    pub width_px: usize,
    /// Rows.
    pub height_px: usize,
    /// Pixel size, metres (0.001: 1 px/mm).
    pub resolution_m: f64,
    /// `true` where ink was deposited.
    pub data: Vec<bool>,
    /// The sub-pixel samples the ink has covered.
    cover: SubpixelCover,
}

impl PartialEq for InkMask {
    /// Equal pixels (the sub-pixel samples are how they came about).
    fn eq(&self, other: &Self) -> bool {
        self.width_px == other.width_px
            && self.height_px == other.height_px
            && self.resolution_m == other.resolution_m
            && self.data == other.data
    }
}

impl InkMask {
    /// An empty mask covering `size_m` at `resolution_m`.
    pub fn new(size_m: [f64; 2], resolution_m: f64) -> Self {
        let width_px = (size_m[0] / resolution_m).round().max(1.0) as usize;
        let height_px = (size_m[1] / resolution_m).round().max(1.0) as usize;
        Self {
            width_px,
            height_px,
            resolution_m,
            data: vec![false; width_px * height_px],
            cover: SubpixelCover::new(width_px, height_px, resolution_m),
        }
    }

    /// Clears the ink.
    pub fn clear(&mut self) {
        self.data.iter_mut().for_each(|d| *d = false);
        self.cover.clear();
    }

    /// Number of inked pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|d| **d).count()
    }

    /// Whether pixel `(col, row)` is inked; `false` outside.
    pub fn get(&self, col: usize, row: usize) -> bool {
        col < self.width_px && row < self.height_px && self.data[row * self.width_px + col]
    }

    /// The pixel `(col, row)` holding the surface point `(x_m, y_m)` (surface frame, origin at
    /// the centre); `None` outside the mask or for non-finite coordinates.
    pub fn pixel_at(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let col = (x_m / self.resolution_m + 0.5 * self.width_px as f64).floor();
        let row = (y_m / self.resolution_m + 0.5 * self.height_px as f64).floor();
        let inside =
            col >= 0.0 && row >= 0.0 && col < self.width_px as f64 && row < self.height_px as f64;
        inside.then_some((col as usize, row as usize))
    }

    /// Whether the surface point `(x_m, y_m)` (surface frame, metres, origin at the centre) is
    /// inked; `None` outside the mask.
    pub fn inked_at(&self, x_m: f64, y_m: f64) -> Option<bool> {
        self.pixel_at(x_m, y_m).map(|(c, r)| self.get(c, r))
    }

    /// The centre of pixel `(col, row)` in the surface frame, metres.
    pub fn pixel_centre_m(&self, col: usize, row: usize) -> (f64, f64) {
        (
            (col as f64 + 0.5 - 0.5 * self.width_px as f64) * self.resolution_m,
            (row as f64 + 0.5 - 0.5 * self.height_px as f64) * self.resolution_m,
        )
    }

    /// Inks a capsule from `a` to `b` (surface coordinates, metres, origin at the centre) of
    /// `radius_m` (at least a quarter pixel): every pixel it and the strokes before it cover
    /// by a quarter or more ([`membrane_core::raster::SubpixelCover::stroke`]).
    pub(crate) fn stroke(&mut self, a: Vector2<f64>, b: Vector2<f64>, radius_m: f64) {
        self.cover
            .stroke(&mut self.data, [a.x, a.y], [b.x, b.y], radius_m);
    }
}

/// The width of the line a marker of nominal ink width `nominal_m` draws when its tip presses
/// with `force_n`: the nominal width up to `nominal_force_n`, then widening as the contact
/// patch of a compliant (felt) tip, `(force / nominal_force)^(1/3)` (Hertz), as the felt
/// splays. More force never stops the ink; too little (the threshold) does.
pub fn ink_width_m(nominal_m: f64, force_n: f64, nominal_force_n: f64) -> f64 {
    if nominal_force_n > 0.0 && force_n > nominal_force_n {
        nominal_m * (force_n / nominal_force_n).cbrt()
    } else {
        nominal_m
    }
}
