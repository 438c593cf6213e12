//! Drawing paths: what the drawing task draws, flattened once to polylines on the board, from
//! which the goal poses, the desired mask and the score are all taken.
//!
//! A [`DrawingPath`] is a list of strokes (subpaths), each a polyline of board points (board
//! frame S, x and y, metres). Between strokes the pen goes up: those moves are made off the
//! board and are not scored. Built-in paths ([`DrawingPath::builtin`]): `line` (the task's
//! evaluation line, the paper's), `circle` (radius 0.12 m), `square` (0.25 m side) and `wave`;
//! an SVG file ([`DrawingPath::from_svg`]) gives every `<path>`, `<line>`, `<polyline>`,
//! `<polygon>`, `<rect>`, `<circle>` and `<ellipse>` under its `transform`s, placed on the board
//! by [`Placement`]. Curves are flattened to [`FLATTEN_TOLERANCE_M`] on the board but for the
//! arcs of `<path>` data, which the parser (kurbo's) turns into cubics to 0.1 user units: an
//! SVG drawn in user units of 1 mm or less is exact to 0.1 mm. [`DrawingPath::validate`] rejects, naming the element, a path that is
//! empty, leaves the board, overlaps itself beyond the ink width, or turns a corner sharper
//! than the ink width allows.

use crate::error::{Error, Result};
use crate::score::BoardMask;
use kurbo::{Affine, BezPath, PathEl, Point, Shape};
use std::f64::consts::PI;

/// The flattening tolerance of curves, metres on the board (0.05 mm: a twentieth of the
/// score's 1 mm pixel).
pub const FLATTEN_TOLERANCE_M: f64 = 5e-5;

/// The radius of the built-in `circle`, metres.
pub const CIRCLE_RADIUS_M: f64 = 0.12;
/// The side of the built-in `square`, metres.
pub const SQUARE_SIDE_M: f64 = 0.25;
/// The built-in `wave`: length along the board's x, amplitude and wavelength, metres.
pub const WAVE_LENGTH_M: f64 = 0.5;
/// The built-in `wave`'s amplitude, metres.
pub const WAVE_AMPLITUDE_M: f64 = 0.04;
/// The built-in `wave`'s wavelength, metres.
pub const WAVE_WAVELENGTH_M: f64 = 0.25;

/// The names of the built-in paths.
pub const BUILTIN_NAMES: [&str; 4] = ["line", "circle", "square", "wave"];

/// One stroke: a polyline drawn with the pen down, and the element it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Stroke {
    /// Board points (x, y), metres, in drawing order; at least two.
    pub points_board_m: Vec<[f64; 2]>,
    /// The element it came from, as an error names it (`<circle id="c1">`, `built-in circle`).
    pub element: String,
}

impl Stroke {
    /// The stroke's length, metres.
    pub fn length_m(&self) -> f64 {
        self.points_board_m
            .windows(2)
            .map(|w| dist(w[0], w[1]))
            .sum()
    }

    /// Whether it ends where it starts (within a micrometre).
    pub fn is_closed(&self) -> bool {
        let p = &self.points_board_m;
        p.len() > 2 && dist(p[0], p[p.len() - 1]) < 1e-6
    }

    /// The arc length at each point, metres (0 at the first, the length at the last).
    pub fn arc_lengths_m(&self) -> Vec<f64> {
        let mut acc = 0.0;
        let mut out = Vec::with_capacity(self.points_board_m.len());
        out.push(0.0);
        for w in self.points_board_m.windows(2) {
            acc += dist(w[0], w[1]);
            out.push(acc);
        }
        out
    }

    /// The segment holding arc length `s_m` (clamped to the stroke) and the arc lengths.
    fn segment_at(&self, s_m: f64) -> (usize, Vec<f64>) {
        let arcs = self.arc_lengths_m();
        let n = self.points_board_m.len();
        let i = arcs[1..n - 1].partition_point(|&a| a <= s_m);
        (i, arcs)
    }

    /// The board point at arc length `s_m`, clamped to the stroke, (x, y).
    pub fn point_at(&self, s_m: f64) -> [f64; 2] {
        let (i, arcs) = self.segment_at(s_m);
        let (a, b) = (self.points_board_m[i], self.points_board_m[i + 1]);
        let l = arcs[i + 1] - arcs[i];
        let t = if l > 0.0 {
            ((s_m - arcs[i]) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    }

    /// The point at arc length `s_m` moved off the stroke so that straight runs of `chord_m`
    /// from one such point to the next lie, on average, on the stroke: out from its centre of
    /// curvature by `kappa chord^2 / 12` (a chord lies inside its arc by `kappa chord^2 / 8`
    /// at its middle and by two thirds of that on average). The curvature is the circle's
    /// through the points `chord_m` behind and ahead, taken only inside `[lo_m, hi_m]` (a
    /// corner there would read as a tight curve); a straight stroke gives `point_at`.
    pub fn chord_point_at(&self, s_m: f64, chord_m: f64, lo_m: f64, hi_m: f64) -> [f64; 2] {
        let b = self.point_at(s_m);
        let (sa, sc) = ((s_m - chord_m).max(lo_m), (s_m + chord_m).min(hi_m));
        if chord_m <= 0.0 || sa >= s_m - 0.25 * chord_m || sc <= s_m + 0.25 * chord_m {
            return b;
        }
        let (a, c) = (self.point_at(sa), self.point_at(sc));
        let Some(kappa) = three_point_curvature(a, b, c) else {
            return b;
        };
        if kappa.abs() < 1e-6 {
            return b; // straight to rounding: bit for bit the stroke's point
        }
        let ac = dist(a, c);
        let d = [(c[0] - a[0]) / ac, (c[1] - a[1]) / ac];
        let left = [-d[1], d[0]];
        let off = -kappa * chord_m * chord_m / 12.0;
        [b[0] + off * left[0], b[1] + off * left[1]]
    }

    /// The direction (from the board's x axis, radians) of the segment holding arc length
    /// `s_m` (clamped to the stroke; at a vertex, the segment after it).
    pub fn direction_at_rad(&self, s_m: f64) -> f64 {
        let (i, _) = self.segment_at(s_m);
        let (a, b) = (self.points_board_m[i], self.points_board_m[i + 1]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// The arc lengths of the stroke's corners, metres: the inner points where it turns by
    /// more than `min_turn_rad` from one segment to the next.
    pub fn corners_m(&self, min_turn_rad: f64) -> Vec<f64> {
        let arcs = self.arc_lengths_m();
        (1..self.points_board_m.len().saturating_sub(1))
            .filter(|&i| self.turn_at_rad(i) > min_turn_rad)
            .map(|i| arcs[i])
            .collect()
    }

    /// How far the stroke turns at its inner point `i`, from one segment to the next,
    /// radians (unsigned).
    fn turn_at_rad(&self, i: usize) -> f64 {
        let p = &self.points_board_m;
        let d0 = [p[i][0] - p[i - 1][0], p[i][1] - p[i - 1][1]];
        let d1 = [p[i + 1][0] - p[i][0], p[i + 1][1] - p[i][1]];
        (d0[0] * d1[1] - d0[1] * d1[0])
            .atan2(d0[0] * d1[0] + d0[1] * d1[1])
            .abs()
    }

    /// The stroke's curvature just before arc length `s_m`, 1/m: that of the circle through
    /// its points at `s_m - 2 chord_m`, `s_m - chord_m` and `s_m` (clamped to the stroke), 0
    /// where they are in a line or the stroke is shorter.
    pub fn curvature_before(&self, s_m: f64, chord_m: f64) -> f64 {
        let s = s_m.clamp(0.0, self.length_m());
        if chord_m <= 0.0 || s < 2.0 * chord_m {
            return 0.0;
        }
        three_point_curvature(
            self.point_at(s - 2.0 * chord_m),
            self.point_at(s - chord_m),
            self.point_at(s),
        )
        .map_or(0.0, f64::abs)
    }

    /// The stroke's curvature just ahead of arc length `s_m`, 1/m: that of the circle through
    /// its points at `s_m`, half a `chord_m` and a `chord_m` further, all taken inside
    /// `[lo_m, hi_m]` (a corner outside them would read as a tight curve); 0 where they are
    /// in a line or less than a quarter chord of the stroke lies ahead.
    pub fn curvature_ahead(&self, s_m: f64, chord_m: f64, lo_m: f64, hi_m: f64) -> f64 {
        let a = s_m.clamp(lo_m.max(0.0), hi_m.min(self.length_m()));
        let c = (a + chord_m).min(hi_m).min(self.length_m());
        if chord_m <= 0.0 || c - a < 0.25 * chord_m {
            return 0.0;
        }
        three_point_curvature(
            self.point_at(a),
            self.point_at(0.5 * (a + c)),
            self.point_at(c),
        )
        .map_or(0.0, f64::abs)
    }

    /// Whether the stroke bends anywhere other than at its corners: an inner point where it
    /// turns, by no more than `min_turn_rad` (a flattened curve). A line, or a polygon's
    /// straight sides, do not.
    pub fn is_curved(&self, min_turn_rad: f64) -> bool {
        (1..self.points_board_m.len().saturating_sub(1)).any(|i| {
            let turn = self.turn_at_rad(i);
            turn > 1e-9 && turn <= min_turn_rad
        })
    }

    /// Projects the board point `p` onto the part of the stroke between arc lengths `from_m`
    /// and `to_m` (the whole stroke where no segment lies there): (arc length, signed
    /// distance across, positive to the left of the direction), metres. Before the first
    /// segment and past the last the projection runs on along their lines, so the arc length
    /// may be negative or above the length.
    pub fn project(&self, p: [f64; 2], from_m: f64, to_m: f64) -> (f64, f64) {
        let arcs = self.arc_lengths_m();
        let pts = &self.points_board_m;
        let last = pts.len() - 2;
        let mut best = (f64::INFINITY, 0.0, 0.0);
        let window = |i: usize| arcs[i + 1] >= from_m && arcs[i] <= to_m;
        let any = (0..=last).any(window);
        for i in 0..=last {
            if any && !window(i) {
                continue;
            }
            let (a, b) = (pts[i], pts[i + 1]);
            let l = arcs[i + 1] - arcs[i];
            if l <= 0.0 {
                continue;
            }
            let d = [(b[0] - a[0]) / l, (b[1] - a[1]) / l];
            let (rx, ry) = (p[0] - a[0], p[1] - a[1]);
            let along = rx * d[0] + ry * d[1];
            let lo = if i == 0 { f64::NEG_INFINITY } else { 0.0 };
            let hi = if i == last { f64::INFINITY } else { l };
            let t = along.clamp(lo, hi);
            let across = -rx * d[1] + ry * d[0];
            let gap = (along - t).hypot(across);
            if gap < best.0 {
                best = (gap, arcs[i] + t, across);
            }
        }
        (best.1, best.2)
    }
}

/// A path to draw: strokes on the board, pen up between them.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawingPath {
    /// The path's name (a built-in name or the SVG file's).
    pub name: String,
    /// The strokes in drawing order.
    pub strokes: Vec<Stroke>,
}

/// Where an SVG drawing goes on the board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Placement {
    /// Scaled so that the longer side of its bounding box is `size_m`, the box centred on
    /// `origin_board_m`.
    Fit {
        /// The centre of the drawing on the board (x, y), metres.
        origin_board_m: [f64; 2],
        /// The longer side of the drawing's bounding box, metres.
        size_m: f64,
    },
    /// The SVG's user units are millimetres; the bounding box centred on `origin_board_m`.
    Millimetres {
        /// The centre of the drawing on the board (x, y), metres.
        origin_board_m: [f64; 2],
    },
}

/// The signed curvature of the circle through `a`, `b`, `c` (positive turning left: the
/// centre to the left of the direction), 1/m; `None` where two of them coincide.
fn three_point_curvature(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> Option<f64> {
    let (ab, bc, ac) = (dist(a, b), dist(b, c), dist(a, c));
    if ab * bc * ac <= 0.0 {
        return None;
    }
    let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
    Some(2.0 * cross / (ab * bc * ac))
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn path_error(path: &str, element: &str, reason: impl Into<String>) -> Error {
    Error::Path {
        path: path.to_owned(),
        element: element.to_owned(),
        reason: reason.into(),
    }
}

/// The polylines of a kurbo path flattened at `tolerance` (its own units), one per subpath.
fn flatten(bez: &BezPath, tolerance: f64) -> Vec<Vec<[f64; 2]>> {
    let mut out: Vec<Vec<[f64; 2]>> = Vec::new();
    let mut start = None;
    kurbo::flatten(bez.iter(), tolerance, |el| match el {
        PathEl::MoveTo(p) => {
            out.push(vec![[p.x, p.y]]);
            start = Some(p);
        }
        PathEl::LineTo(p) => {
            if let Some(s) = out.last_mut() {
                s.push([p.x, p.y]);
            }
        }
        PathEl::ClosePath => {
            if let (Some(s), Some(p0)) = (out.last_mut(), start) {
                s.push([p0.x, p0.y]);
            }
        }
        // `flatten` emits lines only.
        PathEl::QuadTo(..) | PathEl::CurveTo(..) => {}
    });
    // Drop repeated points (a zero-length segment has no direction).
    for s in &mut out {
        s.dedup_by(|b, a| dist(*a, *b) < 1e-12);
    }
    out.retain(|s| s.len() >= 2);
    out
}

impl DrawingPath {
    /// The built-in path `name` ([`BUILTIN_NAMES`]): `line` is `line` as given (the task's
    /// evaluation line), `circle` of radius [`CIRCLE_RADIUS_M`] and `square` of side
    /// [`SQUARE_SIDE_M`] centred on the board and started at their point of smallest x (the
    /// square at its lower-left corner), drawn counter-clockwise; `wave` a sine of
    /// [`WAVE_AMPLITUDE_M`] and [`WAVE_WAVELENGTH_M`] along the board's x over
    /// [`WAVE_LENGTH_M`], centred.
    pub fn builtin(name: &str, line: &crate::drawing::Line) -> Result<Self> {
        let stroke = |points: Vec<[f64; 2]>| Stroke {
            points_board_m: points,
            element: format!("built-in {name}"),
        };
        let strokes = match name {
            "line" => vec![stroke(vec![line.start_board_m, line.end()])],
            "circle" => {
                let c = kurbo::Circle::new((0.0, 0.0), CIRCLE_RADIUS_M);
                // kurbo's circle starts at +x and runs counter-clockwise; start at -x.
                let bez = Affine::rotate(PI) * c.to_path(FLATTEN_TOLERANCE_M * 0.1);
                flatten(&bez, FLATTEN_TOLERANCE_M)
                    .into_iter()
                    .map(stroke)
                    .collect()
            }
            "square" => {
                let h = 0.5 * SQUARE_SIDE_M;
                vec![stroke(vec![[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]])]
            }
            "wave" => {
                let n = 1000;
                let pts = (0..=n)
                    .map(|i| {
                        let x = WAVE_LENGTH_M * (i as f64 / n as f64);
                        [
                            x - 0.5 * WAVE_LENGTH_M,
                            WAVE_AMPLITUDE_M * (2.0 * PI * x / WAVE_WAVELENGTH_M).sin(),
                        ]
                    })
                    .collect();
                vec![stroke(pts)]
            }
            other => {
                return Err(Error::InvalidParameter {
                    field: "path".into(),
                    reason: format!(
                        "unknown path {other:?}: a built-in ({}) or an .svg file",
                        BUILTIN_NAMES.join(", ")
                    ),
                });
            }
        };
        Ok(Self {
            name: name.to_owned(),
            strokes,
        })
    }

    /// Reads an SVG file ([`DrawingPath::from_svg`]); the path is named after the file.
    pub fn from_svg_file(path: &std::path::Path, placement: Placement) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            path_error(
                &path.display().to_string(),
                "file",
                format!("cannot read: {e}"),
            )
        })?;
        Self::from_svg(&text, &path.display().to_string(), placement)
    }

    /// The strokes of an SVG document: every `<path>` (`d`, every command, absolute and
    /// relative, arcs and curves), `<line>`, `<polyline>`, `<polygon>`, `<rect>` (without
    /// rounded corners), `<circle>` and `<ellipse>`, each under the `transform`s of its
    /// ancestors and its own, flattened, then placed by `placement` with the SVG's y axis
    /// (down) turned into the board's (up). Each subpath becomes a stroke. `source` names the
    /// document in errors. An element of another kind with drawing in it (`<text>`, `<use>`,
    /// `<image>`) is an error naming it; so is a malformed attribute.
    pub fn from_svg(text: &str, source: &str, placement: Placement) -> Result<Self> {
        let doc = roxmltree::Document::parse(text)
            .map_err(|e| path_error(source, "document", format!("not valid XML: {e}")))?;
        let root = doc.root_element();
        if root.tag_name().name() != "svg" {
            return Err(path_error(
                source,
                &format!("<{}>", root.tag_name().name()),
                "the root element is not <svg>",
            ));
        }
        // Strokes in SVG user units, with their elements.
        let mut raw: Vec<(Vec<[f64; 2]>, String)> = Vec::new();
        collect(root, Affine::IDENTITY, source, &mut raw)?;
        if raw.is_empty() {
            return Err(path_error(source, "<svg>", "the drawing is empty"));
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in raw.iter().flat_map(|(pts, _)| pts) {
            for (k, v) in p.iter().enumerate() {
                lo[k] = lo[k].min(*v);
                hi[k] = hi[k].max(*v);
            }
        }
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let (scale, origin) = match placement {
            Placement::Fit {
                origin_board_m,
                size_m,
            } => {
                if !(size_m.is_finite() && size_m > 0.0) {
                    return Err(Error::InvalidParameter {
                        field: "path size".into(),
                        reason: format!("{size_m} m is not a positive size"),
                    });
                }
                if extent <= 0.0 {
                    return Err(path_error(source, "<svg>", "the drawing has no extent"));
                }
                (size_m / extent, origin_board_m)
            }
            Placement::Millimetres { origin_board_m } => (1e-3, origin_board_m),
        };
        let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let strokes = raw
            .into_iter()
            .map(|(pts, element)| Stroke {
                points_board_m: pts
                    .iter()
                    .map(|p| {
                        [
                            origin[0] + scale * (p[0] - centre[0]),
                            origin[1] - scale * (p[1] - centre[1]),
                        ]
                    })
                    .collect(),
                element,
            })
            .collect();
        let name = std::path::Path::new(source)
            .file_name()
            .map_or_else(|| source.to_owned(), |n| n.to_string_lossy().into_owned());
        Ok(Self { name, strokes })
    }

    /// The total length of the strokes (pen down), metres.
    pub fn length_m(&self) -> f64 {
        self.strokes.iter().map(Stroke::length_m).sum()
    }

    /// Every stroke's segments, in drawing order.
    pub fn segments(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        self.strokes
            .iter()
            .flat_map(|s| s.points_board_m.windows(2).map(|w| (w[0], w[1])))
    }

    /// The desired drawing as a board mask of `extent_m` at `resolution_m`: every segment
    /// stroked at `ink_width_m` ([`BoardMask::stroke`]); pen-up moves are not in it.
    pub fn mask(
        &self,
        extent_m: [f64; 2],
        ink_width_m: f64,
        resolution_m: f64,
    ) -> Result<BoardMask> {
        let mut mask = BoardMask::empty(extent_m, resolution_m)?;
        for (a, b) in self.segments() {
            mask.stroke(a, b, ink_width_m);
        }
        Ok(mask)
    }

    /// Checks that the path can be drawn on a board of `extent_m` (centred on the board frame)
    /// with `margin_m` kept from its edges, at `ink_width_m`; an error names the element:
    ///
    /// - empty: no stroke, or a stroke shorter than the ink width;
    /// - off the board: a point outside the board less the margin;
    /// - a corner too sharp: where the path turns by more than [`MAX_TURN_RAD`] between the
    ///   directions one ink width before and after a point (the two legs' ink would overlap);
    /// - self-overlap: two parts of the strokes more than two ink widths apart along the path
    ///   come within one ink width of each other (across strokes too), so the ink would cover
    ///   the same board twice. A closed stroke's end meeting its start is not an overlap.
    pub fn validate(&self, extent_m: [f64; 2], margin_m: f64, ink_width_m: f64) -> Result<()> {
        let w = ink_width_m.max(1e-4);
        if self.strokes.is_empty() {
            return Err(path_error(&self.name, "path", "the drawing is empty"));
        }
        let (hx, hy) = (0.5 * extent_m[0] - margin_m, 0.5 * extent_m[1] - margin_m);
        for s in &self.strokes {
            if s.length_m() < w {
                return Err(path_error(
                    &self.name,
                    &s.element,
                    format!(
                        "is empty: {:.1} mm long, less than the ink width {:.1} mm",
                        1e3 * s.length_m(),
                        1e3 * w
                    ),
                ));
            }
            if let Some(p) = s
                .points_board_m
                .iter()
                .find(|p| p[0].abs() > hx || p[1].abs() > hy)
            {
                return Err(path_error(
                    &self.name,
                    &s.element,
                    format!(
                        "leaves the board at ({:.3}, {:.3}) m: the board spans +-{:.3} x +-{:.3} m",
                        p[0], p[1], hx, hy
                    ),
                ));
            }
        }
        // Resample every stroke at a spacing well below the ink width.
        let h = 0.25 * w;
        let samples: Vec<(usize, f64, [f64; 2])> = self
            .strokes
            .iter()
            .enumerate()
            .flat_map(|(i, s)| {
                resample(&s.points_board_m, h)
                    .into_iter()
                    .map(move |(a, p)| (i, a, p))
            })
            .collect();
        // Corners: the turn between the directions one ink width before and after a sample.
        for (i, s) in self.strokes.iter().enumerate() {
            let pts: Vec<_> = samples.iter().filter(|x| x.0 == i).collect();
            let k = (w / h).round() as usize;
            let closed = s.is_closed();
            let n = pts.len();
            for j in 0..n {
                let (before, after) = if closed {
                    let m = n - 1; // the last sample repeats the first
                    (pts[(j + m - k % m) % m].2, pts[(j + k) % m].2)
                } else {
                    if j < k || j + k >= n {
                        continue;
                    }
                    (pts[j - k].2, pts[j + k].2)
                };
                let p = pts[j].2;
                let d0 = [p[0] - before[0], p[1] - before[1]];
                let d1 = [after[0] - p[0], after[1] - p[1]];
                let turn = (d0[0] * d1[1] - d0[1] * d1[0])
                    .atan2(d0[0] * d1[0] + d0[1] * d1[1])
                    .abs();
                if turn > MAX_TURN_RAD {
                    return Err(path_error(
                        &self.name,
                        &s.element,
                        format!(
                            "has a corner too sharp at ({:.3}, {:.3}) m: it turns {:.0} deg, more than {:.0} deg at the ink width {:.1} mm",
                            p[0],
                            p[1],
                            turn.to_degrees(),
                            MAX_TURN_RAD.to_degrees(),
                            1e3 * w
                        ),
                    ));
                }
            }
        }
        // Self-overlap: samples far apart along the path but close on the board.
        let total: Vec<f64> = {
            let mut acc = 0.0;
            let mut out = Vec::with_capacity(samples.len());
            let mut last = None;
            for (i, a, _) in &samples {
                if last != Some(*i) {
                    if let Some(l) = last {
                        acc += self.strokes[l].length_m();
                    }
                    last = Some(*i);
                }
                out.push(acc + a);
            }
            out
        };
        let cell = w;
        let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
        let key = |p: [f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
        for (n, (_, _, p)) in samples.iter().enumerate() {
            grid.entry(key(*p)).or_default().push(n);
        }
        for (n, (i, _, p)) in samples.iter().enumerate() {
            let (cx, cy) = key(*p);
            for gx in cx - 1..=cx + 1 {
                for gy in cy - 1..=cy + 1 {
                    for &m in grid.get(&(gx, gy)).map_or(&[][..], |v| v.as_slice()) {
                        if m <= n {
                            continue;
                        }
                        let (j, _, q) = samples[m];
                        let along = total[m] - total[n];
                        let mut apart = along > 2.0 * w;
                        if apart && *i == j && self.strokes[j].is_closed() {
                            // Around the closing point the distance along runs the other way.
                            apart = self.strokes[j].length_m() - along > 2.0 * w;
                        }
                        if apart && dist(*p, q) < w {
                            let element = if *i == j {
                                self.strokes[j].element.clone()
                            } else {
                                format!(
                                    "{} and {}",
                                    self.strokes[*i].element, self.strokes[j].element
                                )
                            };
                            return Err(path_error(
                                &self.name,
                                &element,
                                format!(
                                    "overlaps itself at ({:.3}, {:.3}) m: two parts {:.0} mm apart along the path come within the ink width {:.1} mm",
                                    q[0],
                                    q[1],
                                    1e3 * along,
                                    1e3 * w
                                ),
                            ));
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// The sharpest turn a path may make within one ink width: 120 deg. Two straight legs meeting
/// at an interior angle `a` (a turn of `pi - a`) have points `L` apart along the path that are
/// `L sin(a / 2)` apart on the board; beyond 120 deg (`a` < 60 deg) points two ink widths apart
/// along the path come within one ink width: the ink of the two legs overlaps, as the
/// self-overlap rule of [`DrawingPath::validate`] says.
pub const MAX_TURN_RAD: f64 = 2.0 * PI / 3.0;

/// Points every `h` of arc length along a polyline (and its last point), with their arc length.
fn resample(points: &[[f64; 2]], h: f64) -> Vec<(f64, [f64; 2])> {
    let mut out = vec![(0.0, points[0])];
    let mut s0 = 0.0;
    let mut next = h;
    for w in points.windows(2) {
        let l = dist(w[0], w[1]);
        while next <= s0 + l {
            let t = (next - s0) / l;
            out.push((
                next,
                [
                    w[0][0] + t * (w[1][0] - w[0][0]),
                    w[0][1] + t * (w[1][1] - w[0][1]),
                ],
            ));
            next += h;
        }
        s0 += l;
    }
    if s0 - out.last().map_or(0.0, |x| x.0) > 1e-9 {
        out.push((s0, points[points.len() - 1]));
    }
    out
}

/// An element's name as errors give it: `<tag id="...">` or `<tag> #n`.
fn element_name(node: roxmltree::Node, index: usize) -> String {
    let tag = node.tag_name().name();
    match node.attribute("id") {
        Some(id) => format!("<{tag} id=\"{id}\">"),
        None => format!("<{tag}> #{index}"),
    }
}

fn number(node: roxmltree::Node, attr: &str, source: &str, name: &str) -> Result<f64> {
    match node.attribute(attr) {
        None => Ok(0.0),
        Some(v) => {
            let n: svgtypes::Number = v.trim().parse().map_err(|e| {
                path_error(
                    source,
                    name,
                    format!("attribute {attr}={v:?} is not a number: {e}"),
                )
            })?;
            if n.0.is_finite() {
                Ok(n.0)
            } else {
                Err(path_error(
                    source,
                    name,
                    format!("attribute {attr}={v:?} is not finite"),
                ))
            }
        }
    }
}

/// Walks `node`'s children, appending the strokes (user units, under `parent`'s transform).
fn collect(
    node: roxmltree::Node,
    parent: Affine,
    source: &str,
    out: &mut Vec<(Vec<[f64; 2]>, String)>,
) -> Result<()> {
    let mut index = 0usize;
    for child in node.children().filter(|n| n.is_element()) {
        index += 1;
        let tag = child.tag_name().name();
        let name = element_name(child, index);
        let local = match child.attribute("transform") {
            None => Affine::IDENTITY,
            Some(t) => {
                let t: svgtypes::Transform = t.parse().map_err(|e| {
                    path_error(source, &name, format!("transform {t:?} is malformed: {e}"))
                })?;
                Affine::new([t.a, t.b, t.c, t.d, t.e, t.f])
            }
        };
        let affine = parent * local;
        let num = |a: &str| number(child, a, source, &name);
        let bez: Option<BezPath> = match tag {
            "svg" | "g" | "a" | "switch" => {
                collect(child, affine, source, out)?;
                None
            }
            // Not drawn: metadata, definitions (only drawn through <use>, refused below).
            "title" | "desc" | "metadata" | "defs" | "style" | "symbol" | "clipPath" | "mask"
            | "linearGradient" | "radialGradient" | "pattern" | "marker" | "filter" => None,
            "path" => {
                let d = child.attribute("d").unwrap_or("");
                Some(BezPath::from_svg(d).map_err(|e| {
                    path_error(source, &name, format!("path data is malformed: {e}"))
                })?)
            }
            "line" => {
                let mut b = BezPath::new();
                b.move_to((num("x1")?, num("y1")?));
                b.line_to((num("x2")?, num("y2")?));
                Some(b)
            }
            "polyline" | "polygon" => {
                let pts: Vec<Point> =
                    svgtypes::PointsParser::from(child.attribute("points").unwrap_or(""))
                        .map(|(x, y)| Point::new(x, y))
                        .collect();
                let mut b = BezPath::new();
                for (k, p) in pts.iter().enumerate() {
                    if k == 0 {
                        b.move_to(*p);
                    } else {
                        b.line_to(*p);
                    }
                }
                if tag == "polygon" && pts.len() > 2 {
                    b.close_path();
                }
                Some(b)
            }
            "rect" => {
                let (x, y, w, h) = (num("x")?, num("y")?, num("width")?, num("height")?);
                if num("rx")? != 0.0 || num("ry")? != 0.0 {
                    return Err(path_error(
                        source,
                        &name,
                        "rounded corners (rx, ry) are not supported",
                    ));
                }
                Some(kurbo::Rect::new(x, y, x + w, y + h).to_path(0.1))
            }
            "circle" => {
                let r = num("r")?;
                Some(kurbo::Circle::new((num("cx")?, num("cy")?), r).to_path(1e-6 * r.max(1e-9)))
            }
            "ellipse" => {
                let (rx, ry) = (num("rx")?, num("ry")?);
                Some(
                    kurbo::Ellipse::new((num("cx")?, num("cy")?), (rx, ry), 0.0)
                        .to_path(1e-6 * rx.max(ry).max(1e-9)),
                )
            }
            other => {
                return Err(path_error(
                    source,
                    &name,
                    format!(
                        "<{other}> is not supported (path, line, polyline, polygon, rect, circle, ellipse, g)"
                    ),
                ));
            }
        };
        if let Some(b) = bez {
            let b = affine * b;
            // Flatten finely in user units; the board tolerance is met for any sane scale.
            let scale = b
                .bounding_box()
                .width()
                .max(b.bounding_box().height())
                .max(1e-9);
            let polylines = flatten(&b, 1e-5 * scale);
            if polylines.is_empty() {
                return Err(path_error(source, &name, "is empty: it draws nothing"));
            }
            out.extend(polylines.into_iter().map(|p| (p, name.clone())));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drawing::Line;

    const BOARD: [f64; 2] = [0.86, 0.56];

    fn mm(text: &str) -> DrawingPath {
        DrawingPath::from_svg(
            text,
            "test.svg",
            Placement::Millimetres {
                origin_board_m: [0.0, 0.0],
            },
        )
        .unwrap()
    }

    fn svg(body: &str) -> String {
        format!(r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 200 200">{body}</svg>"#)
    }

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        dist(a, b) < 1e-9
    }

    /// The distance from `p` to a polyline.
    fn to_polyline(pts: &[[f64; 2]], p: [f64; 2]) -> f64 {
        pts.windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let d = [b[0] - a[0], b[1] - a[1]];
                let l2 = d[0] * d[0] + d[1] * d[1];
                let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0);
                dist(p, [a[0] + t * d[0], a[1] + t * d[1]])
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// A path's points with the placement's centring undone: user units, y down, in mm.
    fn user_points(p: &DrawingPath, centre: [f64; 2]) -> Vec<Vec<[f64; 2]>> {
        p.strokes
            .iter()
            .map(|s| {
                s.points_board_m
                    .iter()
                    .map(|q| [1e3 * q[0] + centre[0], centre[1] - 1e3 * q[1]])
                    .collect()
            })
            .collect()
    }

    #[test]
    fn lines_polylines_polygons_and_rects_give_their_corners() {
        // One element each plus a reference point pinning the bounding box: (0,0)-(100,100).
        let p = mm(&svg(r#"<line x1="0" y1="0" x2="100" y2="100"/>"#));
        let pts = user_points(&p, [50.0, 50.0]);
        assert_eq!(pts.len(), 1);
        assert!(
            close(pts[0][0], [0.0, 0.0]) && close(pts[0][1], [100.0, 100.0]),
            "{pts:?}"
        );
        // Board frame: y up, so the SVG's (0, 0) is the top-left.
        assert!(close(p.strokes[0].points_board_m[0], [-0.05, 0.05]));
        let p = mm(&svg(r#"<polyline points="0,0 100,0 100,50"/>"#));
        let pts = user_points(&p, [50.0, 25.0]);
        assert_eq!(pts[0].len(), 3);
        assert!(close(pts[0][2], [100.0, 50.0]));
        let p = mm(&svg(r#"<polygon points="0 0 100 0 50 80"/>"#));
        let pts = user_points(&p, [50.0, 40.0]);
        assert_eq!(pts[0].len(), 4, "closed: back to the start");
        assert!(close(pts[0][3], [0.0, 0.0]) && p.strokes[0].is_closed());
        let p = mm(&svg(r#"<rect x="10" y="20" width="100" height="50"/>"#));
        let pts = user_points(&p, [60.0, 45.0]);
        for c in [[10.0, 20.0], [110.0, 20.0], [110.0, 70.0], [10.0, 70.0]] {
            assert!(pts[0].iter().any(|q| close(*q, c)), "{c:?} in {pts:?}");
        }
        assert!((p.length_m() - 0.3).abs() < 1e-9);
    }

    #[test]
    fn circles_ellipses_and_arcs_lie_on_their_curves() {
        let p = mm(&svg(r#"<circle cx="100" cy="100" r="40"/>"#));
        let pts = user_points(&p, [100.0, 100.0]);
        for q in &pts[0] {
            let r = (q[0] - 100.0).hypot(q[1] - 100.0);
            assert!((r - 40.0).abs() < 0.05, "{r}");
        }
        assert!((p.length_m() - 2.0 * PI * 0.040).abs() < 1e-4);
        let p = mm(&svg(r#"<ellipse cx="0" cy="0" rx="60" ry="20"/>"#));
        for q in &user_points(&p, [0.0, 0.0])[0] {
            let e = (q[0] / 60.0).powi(2) + (q[1] / 20.0).powi(2);
            assert!((e - 1.0).abs() < 3e-3, "{e}");
        }
        // A half circle by an arc, absolute and relative: from (0,50) to (100,50), radius 50.
        for d in ["M 0 50 A 50 50 0 0 1 100 50", "m 0 50 a 50 50 0 0 1 100 0"] {
            let p = mm(&svg(&format!(r#"<path d="{d}"/>"#)));
            // The bounding box is (0,0)-(100,50): sweep 1 runs through y = 0 (SVG up).
            let pts = user_points(&p, [50.0, 25.0]);
            for q in &pts[0] {
                let r = (q[0] - 50.0).hypot(q[1] - 50.0);
                // kurbo's path parser approximates arcs by cubics to 0.1 user units.
                assert!((r - 50.0).abs() < 0.1 && q[1] <= 50.0 + 1e-9, "{d}: {q:?}");
            }
            assert!(close(pts[0][0], [0.0, 50.0]) && close(*pts[0].last().unwrap(), [100.0, 50.0]));
        }
    }

    #[test]
    fn path_commands_absolute_and_relative_agree() {
        // The same square-ish shape with H, V, L, Z and their relative forms, then a cubic
        // and a quadratic whose end points and midpoints are known.
        let a = mm(&svg(r#"<path d="M10 10 H 110 V 60 L 10 60 Z"/>"#));
        let b = mm(&svg(r#"<path d="m10 10 h 100 v 50 l -100 0 z"/>"#));
        assert_eq!(a.strokes.len(), 1);
        for (p, q) in a.strokes[0]
            .points_board_m
            .iter()
            .zip(&b.strokes[0].points_board_m)
        {
            assert!(close(*p, *q));
        }
        // Cubic (0,0) (0,100) (100,100) (100,0): at t = 1/2 the point is (50, 75).
        let c = mm(&svg(r#"<path d="M0 0 C 0 100 100 100 100 0"/>"#));
        let pts = user_points(&c, [50.0, 37.5]);
        let mid = to_polyline(&pts[0], [50.0, 75.0]);
        assert!(mid < 0.05, "{mid}");
        // Quadratic (0,0) (50,100) (100,0) and its smooth continuation T: peak (50, 50).
        let q = mm(&svg(r#"<path d="M0 0 Q 50 100 100 0 T 200 0"/>"#));
        let pts = user_points(&q, [100.0, 0.0]);
        let peak = to_polyline(&pts[0], [50.0, 50.0]);
        let trough = to_polyline(&pts[0], [150.0, -50.0]);
        assert!(peak < 0.05 && trough < 0.05, "{peak} {trough}");
        // Two subpaths: two strokes (pen up between them).
        let two = mm(&svg(r#"<path d="M0 0 L 10 0 M 0 20 l 10 0"/>"#));
        assert_eq!(two.strokes.len(), 2);
    }

    #[test]
    fn transforms_nest_and_compose() {
        // translate(100, 0) then rotate(90) about the origin: (10, 0) -> (0, 10) -> (100, 10);
        // the group scales by 2 first: (100, 10) -> (200, 20).
        let p = mm(&svg(
            r#"<g transform="scale(2)"><line transform="translate(100,0) rotate(90)" x1="0" y1="0" x2="10" y2="0"/></g><line x1="0" y1="0" x2="0" y2="0.001"/>"#,
        ));
        // The reference line pins the bounding box at (0, 0)-(200, 20).
        let pts = user_points(&p, [100.0, 10.0]);
        assert!(
            close(pts[0][0], [200.0, 0.0]) && close(pts[0][1], [200.0, 20.0]),
            "{pts:?}"
        );
        let m = mm(&svg(
            r#"<line transform="matrix(1 0 0 1 5 7) skewX(45)" x1="0" y1="10" x2="0" y2="0"/><line x1="0" y1="0" x2="0.001" y2="0"/>"#,
        ));
        // skewX(45): (0,10) -> (10,10); then translate (5,7): (15,17). Box (0,0)-(15,17).
        let pts = user_points(&m, [7.5, 8.5]);
        assert!(
            close(pts[0][0], [15.0, 17.0]) && close(pts[0][1], [5.0, 7.0]),
            "{pts:?}"
        );
    }

    #[test]
    fn fit_placement_scales_the_longer_side() {
        let p = DrawingPath::from_svg(
            &svg(r#"<rect x="0" y="0" width="40" height="20"/>"#),
            "r.svg",
            Placement::Fit {
                origin_board_m: [0.1, -0.05],
                size_m: 0.2,
            },
        )
        .unwrap();
        let xs: Vec<f64> = p.strokes[0].points_board_m.iter().map(|q| q[0]).collect();
        let ys: Vec<f64> = p.strokes[0].points_board_m.iter().map(|q| q[1]).collect();
        let span = |v: &[f64]| {
            v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - v.iter().cloned().fold(f64::INFINITY, f64::min)
        };
        assert!((span(&xs) - 0.2).abs() < 1e-12 && (span(&ys) - 0.1).abs() < 1e-12);
        assert!((xs.iter().sum::<f64>() / xs.len() as f64 - 0.1).abs() < 0.03);
        assert_eq!(p.name, "r.svg");
    }

    #[test]
    fn bad_elements_and_paths_off_the_board_are_errors_naming_them() {
        let place = Placement::Millimetres {
            origin_board_m: [0.0, 0.0],
        };
        let err = |t: &str| {
            DrawingPath::from_svg(t, "bad.svg", place)
                .unwrap_err()
                .to_string()
        };
        let e = err(&svg(r#"<text id="t1">hi</text>"#));
        assert!(
            e.contains("bad.svg") && e.contains("<text id=\"t1\">"),
            "{e}"
        );
        let e = err(&svg(r#"<path id="p7" d="M 0 0 L 10 zz"/>"#));
        assert!(
            e.contains("<path id=\"p7\">") && e.contains("malformed"),
            "{e}"
        );
        let e = err(&svg(r#"<line x1="0" y1="0" x2="ten" y2="0"/>"#));
        assert!(e.contains("<line> #1") && e.contains("x2"), "{e}");
        let e = err(&svg(r#"<circle id="c" transform="rotate(oops)" r="3"/>"#));
        assert!(
            e.contains("<circle id=\"c\">") && e.contains("transform"),
            "{e}"
        );
        let e = err(&svg(""));
        assert!(e.contains("empty"), "{e}");
        let e = err("<html/>");
        assert!(e.contains("not <svg>"), "{e}");
        // A 1 m line does not fit the 0.86 m board.
        let long = mm(&svg(r#"<line id="long" x1="0" y1="0" x2="1000" y2="0"/>"#));
        let e = long.validate(BOARD, 0.0, 0.002).unwrap_err().to_string();
        assert!(
            e.contains("<line id=\"long\">") && e.contains("leaves the board"),
            "{e}"
        );
    }

    #[test]
    fn sharp_corners_and_overlaps_are_errors_naming_the_element() {
        // A hairpin: 170 deg turn.
        let pin = mm(&svg(r#"<polyline id="pin" points="0,0 100,0 0,18"/>"#));
        let e = pin.validate(BOARD, 0.0, 0.002).unwrap_err().to_string();
        assert!(
            e.contains("<polyline id=\"pin\">") && e.contains("corner"),
            "{e}"
        );
        // A square's 90 deg corners are fine; so is the built-in circle closing on itself.
        let sq = DrawingPath::builtin("square", &line()).unwrap();
        sq.validate(BOARD, 0.0, 0.01).unwrap();
        DrawingPath::builtin("circle", &line())
            .unwrap()
            .validate(BOARD, 0.0, 0.01)
            .unwrap();
        DrawingPath::builtin("wave", &line())
            .unwrap()
            .validate(BOARD, 0.0, 0.01)
            .unwrap();
        DrawingPath::builtin("line", &line())
            .unwrap()
            .validate(BOARD, 0.0, 0.01)
            .unwrap();
        // A figure crossing itself (right-angle corners only): its last leg crosses its first.
        let cross = mm(&svg(
            r#"<polyline id="x" points="0,50 100,50 100,0 50,0 50,100"/>"#,
        ));
        let e = cross.validate(BOARD, 0.0, 0.002).unwrap_err().to_string();
        assert!(
            e.contains("<polyline id=\"x\">") && e.contains("overlaps"),
            "{e}"
        );
        // Two strokes drawn over each other.
        let twice = mm(&svg(
            r#"<line id="a" x1="0" y1="0" x2="100" y2="0"/><line id="b" x1="0" y1="1" x2="100" y2="1"/>"#,
        ));
        let e = twice.validate(BOARD, 0.0, 0.002).unwrap_err().to_string();
        assert!(
            e.contains("<line id=\"a\">") && e.contains("<line id=\"b\">"),
            "{e}"
        );
        // Parallel strokes more than an ink width apart are not an overlap.
        let apart = mm(&svg(
            r#"<line x1="0" y1="0" x2="100" y2="0"/><line x1="0" y1="5" x2="100" y2="5"/>"#,
        ));
        apart.validate(BOARD, 0.0, 0.002).unwrap();
    }

    #[test]
    fn a_stroke_is_walked_by_arc_length_projected_onto_and_cut_at_its_corners() {
        let sq = DrawingPath::builtin("square", &line()).unwrap();
        let s = &sq.strokes[0];
        let h = 0.5 * SQUARE_SIDE_M;
        assert_eq!(s.arc_lengths_m(), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        // Points and directions by arc length (a vertex belongs to the side after it).
        let p = s.point_at(0.3);
        assert!(
            (p[0] - h).abs() < 1e-12 && (p[1] - (0.05 - h)).abs() < 1e-12,
            "{p:?}"
        );
        assert!((s.direction_at_rad(0.1) - 0.0).abs() < 1e-12);
        assert!((s.direction_at_rad(0.25) - 0.5 * PI).abs() < 1e-12);
        assert!((s.direction_at_rad(0.9) + 0.5 * PI).abs() < 1e-12);
        assert_eq!(s.point_at(-1.0), [-h, -h]);
        assert_eq!(s.point_at(9.0), [-h, -h]);
        // Four corners of 90 deg at a 30 deg threshold; none above 100 deg.
        assert_eq!(s.corners_m(30f64.to_radians()), vec![0.25, 0.5, 0.75]);
        assert!(s.corners_m(100f64.to_radians()).is_empty());
        // Projection: across is positive to the left (inside this counter-clockwise square).
        let (along, across) = s.project([h - 0.01, -h + 0.1], 0.2, 0.5);
        assert!((along - 0.35).abs() < 1e-12 && (across - 0.01).abs() < 1e-12);
        // Only the window is searched: near the start of the closed stroke the same point
        // is at arc 0 from the first side, at arc 1 from the last.
        let (a0, _) = s.project([-h + 0.001, -h + 0.0005], -0.03, 0.06);
        let (a1, _) = s.project([-h + 0.001, -h + 0.0005], 0.94, 1.03);
        assert!((a0 - 0.001).abs() < 1e-12, "{a0}");
        assert!((a1 - (1.0 - 0.0005)).abs() < 1e-12, "{a1}");
        // Before the first segment the projection runs on along it.
        let l = DrawingPath::builtin("line", &line()).unwrap();
        let (a, c) = l.strokes[0].project([-0.32, 0.004], -1.0, 1.0);
        assert!((a + 0.02).abs() < 1e-12 && (c - 0.004).abs() < 1e-12);
        // The flattened circle has no corner at 30 deg.
        let c = DrawingPath::builtin("circle", &line()).unwrap();
        assert!(c.strokes[0].corners_m(30f64.to_radians()).is_empty());
    }

    fn line() -> Line {
        Line {
            start_board_m: [-0.3, 0.0],
            angle_rad: 0.0,
            length_m: 0.6,
        }
    }

    #[test]
    fn the_mask_of_a_circle_covers_its_circumference_times_the_ink_width() {
        let c = DrawingPath::builtin("circle", &line()).unwrap();
        assert!((c.length_m() - 2.0 * PI * CIRCLE_RADIUS_M).abs() < 1e-4);
        for w in [0.002, 0.005, 0.01] {
            let mask = c.mask(BOARD, w, 0.001).unwrap();
            let area = mask.count() as f64 * 1e-6;
            let want = 2.0 * PI * CIRCLE_RADIUS_M * w;
            assert!((area / want - 1.0).abs() < 0.02, "w {w}: {area} vs {want}");
        }
        // The built-in line's mask is the task's line mask, pixel for pixel.
        let l = DrawingPath::builtin("line", &line()).unwrap();
        let mut m = BoardMask::empty(BOARD, 0.001).unwrap();
        m.stroke([-0.3, 0.0], [0.3, 0.0], 0.004);
        assert_eq!(l.mask(BOARD, 0.004, 0.001).unwrap(), m);
        assert!(DrawingPath::builtin("spiral", &line()).is_err());
    }

    #[test]
    fn the_curvature_before_a_point_is_the_circles_and_a_lines_is_zero() {
        let c = DrawingPath::builtin("circle", &line()).unwrap();
        let st = &c.strokes[0];
        for s in [0.05, 0.3, st.length_m()] {
            let k = st.curvature_before(s, 0.01);
            // Read off the flattened circle, whose points bend the three-point circle a little.
            assert!((k * CIRCLE_RADIUS_M - 1.0).abs() < 0.1, "s {s}: {k}");
        }
        // Too close to the start for two chords behind.
        assert_eq!(st.curvature_before(0.015, 0.01), 0.0);
        let l = DrawingPath::builtin("line", &line()).unwrap();
        assert_eq!(l.strokes[0].curvature_before(0.6, 0.01), 0.0);
    }

    #[test]
    fn the_curvature_ahead_is_the_circles_a_lines_zero_and_stops_at_a_corner() {
        let c = DrawingPath::builtin("circle", &line()).unwrap();
        let st = &c.strokes[0];
        for s in [0.0, 0.3, st.length_m() - 0.02] {
            let k = st.curvature_ahead(s, 0.01, 0.0, st.length_m());
            assert!((k * CIRCLE_RADIUS_M - 1.0).abs() < 0.1, "s {s}: {k}");
        }
        // Less than a quarter chord left before `hi`.
        assert_eq!(st.curvature_ahead(0.3, 0.01, 0.0, 0.302), 0.0);
        let l = DrawingPath::builtin("line", &line()).unwrap();
        assert_eq!(l.strokes[0].curvature_ahead(0.3, 0.01, 0.0, 0.6), 0.0);
        // A square's side up to its corner reads straight; across the corner it would not.
        let sq = DrawingPath::builtin("square", &line()).unwrap();
        let st = &sq.strokes[0];
        let corner = st.corners_m(0.5)[0];
        assert_eq!(st.curvature_ahead(corner - 0.008, 0.01, 0.0, corner), 0.0);
        assert!(st.curvature_ahead(corner - 0.005, 0.01, 0.0, st.length_m()) > 10.0);
    }

    #[test]
    fn chord_points_lie_outside_a_curve_so_the_chords_run_on_it_on_average() {
        let c = DrawingPath::builtin("circle", &line()).unwrap();
        let st = &c.strokes[0];
        let (r, h, len) = (CIRCLE_RADIUS_M, 0.01, st.length_m());
        for s in [0.05, 0.2, 0.4] {
            let p = st.chord_point_at(s, h, 0.0, len);
            let q = st.point_at(s);
            // Out by kappa h^2 / 12, to the curvature read off the flattened circle (its
            // points lie up to 0.05 mm inside the circle, which bends the three-point circle).
            let want = h * h / (12.0 * r);
            let out = p[0].hypot(p[1]) - q[0].hypot(q[1]);
            assert!((out - want).abs() < 0.15 * want, "s {s}: {out} vs {want}");
            // The chord between two such points lies, on average, where the stroke itself
            // runs (the flattened circle, which the goal mask is drawn from).
            let b = st.chord_point_at(s + h, h, 0.0, len);
            let mean: f64 = (0..=100)
                .map(|k| {
                    let t = k as f64 / 100.0;
                    let x = [p[0] + t * (b[0] - p[0]), p[1] + t * (b[1] - p[1])];
                    let y = st.point_at(s + t * h);
                    x[0].hypot(x[1]) - y[0].hypot(y[1])
                })
                .sum::<f64>()
                / 101.0;
            assert!(
                mean.abs() < 0.15 * want,
                "s {s}: chord mean {mean} vs {want}"
            );
        }
        // A straight stroke, and a window too short for a curvature, give the point itself.
        let l = DrawingPath::builtin("line", &line()).unwrap();
        assert_eq!(
            l.strokes[0].chord_point_at(0.3, h, 0.0, 0.6),
            l.strokes[0].point_at(0.3)
        );
        assert_eq!(st.chord_point_at(0.2, h, 0.198, 0.202), st.point_at(0.2));
    }
}
