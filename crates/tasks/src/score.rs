//! Scores: the drawing's line coverage and precision on a 1 px/mm board mask, the pivoting
//! angle error.
//!
//! Mask convention (the simulator's ink mask follows it): row-major, columns along the board
//! frame's x, rows along its y, pixel `(col, row)` centred at
//! `((col + 0.5) r - W r / 2, (row + 0.5) r - H r / 2)` for resolution `r` and size `W x H`, so
//! the board's centre is the mask's centre.

use crate::error::{Error, Result};
use membrane_core::math::wrap_angle;

/// A binary mask over the board.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardMask {
    /// Columns (along the board's x).
    pub width_px: usize,
    /// Rows (along the board's y).
    pub height_px: usize,
    /// Pixel size, metres (0.001 for the paper's 1 px/mm).
    pub resolution_m: f64,
    /// `true` where set, row-major.
    pub data: Vec<bool>,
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

    /// Sets every pixel whose centre lies within `width_m / 2` of the segment `a`-`b` (board
    /// coordinates, metres): a stroke of that width with round ends. As the simulator's ink: a
    /// stroke narrower than a pixel sets the pixels it runs over (radius at least half a
    /// pixel), and the edge has 1 nm of slack, so a line on a pixel boundary sets the rows on
    /// both sides alike whatever the rounding.
    pub fn stroke(&mut self, a: [f64; 2], b: [f64; 2], width_m: f64) {
        let radius = (0.5 * width_m).max(0.5 * self.resolution_m) + 1e-9;
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let r = self.resolution_m;
        let half = [
            0.5 * self.width_px as f64 * r,
            0.5 * self.height_px as f64 * r,
        ];
        let lo = |i: usize| ((a[i].min(b[i]) - radius + half[i]) / r).floor().max(0.0) as usize;
        let hi = |i: usize, n: usize| {
            (((a[i].max(b[i]) + radius + half[i]) / r).ceil().max(0.0) as usize).min(n)
        };
        for row in lo(1)..hi(1, self.height_px) {
            for col in lo(0)..hi(0, self.width_px) {
                let [px, py] = self.pixel_centre_m(col, row);
                let t = if len2 > 0.0 {
                    (((px - a[0]) * dx + (py - a[1]) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (px - a[0] - t * dx, py - a[1] - t * dy);
                if ex * ex + ey * ey <= radius * radius {
                    self.data[row * self.width_px + col] = true;
                }
            }
        }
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
