//! Scores: the drawing's line coverage and precision on a 1 px/mm board mask, the pivoting
//! angle error.
//!
//! Mask convention (the simulator's ink mask follows it): row-major, columns along the board
//! frame's x, rows along its y, pixel `(col, row)` centred at
//! `((col + 0.5) r - W r / 2, (row + 0.5) r - H r / 2)` for resolution `r` and size `W x H`, so
//! the board's centre is the mask's centre.

use crate::error::{Error, Result};
use membrane_core::math::wrap_angle;
use membrane_core::raster::SubpixelCover;

/// A binary mask over the board.
#[derive(Debug, Clone)]
pub struct BoardMask {
    /// Columns (along the board's x).
    pub width_px: usize,
    /// Rows (along the board's y).
    pub height_px: usize,
    /// Pixel size, metres (0.001 for the paper's 1 px/mm).
    pub resolution_m: f64,
    /// `true` where set, row-major.
    pub data: Vec<bool>,
    /// The sub-pixel samples strokes have covered.
    cover: SubpixelCover,
}

impl PartialEq for BoardMask {
    /// Equal pixels (the sub-pixel samples are how they came about).
    fn eq(&self, other: &Self) -> bool {
        self.width_px == other.width_px
            && self.height_px == other.height_px
            && self.resolution_m == other.resolution_m
            && self.data == other.data
    }
}

impl BoardMask {
    /// An empty mask of a board of `extent_m` (x, y) at `resolution_m`.
    pub fn empty(extent_m: [f64; 2], resolution_m: f64) -> Result<Self> {
        let valid = resolution_m.is_finite()
            && resolution_m > 0.0
            && extent_m.iter().all(|e| e.is_finite() && *e > 0.0);
        if !valid {
            return Err(Error::InvalidParameter {
                field: "board mask".into(),
                reason: format!(
                    "extent {extent_m:?} and resolution {resolution_m} must be positive"
                ),
            });
        }
        let width_px = (extent_m[0] / resolution_m).round().max(1.0) as usize;
        let height_px = (extent_m[1] / resolution_m).round().max(1.0) as usize;
        Ok(Self {
            width_px,
            height_px,
            resolution_m,
            data: vec![false; width_px * height_px],
            cover: SubpixelCover::new(width_px, height_px, resolution_m),
        })
    }

    /// A mask from its parts, checking the length.
    pub fn from_parts(
        width_px: usize,
        height_px: usize,
        resolution_m: f64,
        data: Vec<bool>,
    ) -> Result<Self> {
        if data.len() != width_px * height_px {
            return Err(Error::SizeMismatch {
                what: "board mask",
                expected: width_px * height_px,
                got: data.len(),
            });
        }
        Ok(Self {
            width_px,
            height_px,
            resolution_m,
            cover: SubpixelCover::from_pixels(width_px, height_px, resolution_m, &data),
            data,
        })
    }

    /// Set pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|d| **d).count()
    }

    /// The board coordinates (x, y) of a pixel's centre, metres.
    pub fn pixel_centre_m(&self, col: usize, row: usize) -> [f64; 2] {
        let r = self.resolution_m;
        [
            (col as f64 + 0.5) * r - 0.5 * self.width_px as f64 * r,
            (row as f64 + 0.5) * r - 0.5 * self.height_px as f64 * r,
        ]
    }

    /// Sets every pixel that the segment `a`-`b` (board coordinates, metres) stroked at
    /// `width_m` with round ends, with the strokes before it, covers by a quarter or more
    /// (`membrane_core::raster`): the simulator's ink follows the same rule, so a drawing
    /// that runs on the path scores 1 whatever its width and wherever it crosses the pixels.
    pub fn stroke(&mut self, a: [f64; 2], b: [f64; 2], width_m: f64) {
        self.cover.stroke(&mut self.data, a, b, 0.5 * width_m);
    }
}

/// The drawing scores of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawingScore {
    /// Fraction of the desired line covered by ink, `|D_meas & D_goal| / |D_goal|` (the score:
    /// "the percent of the line the robot has successfully drawn").
    pub coverage: f64,
    /// The paper's formula as written, `|D_meas & D_goal| / |D_meas|`: the fraction of the ink
    /// that lies on the line (0 when there is no ink).
    pub precision: f64,
    /// Inked pixels.
    pub ink_px: usize,
    /// Pixels of the desired line.
    pub goal_px: usize,
}

/// Scores a drawing: `measured` is the ink, `goal` the desired line (same size).
pub fn drawing_score(measured: &BoardMask, goal: &BoardMask) -> Result<DrawingScore> {
    if measured.width_px != goal.width_px || measured.height_px != goal.height_px {
        return Err(Error::SizeMismatch {
            what: "drawing masks (measured vs goal pixels)",
            expected: goal.data.len(),
            got: measured.data.len(),
        });
    }
    let mut both = 0usize;
    let mut ink = 0usize;
    let mut want = 0usize;
    for (m, g) in measured.data.iter().zip(&goal.data) {
        ink += usize::from(*m);
        want += usize::from(*g);
        both += usize::from(*m && *g);
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Ok(DrawingScore {
        coverage: ratio(both, want),
        precision: ratio(both, ink),
        ink_px: ink,
        goal_px: want,
    })
}

/// The pivoting score `|theta_goal - theta_achieved|` in degrees, in `[0, 180]`.
pub fn pivoting_score_deg(goal_rad: f64, achieved_rad: f64) -> f64 {
    wrap_angle(goal_rad - achieved_rad).abs().to_degrees()
}
