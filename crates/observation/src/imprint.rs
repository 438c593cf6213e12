//! Imprint extraction: the membrane points that lie on the tool.
//!
//! Rules (paper, appendix "Observation Model Implementation"):
//! 1. candidates: pixels of either membrane deformed inward by at least `min_deformation_m`
//!    (3 mm), with a valid reference depth;
//! 2. keep the `top_fraction` (10 %) of the candidates with the largest deformation, both
//!    membranes pooled (ties broken in pixel order, left membrane first);
//! 3. subsample evenly to at most `max_points` (our addition, for speed);
//! 4. deproject each kept pixel along its camera ray to depth `rest - deformation`, into the grasp
//!    frame;
//! 5. keep the largest single-linkage cluster at `cluster_radius_m` (15 mm) in the grasp y-z
//!    plane: points farther than that from the cluster are noise.
//!
//! Pooled maps (the controller's 25x20 predictions) are upsampled bilinearly to the reference's
//! size *lazily*: a bilinear value is a convex combination of its four source samples, so a block
//! of output pixels whose four corners are all below the threshold cannot hold a candidate and is
//! never interpolated.
//!
//! # Cost
//!
//! The extraction runs 200 times a control step, so it keeps its working set small and touches
//! the maps as few times as it can, with the result of the rules above bit for bit (tested
//! against a straightforward implementation, `tests/imprint_reference.rs`):
//! - the candidates are counted into a histogram of their values' bits in a first pass, which
//!   fixes the bin that holds the top fraction's threshold; a second pass keeps only the pixels
//!   from that bin up (a few hundred of thousands), and the threshold is the selection within
//!   the one bin;
//! - the second pass visits only the blocks whose corners reach that bin; blocks whose pixels
//!   all have a valid reference depth are not checked pixel by pixel;
//! - rays of a pinhole camera are a column term and a row term (2.5 KB instead of a 0.6 MB
//!   table per membrane);
//! - all candidates are kept only when the ICP start needs its axis from them
//!   ([`ImprintExtractor::extract_with`]); a warm-started estimate does not.

use crate::config::ImprintConfig;
use crate::error::{Error, Result};
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, UnitQuat, Vector3};
use membrane_core::processing::{Reference, bilinear_nan_aware, bilinear_source};
use membrane_core::{CameraInfo, DeformationMap, DepthFrame};
use membrane_scene::GripperModel;

/// The camera rays of a rest surface, with unit z.
#[derive(Debug, Clone)]
enum Rays {
    /// `ray(u, v) = (x[u], y[v], 1)`: a pinhole camera, as [`CameraInfo::ray`] is.
    Separable { x: Vec<f64>, y: Vec<f64> },
    /// One ray per pixel, for a camera model whose rays do not separate.
    Table(Vec<[f64; 3]>),
}

/// The undeformed membrane seen by one camera: per pixel, its ray and rest depth.
#[derive(Debug, Clone)]
pub struct RestSurface {
    width: usize,
    height: usize,
    /// Per pixel the ray with unit z (so `ray * depth` is the point), camera frame.
    rays: Rays,
    /// Per pixel the rest z-depth, metres; `NaN` where the membrane is not seen.
    rest_depth_m: Vec<f32>,
}

impl RestSurface {
    /// From a camera model whose size matches the maps (a cropped model, see
    /// [`CameraInfo::cropped`]) and its rest depth image (`NaN` or `<= 0` invalid).
    pub fn new(camera: &CameraInfo, rest_depth_m: &[f32]) -> Result<Self> {
        let (w, h) = (camera.width, camera.height);
        if rest_depth_m.len() != w * h {
            return Err(Error::InvalidParameter {
                field: "rest depth".to_owned(),
                reason: format!("expected {} values, got {}", w * h, rest_depth_m.len()),
            });
        }
        let mut table = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let r = camera.ray(u as f64, v as f64);
                table.push([r.x, r.y, r.z]);
            }
        }
        // Kept as two short vectors when every ray is (x[u], y[v], 1) to the bit.
        let x: Vec<f64> = table.iter().take(w).map(|r| r[0]).collect();
        let y: Vec<f64> = table.iter().step_by(w.max(1)).map(|r| r[1]).collect();
        let separable = table.iter().enumerate().all(|(i, r)| {
            r[0].to_bits() == x[i % w].to_bits()
                && r[1].to_bits() == y[i / w].to_bits()
                && r[2] == 1.0
        });
        let rays = if separable {
            Rays::Separable { x, y }
        } else {
            Rays::Table(table)
        };
        let rest_depth_m = rest_depth_m
            .iter()
            .map(|&d| {
                if d.is_finite() && d > 0.0 {
                    d
                } else {
                    f32::NAN
                }
            })
            .collect();
        Ok(Self {
            width: w,
            height: h,
            rays,
            rest_depth_m,
        })
    }
    /// From the processing chain's [`Reference`] of cropped frames and the matching cropped
    /// camera model (`CropWindow::camera_info`).
    pub fn from_reference(camera: &CameraInfo, reference: &Reference) -> Result<Self> {
        if (reference.width(), reference.height()) != (camera.width, camera.height) {
            return Err(Error::InvalidParameter {
                field: "reference".to_owned(),
                reason: format!(
                    "reference {}x{} does not match camera {}x{}",
                    reference.width(),
                    reference.height(),
                    camera.width,
                    camera.height
                ),
            });
        }
        Self::new(camera, reference.depth_m())
    }

    /// From a full reference frame and its camera, cropped to `width x height` at `(u0, v0)`
    /// (the processing chain's crop window).
    pub fn from_frame(
        camera: &CameraInfo,
        reference: &DepthFrame,
        u0: usize,
        v0: usize,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        if reference.width != camera.width
            || reference.height != camera.height
            || u0 + width > reference.width
            || v0 + height > reference.height
        {
            return Err(Error::InvalidParameter {
                field: "reference frame".to_owned(),
                reason: format!(
                    "frame {}x{} with camera {}x{} cannot hold a {width}x{height} crop at ({u0}, {v0})",
                    reference.width, reference.height, camera.width, camera.height
                ),
            });
        }
        let mut crop = Vec::with_capacity(width * height);
        for v in v0..v0 + height {
            let row = v * reference.width;
            crop.extend_from_slice(&reference.depth_m[row + u0..row + u0 + width]);
        }
        Self::new(&camera.cropped(u0, v0, width, height), &crop)
    }

    /// The nominal rest surface of [`GripperModel`]'s bubble: every pixel's ray cast against
    /// the cap of [`membrane_scene::BubbleGeometry`] (the shape the simulator's membranes rest
    /// in), seen from the camera `camera_depth_m` behind the plate (camera axes parallel to the
    /// footprint frame). Rays that cross the plate outside the footprint are invalid.
    pub fn nominal(gripper: &GripperModel, camera: &CameraInfo) -> Result<Self> {
        let geometry = gripper.bubble;
        let mut depth = Vec::with_capacity(camera.width * camera.height);
        for v in 0..camera.height {
            for u in 0..camera.width {
                let r = camera.ray(u as f64, v as f64);
                let hit = geometry.rest_hit(r.x, r.y);
                depth.push(hit.map_or(f32::NAN, |(t, _, _)| t as f32));
            }
        }
        Self::new(camera, &depth)
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Rest depth of pixel `(u, v)`, `None` outside or where invalid.
    pub fn rest_depth_m(&self, u: usize, v: usize) -> Option<f32> {
        (u < self.width && v < self.height)
            .then(|| self.rest_depth_m[v * self.width + u])
            .filter(|d| d.is_finite())
    }

    /// The membrane point of pixel index `i` deformed by `deformation_m`, camera frame.
    #[inline]
    pub fn deproject(&self, i: usize, deformation_m: f32) -> Point3 {
        let r = match &self.rays {
            Rays::Separable { x, y } => [x[i % self.width], y[i / self.width], 1.0],
            Rays::Table(t) => t[i],
        };
        let z = f64::from(self.rest_depth_m[i]) - f64::from(deformation_m);
        Point3::new(r[0] * z, r[1] * z, r[2] * z)
    }
}
/// One output axis of the lazy bilinear upsampler: runs of output pixels sharing source samples.
#[derive(Debug, Clone)]
struct Axis {
    /// `(start, end, i0, i1)`: output pixels `start..end` interpolate between samples i0, i1.
    runs: Vec<(usize, usize, usize, usize)>,
    /// Weight of sample `i1` per output pixel.
    weight: Vec<f32>,
}

impl Axis {
    /// Source coordinates of `membrane_core::processing::upsample_bilinear` (PyTorch's
    /// `align_corners=False`), from the same function so the values agree bit for bit.
    fn new(src: usize, dst: usize) -> Self {
        let mut runs: Vec<(usize, usize, usize, usize)> = Vec::new();
        let mut weight = Vec::with_capacity(dst);
        for o in 0..dst {
            let (i0, i1, w) = bilinear_source(o, dst, src);
            weight.push(w);
            match runs.last_mut() {
                Some(r) if r.2 == i0 && r.3 == i1 => r.1 = o + 1,
                _ => runs.push((o, o + 1, i0, i1)),
            }
        }
        Self { runs, weight }
    }
}

/// The largest finite value of four, `NaN` when none is finite.
#[inline]
fn finite_max4(a: f32, b: f32, c: f32, d: f32) -> f32 {
    // `f32::max` returns the other operand when one is NaN; a finite maximum of all four is
    // the finite maximum (a NaN or -inf corner is below it), otherwise filter them.
    let m = a.max(b).max(c.max(d));
    if m.is_finite() {
        return m;
    }
    let f = |v: f32| if v.is_finite() { v } else { f32::NAN };
    f(a).max(f(b)).max(f(c).max(f(d)))
}

/// Most column runs the block walk considers (a 256-sample-wide source; the pooled maps are 25).
const MAX_COLUMN_RUNS: usize = 256;

/// Validity of a block's reference depths: every pixel valid, none, or some.
const BLOCK_ALL_VALID: u8 = 0;
const BLOCK_NONE_VALID: u8 = 1;
const BLOCK_SOME_VALID: u8 = 2;

/// Bilinear upsampling from the pooled size to the full map size, evaluated only where a
/// value can reach a threshold.
#[derive(Debug, Clone)]
pub struct LazyUpsampler {
    src_width: usize,
    src_height: usize,
    cols: Axis,
    rows: Axis,
}

impl LazyUpsampler {
    /// An upsampler from `src_width x src_height` to `dst_width x dst_height`.
    ///
    /// Source widths above 256 samples are not supported by the block walk (pixels beyond it
    /// are never reported); the pooled maps are 25 wide.
    pub fn new(src_width: usize, src_height: usize, dst_width: usize, dst_height: usize) -> Self {
        Self {
            src_width,
            src_height,
            cols: Axis::new(src_width, dst_width),
            rows: Axis::new(src_height, dst_height),
        }
    }

    /// Source size `(width, height)`.
    pub fn src_size(&self) -> (usize, usize) {
        (self.src_width, self.src_height)
    }

    /// Output size `(width, height)`.
    pub fn dst_size(&self) -> (usize, usize) {
        (self.cols.weight.len(), self.rows.weight.len())
    }

    /// Number of blocks (row runs x column runs) of output pixels sharing four source samples.
    fn blocks(&self) -> usize {
        self.rows.runs.len() * self.cols.runs.len()
    }

    /// Each block's largest finite corner (`NaN` where none is finite), row runs outer, into
    /// `out`; returns the largest of them.
    fn block_max(&self, src: &[f32], out: &mut Vec<f32>) -> Option<f32> {
        out.clear();
        let sw = self.src_width;
        let mut max = f32::NAN;
        for &(_, _, j0, j1) in &self.rows.runs {
            let (r0, r1) = (&src[j0 * sw..(j0 + 1) * sw], &src[j1 * sw..(j1 + 1) * sw]);
            for &(_, _, i0, i1) in &self.cols.runs {
                let m = finite_max4(r0[i0], r0[i1], r1[i0], r1[i1]);
                max = max.max(m);
                out.push(m);
            }
        }
        (!max.is_nan()).then_some(max)
    }

    /// Per block of `rest` (a surface of the output size), whether its pixels' reference
    /// depths are all valid, none or some ([`BLOCK_ALL_VALID`], ...), row runs outer.
    fn block_validity(&self, rest: &RestSurface) -> Vec<u8> {
        let dw = self.cols.weight.len();
        let mut out = Vec::with_capacity(self.blocks());
        for &(v0, v1, _, _) in &self.rows.runs {
            for &(u0, u1, _, _) in &self.cols.runs {
                let valid = (v0..v1)
                    .flat_map(|v| (u0..u1).map(move |u| v * dw + u))
                    .filter(|&i| rest.rest_depth_m[i].is_finite())
                    .count();
                out.push(if valid == (v1 - v0) * (u1 - u0) {
                    BLOCK_ALL_VALID
                } else if valid == 0 {
                    BLOCK_NONE_VALID
                } else {
                    BLOCK_SOME_VALID
                });
            }
        }
        out
    }

    /// Calls `f(output_index, value)` for every output pixel whose bilinear value is at least
    /// `threshold`, in row-major order, visiting only the blocks whose `block_max` (see
    /// [`LazyUpsampler::block_max`]) reaches it. With `valid` (a block validity of
    /// [`LazyUpsampler::block_validity`] and the reference depths), pixels without a valid
    /// reference depth are skipped.
    #[inline]
    fn walk(
        &self,
        src: &[f32],
        block_max: &[f32],
        threshold: f32,
        valid: Option<(&[u8], &[f32])>,
        mut f: impl FnMut(usize, f32),
    ) {
        let sw = self.src_width;
        let dw = self.cols.weight.len();
        let nk = self.cols.runs.len();
        // The live column runs of a row run, and whether their pixels need a validity check.
        let mut live = [(0u16, false); MAX_COLUMN_RUNS];
        for (r, &(v_start, v_end, j0, j1)) in self.rows.runs.iter().enumerate() {
            let mut n_live = 0;
            let maxima = &block_max[r * nk..(r + 1) * nk];
            for (k, &m) in maxima.iter().enumerate().take(MAX_COLUMN_RUNS) {
                if m >= threshold {
                    let class = valid.map_or(BLOCK_ALL_VALID, |(c, _)| c[r * nk + k]);
                    if class != BLOCK_NONE_VALID {
                        live[n_live] = (k as u16, class == BLOCK_SOME_VALID);
                        n_live += 1;
                    }
                }
            }
            if n_live == 0 {
                continue;
            }
            let (r0, r1) = (&src[j0 * sw..(j0 + 1) * sw], &src[j1 * sw..(j1 + 1) * sw]);
            for v in v_start..v_end {
                let wv = self.rows.weight[v];
                let row = v * dw;
                for &(k, check) in &live[..n_live] {
                    let (u_start, u_end, i0, i1) = self.cols.runs[usize::from(k)];
                    let (a, b, c, d) = (r0[i0], r0[i1], r1[i0], r1[i1]);
                    // The processing chain's blend (vertical, then horizontal; with a NaN
                    // corner the finite corners' weights renormalised), the column-independent
                    // operations once per row.
                    let top = a + wv * (c - a);
                    let bottom = b + wv * (d - b);
                    let span = bottom - top;
                    let weights = &self.cols.weight[u_start..u_end];
                    // Corners of moderate size cannot blend to NaN: no per-pixel fallback.
                    let plain = [a, b, c, d].iter().all(|x| x.abs() < 1e30);
                    if plain && !check {
                        for (u, &wu) in (u_start..u_end).zip(weights) {
                            let val = top + wu * span;
                            if val >= threshold {
                                f(row + u, val);
                            }
                        }
                        continue;
                    }
                    let rest = valid.map(|(_, rest)| rest).filter(|_| check);
                    for (u, &wu) in (u_start..u_end).zip(weights) {
                        let mut val = top + wu * span;
                        if val.is_nan() {
                            val = bilinear_nan_aware(a, b, c, d, wu, wv);
                        }
                        if val >= threshold && rest.is_none_or(|rest| rest[row + u].is_finite()) {
                            f(row + u, val);
                        }
                    }
                }
            }
        }
    }

    /// Calls `f(output_index, value)` for every output pixel whose bilinear value (exactly
    /// that of `membrane_core::processing::upsample_bilinear`) is at least `threshold`, in
    /// row-major order. Returns the largest finite source sample.
    ///
    /// A block of output pixels between four source samples is skipped when its finite
    /// corners are all below the threshold: every value in it is a convex combination of them.
    pub fn for_each_at_least(
        &self,
        src: &[f32],
        threshold: f32,
        f: impl FnMut(usize, f32),
    ) -> Option<f32> {
        let mut block_max = Vec::with_capacity(self.blocks());
        let max = self.block_max(src, &mut block_max);
        self.walk(src, &block_max, threshold, None, f);
        max
    }
}

/// The deformation maps of one state, left then right.
#[derive(Debug, Clone, Copy)]
pub enum Deformation<'a> {
    /// Full-resolution maps, the size of the rest surfaces (175x140).
    Full([&'a DeformationMap; 2]),
    /// Pooled maps (25x20), upsampled bilinearly to the rest surfaces' size.
    Pooled([&'a DeformationMap; 2]),
}

/// Bit of [`Candidate::pixel`] that says the right membrane.
const RIGHT_BIT: u32 = 1 << 31;

/// A deformed pixel: 8 bytes, so the candidate list stays small.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// The pixel index, [`RIGHT_BIT`] set on the right membrane.
    pixel: u32,
    deformation_m: f32,
}

impl Candidate {
    fn side(&self) -> usize {
        usize::from(self.pixel & RIGHT_BIT != 0)
    }

    fn index(&self) -> usize {
        (self.pixel & !RIGHT_BIT) as usize
    }
}

/// Bins of [`Histogram`].
const HISTOGRAM_BINS: usize = 1024;
/// Low bits of a value's order key that one bin spans: 1024 bins of 2^15 keys cover four
/// octaves above the threshold (3 to 48 mm at 3 mm); larger values share the last bin.
const HISTOGRAM_SHIFT: u32 = 15;

/// A histogram of values at least a positive `threshold`, by the high bits of the values'
/// bit patterns (which order like the values for positive floats): which bin holds the `k`-th
/// largest, so that the selection runs on that bin's values only.
#[derive(Debug)]
struct Histogram<'a> {
    base: u32,
    bins: &'a mut [u32],
}

impl<'a> Histogram<'a> {
    /// An empty histogram of values from `threshold` (positive, finite) up in `bins` (resized
    /// to [`HISTOGRAM_BINS`]).
    fn new(threshold: f32, bins: &'a mut Vec<u32>) -> Self {
        debug_assert!(threshold > 0.0 && threshold.is_finite());
        bins.clear();
        bins.resize(HISTOGRAM_BINS, 0);
        Self {
            base: threshold.to_bits(),
            bins,
        }
    }

    /// The bin of `v >= threshold`.
    #[inline]
    fn bin(&self, v: f32) -> usize {
        ((v.to_bits().wrapping_sub(self.base) >> HISTOGRAM_SHIFT) as usize).min(HISTOGRAM_BINS - 1)
    }

    /// Number of values added.
    fn count(&self) -> usize {
        self.bins.iter().map(|&b| b as usize).sum()
    }

    #[inline]
    fn add(&mut self, v: f32) {
        let b = self.bin(v);
        self.bins[b] += 1;
    }

    /// The bin that holds the `k`-th largest value (`1 <= k <=` the count, searched down from
    /// the bin of `max`, an upper bound of the values), and how many values lie above it.
    fn locate(&self, k: usize, max: f32) -> (usize, usize) {
        let mut above = 0usize;
        // One bin above `max`'s: a rounded blend may pass its largest corner by an ulp.
        let mut bin = if max >= f32::from_bits(self.base) {
            (self.bin(max) + 1).min(HISTOGRAM_BINS - 1)
        } else {
            HISTOGRAM_BINS - 1
        };
        loop {
            let here = self.bins[bin] as usize;
            if above + here >= k || bin == 0 {
                return (bin, above);
            }
            above += here;
            bin -= 1;
        }
    }

    /// The smallest value of bin `bin`.
    fn lower_edge(&self, bin: usize) -> f32 {
        f32::from_bits(self.base + ((bin as u32) << HISTOGRAM_SHIFT))
    }
}

/// The `j`-th largest of `values` (`1 <= j <= len`): what `select_nth_unstable` puts at
/// `len - j`.
fn jth_largest(values: &mut [f32], j: usize) -> f32 {
    let m = values.len();
    *values
        .select_nth_unstable_by(m - j, |a, b| a.total_cmp(b))
        .1
}

/// Reusable buffers of the imprint extraction.
#[derive(Debug, Clone, Default)]
pub struct ImprintScratch {
    /// The candidates from the top fraction's bin up, or all of them when the axis needs them.
    candidates: Vec<Candidate>,
    /// Whether `candidates` holds every candidate.
    all_candidates: bool,
    values: Vec<f32>,
    bins: Vec<u32>,
    block_max: [Vec<f32>; 2],
    selected: Vec<Candidate>,
    points: Vec<Point3>,
    axis_points: Vec<Point3>,
    label: Vec<u32>,
    queue: Vec<u32>,
    /// The points not yet in a cluster, in point order.
    unlabeled: Vec<u32>,
}

impl ImprintScratch {
    /// Buffers sized for maps of `pixels` pixels per side and at most `max_points` points.
    pub fn with_capacity(pixels: usize, max_points: usize) -> Self {
        let p = if max_points == 0 {
            2 * pixels
        } else {
            max_points
        };
        Self {
            candidates: Vec::with_capacity(2 * pixels),
            all_candidates: false,
            values: Vec::with_capacity(2 * pixels),
            bins: Vec::with_capacity(HISTOGRAM_BINS),
            block_max: [Vec::new(), Vec::new()],
            selected: Vec::with_capacity(2 * pixels),
            points: Vec::with_capacity(p),
            axis_points: Vec::with_capacity(2 * pixels),
            label: Vec::with_capacity(p),
            queue: Vec::with_capacity(p),
            unlabeled: Vec::with_capacity(p),
        }
    }

    /// The imprint points of the last extraction, grasp frame.
    pub fn points(&self) -> &[Point3] {
        &self.points
    }

    /// The points of the last extraction that give the ICP start's main axis (grasp frame):
    /// candidates subsampled to `ImprintConfig::axis_points` (pooled maps) or
    /// `axis_points_full` and gated to the imprint cluster's
    /// reach; empty when `axis_points` is 0 or the extraction did not gather them
    /// ([`ImprintExtractor::extract_with`]).
    pub fn axis_points(&self) -> &[Point3] {
        &self.axis_points
    }

    /// The pixels of the last extraction's points: `(side, u, v, deformation_m)`, in the order
    /// of [`ImprintScratch::points`]; `width` is the map width.
    pub fn pixels(&self, width: usize) -> impl Iterator<Item = (Side, usize, usize, f32)> + '_ {
        self.selected.iter().map(move |c| {
            let side = if c.side() == 0 {
                Side::Left
            } else {
                Side::Right
            };
            let i = c.index();
            (side, i % width, i / width, c.deformation_m)
        })
    }
}

/// Counts of one extraction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImprintStats {
    /// Pixels deformed at least the threshold.
    pub candidates: usize,
    /// Pixels in the top fraction.
    pub top: usize,
    /// Points left after subsampling and cluster filtering.
    pub points: usize,
}

/// Extracts imprints from deformation maps.
#[derive(Debug, Clone)]
pub struct ImprintExtractor {
    config: ImprintConfig,
    rest: [RestSurface; 2],
    upsampler: LazyUpsampler,
    /// Per side the validity of each upsampler block's reference depths.
    block_validity: [Vec<u8>; 2],
}

impl ImprintExtractor {
    /// An extractor for both membranes' rest surfaces (left, right; same size) and pooled
    /// maps of `pooled_width x pooled_height`.
    pub fn new(
        config: ImprintConfig,
        rest: [RestSurface; 2],
        pooled_width: usize,
        pooled_height: usize,
    ) -> Result<Self> {
        if rest[0].width != rest[1].width || rest[0].height != rest[1].height {
            return Err(Error::InvalidParameter {
                field: "rest surfaces".to_owned(),
                reason: "left and right differ in size".to_owned(),
            });
        }
        let thr = config.min_deformation_m as f32;
        if !(thr > 0.0 && thr.is_finite()) {
            return Err(Error::InvalidParameter {
                field: "imprint.min_deformation_m".to_owned(),
                reason: format!("must be positive, got {}", config.min_deformation_m),
            });
        }
        if rest[0].width * rest[0].height >= RIGHT_BIT as usize {
            return Err(Error::InvalidParameter {
                field: "rest surfaces".to_owned(),
                reason: format!("{}x{} pixels is too many", rest[0].width, rest[0].height),
            });
        }
        let upsampler =
            LazyUpsampler::new(pooled_width, pooled_height, rest[0].width, rest[0].height);
        let block_validity = [
            upsampler.block_validity(&rest[0]),
            upsampler.block_validity(&rest[1]),
        ];
        Ok(Self {
            config,
            rest,
            upsampler,
            block_validity,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &ImprintConfig {
        &self.config
    }

    /// The rest surfaces.
    pub fn rest(&self) -> &[RestSurface; 2] {
        &self.rest
    }

    /// The upsampler used for pooled maps.
    pub fn upsampler(&self) -> &LazyUpsampler {
        &self.upsampler
    }

    /// A scratch buffer sized for this extractor.
    pub fn scratch(&self) -> ImprintScratch {
        let cap = if self.config.max_points == 0 || self.config.max_points_full == 0 {
            0
        } else {
            self.config.max_points.max(self.config.max_points_full)
        };
        let mut s = ImprintScratch::with_capacity(self.rest[0].width * self.rest[0].height, cap);
        s.block_max = [
            Vec::with_capacity(self.upsampler.blocks()),
            Vec::with_capacity(self.upsampler.blocks()),
        ];
        s
    }

    fn check(
        &self,
        map: &DeformationMap,
        expected: (usize, usize),
        what: &'static str,
    ) -> Result<()> {
        if (map.width, map.height) != expected || map.data_m.len() != expected.0 * expected.1 {
            return Err(Error::ShapeMismatch {
                what,
                expected_width: expected.0,
                expected_height: expected.1,
                got_width: map.width,
                got_height: map.height,
            });
        }
        Ok(())
    }

    /// Extracts the imprint of `maps` into `scratch.points()` (grasp frame), with the cameras at
    /// `x_grasp_camera` (left, right), and the ICP start's axis points into
    /// `scratch.axis_points()`.
    pub fn extract(
        &self,
        maps: Deformation<'_>,
        x_grasp_camera: &[Pose3; 2],
        scratch: &mut ImprintScratch,
    ) -> Result<ImprintStats> {
        self.extract_with(maps, x_grasp_camera, scratch, true)
    }

    /// [`ImprintExtractor::extract`], gathering the axis points only when `axis_points` is
    /// true (a warm-started ICP does not use them; without them the extraction keeps only the
    /// candidates near the top fraction, not all of them). The imprint is the same either way.
    pub fn extract_with(
        &self,
        maps: Deformation<'_>,
        x_grasp_camera: &[Pose3; 2],
        scratch: &mut ImprintScratch,
        axis_points: bool,
    ) -> Result<ImprintStats> {
        let cfg = &self.config;
        let thr = cfg.min_deformation_m as f32;
        let (axis_cap, cap) = match maps {
            Deformation::Full(_) => (cfg.axis_points_full, cfg.max_points_full),
            Deformation::Pooled(_) => (cfg.axis_points, cfg.max_points),
        };
        let gather = axis_points && axis_cap > 0;
        let full = (self.rest[0].width, self.rest[0].height);
        let m = match maps {
            Deformation::Full(m) => {
                for map in m {
                    self.check(map, full, "full deformation map")?;
                }
                m
            }
            Deformation::Pooled(m) => {
                for map in m {
                    self.check(map, self.upsampler.src_size(), "pooled deformation map")?;
                }
                m
            }
        };
        let ImprintScratch {
            candidates,
            all_candidates,
            values,
            bins,
            block_max,
            selected,
            ..
        } = scratch;

        // Pass 1: count the candidates into the histogram.
        let mut hist = Histogram::new(thr, bins);
        let mut max = f32::NAN;
        for (s, map) in m.iter().enumerate() {
            let rest = &self.rest[s].rest_depth_m;
            match maps {
                Deformation::Full(_) => {
                    for (&d, &r) in map.data_m.iter().zip(rest) {
                        if d.is_finite() {
                            max = max.max(d);
                            if d >= thr && r.is_finite() {
                                hist.add(d);
                            }
                        }
                    }
                }
                Deformation::Pooled(_) => {
                    if let Some(mm) = self.upsampler.block_max(&map.data_m, &mut block_max[s]) {
                        max = max.max(mm);
                    }
                    let valid = Some((&self.block_validity[s][..], &rest[..]));
                    self.upsampler
                        .walk(&map.data_m, &block_max[s], thr, valid, |_, d| hist.add(d));
                }
            }
        }
        let n = hist.count();
        if n == 0 {
            return Err(Error::NoImprint {
                max_deformation_m: (!max.is_nan()).then_some(f64::from(max)),
                min_deformation_m: cfg.min_deformation_m,
            });
        }

        // The top fraction's bin; pass 2 keeps the candidates from there up (all of them when
        // the axis needs them, or when the top fraction is all of them).
        let k = ((cfg.top_fraction * n as f64).ceil() as usize).clamp(1, n);
        let (bin, above) = hist.locate(k, max);
        let keep_all = gather || k == n;
        let (from, from_bin) = if keep_all {
            (thr, 0)
        } else {
            (hist.lower_edge(bin), bin)
        };
        candidates.clear();
        *all_candidates = keep_all;
        for (s, map) in m.iter().enumerate() {
            let rest = &self.rest[s].rest_depth_m;
            let side = if s == 0 { 0 } else { RIGHT_BIT };
            match maps {
                Deformation::Full(_) => {
                    for (i, (&d, &r)) in map.data_m.iter().zip(rest).enumerate() {
                        if d.is_finite() && d >= from && r.is_finite() && hist.bin(d) >= from_bin {
                            candidates.push(Candidate {
                                pixel: side | i as u32,
                                deformation_m: d,
                            });
                        }
                    }
                }
                Deformation::Pooled(_) => {
                    let valid = Some((&self.block_validity[s][..], &rest[..]));
                    self.upsampler
                        .walk(&map.data_m, &block_max[s], from, valid, |i, d| {
                            if hist.bin(d) >= from_bin {
                                candidates.push(Candidate {
                                    pixel: side | i as u32,
                                    deformation_m: d,
                                });
                            }
                        });
                }
            }
        }

        // Top fraction, ties in pixel order: the threshold is a selection within its bin.
        selected.clear();
        if k == n {
            selected.extend_from_slice(candidates);
        } else {
            values.clear();
            values.extend(
                candidates
                    .iter()
                    .map(|c| c.deformation_m)
                    .filter(|&d| hist.bin(d) == bin),
            );
            let tau = jth_largest(values, k - above);
            let above_tau = above + values.iter().filter(|&&d| d > tau).count();
            let mut ties = k - above_tau;
            for c in candidates.iter() {
                if c.deformation_m > tau {
                    selected.push(*c);
                } else if c.deformation_m == tau && ties > 0 {
                    ties -= 1;
                    selected.push(*c);
                }
            }
        }
        let top = selected.len();

        // Even subsampling in pixel order.
        if cap != 0 && top > cap {
            for j in 0..cap {
                selected[j] = selected[j * top / cap];
            }
            selected.truncate(cap);
        }

        // Deproject into the grasp frame.
        scratch.points.clear();
        for c in &scratch.selected {
            let s = c.side();
            let p_cam = self.rest[s].deproject(c.index(), c.deformation_m);
            scratch.points.push(x_grasp_camera[s] * p_cam);
        }

        self.keep_largest_cluster(scratch);
        let points = scratch.points.len();
        if points < cfg.min_points {
            scratch.axis_points.clear();
            return Err(Error::TooFewPoints {
                got: points,
                needed: cfg.min_points,
            });
        }
        scratch.axis_points.clear();
        if gather {
            self.gather_axis_points(axis_cap, x_grasp_camera, scratch);
        }
        Ok(ImprintStats {
            candidates: n,
            top,
            points,
        })
    }

    /// Deprojects up to `cap` candidates, spread over them by a golden-ratio sequence, and keeps those within
    /// the imprint cluster's reach (its farthest point from its mean, plus the cluster radius,
    /// in the grasp y-z plane), so that noise far from the tool does not turn the axis.
    /// `scratch.candidates` must hold every candidate.
    fn gather_axis_points(
        &self,
        cap: usize,
        x_grasp_camera: &[Pose3; 2],
        scratch: &mut ImprintScratch,
    ) {
        scratch.axis_points.clear();
        let n = scratch.candidates.len();
        if cap == 0 || n == 0 || !scratch.all_candidates {
            return;
        }
        let inv = 1.0 / scratch.points.len() as f64;
        let (my, mz) = scratch
            .points
            .iter()
            .fold((0.0, 0.0), |(y, z), p| (y + p.y * inv, z + p.z * inv));
        let reach = scratch
            .points
            .iter()
            .map(|p| (p.y - my).hypot(p.z - mz))
            .fold(0.0, f64::max)
            + self.config.cluster_radius_m;
        let reach2 = reach * reach;
        // A golden-ratio (Weyl) sequence over the candidates: a regular stride through
        // row-major pixels would sample in stripes, and stripes turn the axis.
        const GOLDEN: f64 = 0.618_033_988_749_894_9;
        let m = cap.min(n);
        for j in 0..m {
            let at = if m == n {
                j
            } else {
                ((j as f64 * GOLDEN).fract() * n as f64) as usize
            };
            let c = scratch.candidates[at.min(n - 1)];
            let s = c.side();
            let p = x_grasp_camera[s] * self.rest[s].deproject(c.index(), c.deformation_m);
            let (dy, dz) = (p.y - my, p.z - mz);
            if dy * dy + dz * dz <= reach2 {
                scratch.axis_points.push(p);
            }
        }
    }

    /// Single-linkage clustering in the grasp y-z plane; keeps the largest cluster (the first
    /// in point order on a tie). The clusters are grown breadth-first from their first point;
    /// each point's neighbours are looked for among the points not yet placed only (kept in
    /// point order, so the clusters and their order are those of testing every later point),
    /// so a compact imprint of n points costs about n times the first point's reach, not n^2.
    fn keep_largest_cluster(&self, scratch: &mut ImprintScratch) {
        let n = scratch.points.len();
        if n < 2 {
            return;
        }
        let r2 = self.config.cluster_radius_m * self.config.cluster_radius_m;
        let ImprintScratch {
            points,
            selected,
            label,
            queue,
            unlabeled,
            ..
        } = scratch;
        label.clear();
        label.resize(n, u32::MAX);
        unlabeled.clear();
        unlabeled.extend(1..n as u32);
        let (mut best, mut best_size) = (0u32, 0usize);
        let mut cluster = 0u32;
        let mut first = 0usize;
        loop {
            label[first] = cluster;
            queue.clear();
            queue.push(first as u32);
            let mut head = 0;
            while head < queue.len() && !unlabeled.is_empty() {
                let pi = points[queue[head] as usize];
                head += 1;
                let mut kept = 0;
                for k in 0..unlabeled.len() {
                    let j = unlabeled[k] as usize;
                    let (dy, dz) = (pi.y - points[j].y, pi.z - points[j].z);
                    if dy * dy + dz * dz <= r2 {
                        label[j] = cluster;
                        queue.push(j as u32);
                    } else {
                        unlabeled[kept] = unlabeled[k];
                        kept += 1;
                    }
                }
                unlabeled.truncate(kept);
            }
            if queue.len() > best_size {
                (best, best_size) = (cluster, queue.len());
            }
            if best_size == n {
                return;
            }
            if unlabeled.is_empty() {
                break;
            }
            cluster += 1;
            first = unlabeled.remove(0) as usize;
        }
        let mut w = 0;
        for i in 0..n {
            if label[i] == best {
                points[w] = points[i];
                selected[w] = selected[i];
                w += 1;
            }
        }
        points.truncate(w);
        selected.truncate(w);
    }
}

/// The grasp-frame poses of both cameras for a grasp width, left then right.
pub fn camera_poses(gripper: &GripperModel, grasp_width_m: f64) -> [Pose3; 2] {
    [
        gripper.x_grasp_camera(Side::Left, grasp_width_m),
        gripper.x_grasp_camera(Side::Right, grasp_width_m),
    ]
}

/// The cameras' grasp-frame poses as a function of the grasp width: those of [`camera_poses`]
/// to the bit, without building the rotations again (the quaternion from a rotation matrix is
/// most of that function's cost, and the 200 predicted states of a step each have their own
/// width).
#[derive(Debug, Clone)]
pub struct CameraRig {
    gripper: GripperModel,
    /// Per side, left then right: the footprint's rotation applied to the camera's offset
    /// behind the plate, and the camera's rotation.
    shift: [Vector3; 2],
    rotation: [UnitQuat; 2],
}

impl CameraRig {
    /// The rig of `gripper`'s two cameras.
    pub fn new(gripper: &GripperModel) -> Self {
        let behind = Pose3::translation(0.0, 0.0, -gripper.bubble.camera_depth_m);
        let side = |s: Side| {
            // The footprint's rotation does not depend on the width.
            let footprint = gripper.x_grasp_footprint(s, 0.0).rotation;
            (
                footprint.transform_vector(&behind.translation.vector),
                footprint * behind.rotation,
            )
        };
        let (l, r) = (side(Side::Left), side(Side::Right));
        Self {
            gripper: gripper.clone(),
            shift: [l.0, r.0],
            rotation: [l.1, r.1],
        }
    }

    /// The camera poses at `grasp_width_m`, left then right.
    pub fn poses(&self, grasp_width_m: f64) -> [Pose3; 2] {
        // `GripperModel::x_grasp_footprint`'s offset, then its product with the camera's
        // translation behind the plate (`Isometry * Isometry`).
        let offset = self.gripper.footprint_offset_m(grasp_width_m);
        let x = [-offset, offset];
        std::array::from_fn(|s| {
            Pose3::from_parts(
                (Vector3::new(x[s], 0.0, 0.0) + self.shift[s]).into(),
                self.rotation[s],
            )
        })
    }
}

/// The principal axis of points in the grasp y-z plane (unit, `x = 0`), and their mean.
///
/// The axis is sign-free; it is returned with a non-negative dot product with `prior`.
pub fn principal_axis_yz(points: &[Point3], prior: &Vector3) -> (Point3, Vector3) {
    let n = points.len().max(1) as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let (mut syy, mut syz, mut szz) = (0.0, 0.0, 0.0);
    for p in points {
        let (y, z) = (p.y - mean.y, p.z - mean.z);
        syy += y * y;
        syz += y * z;
        szz += z * z;
    }
    // Orientation of the major axis of the 2x2 covariance.
    let phi = 0.5 * (2.0 * syz).atan2(syy - szz);
    let mut axis = Vector3::new(0.0, phi.cos(), phi.sin());
    if axis.dot(prior) < 0.0 {
        axis = -axis;
    }
    (Point3::from(mean), axis)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histogram_selection_is_select_nth() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut bins, mut in_bin) = (Vec::new(), Vec::new());
        let thr = 0.003f32;
        for n in [1usize, 2, 3, 10, 1000, 20000] {
            for spread in [0.03f32, 0.3, 3.0] {
                for ties in [false, true] {
                    let values: Vec<f32> = (0..n)
                        .map(|_| {
                            if ties {
                                thr + 0.001 * rng.random_range(0..4) as f32
                            } else {
                                rng.random_range(thr..thr + spread)
                            }
                        })
                        .collect();
                    let max = values.iter().copied().fold(f32::NAN, f32::max);
                    let mut hist = Histogram::new(thr, &mut bins);
                    for &v in &values {
                        hist.add(v);
                    }
                    for k in [1, n.div_ceil(10), n.div_ceil(2), n] {
                        let mut v = values.clone();
                        let (_, want, _) = v.select_nth_unstable_by(n - k, |a, b| a.total_cmp(b));
                        let (bin, above) = hist.locate(k, max);
                        assert_eq!(values.iter().filter(|&&d| hist.bin(d) > bin).count(), above);
                        assert!(
                            values
                                .iter()
                                .all(|&d| (d >= hist.lower_edge(bin)) == (hist.bin(d) >= bin))
                        );
                        in_bin.clear();
                        in_bin.extend(values.iter().copied().filter(|&d| hist.bin(d) == bin));
                        let got = jth_largest(&mut in_bin, k - above);
                        assert_eq!(got.to_bits(), want.to_bits(), "n {n} k {k} ties {ties}");
                    }
                }
            }
        }
    }

    /// Single linkage by its definition: every pair tested, clusters numbered in the order of
    /// their first point; the largest kept (the first on a tie).
    fn largest_cluster_by_every_pair(points: &[Point3], r: f64) -> Vec<usize> {
        let n = points.len();
        let mut label = vec![usize::MAX; n];
        let mut sizes = Vec::new();
        for first in 0..n {
            if label[first] != usize::MAX {
                continue;
            }
            let c = sizes.len();
            label[first] = c;
            let mut stack = vec![first];
            let mut size = 1;
            while let Some(i) = stack.pop() {
                for j in 0..n {
                    let (dy, dz) = (points[i].y - points[j].y, points[i].z - points[j].z);
                    if label[j] == usize::MAX && dy * dy + dz * dz <= r * r {
                        label[j] = c;
                        size += 1;
                        stack.push(j);
                    }
                }
            }
            sizes.push(size);
        }
        let best = (0..sizes.len()).fold(0, |b, c| if sizes[c] > sizes[b] { c } else { b });
        (0..n).filter(|&i| label[i] == best).collect()
    }

    #[test]
    fn the_largest_cluster_is_single_linkage_by_its_definition() {
        use rand::{Rng, SeedableRng};
        let gripper = GripperModel::load_default().unwrap();
        let rest = Side::BOTH.map(|s| {
            RestSurface::nominal(&gripper, &CameraInfo::pico_flexx(s.camera_frame_id())).unwrap()
        });
        let config = ImprintConfig::default();
        let r = config.cluster_radius_m;
        let extractor = ImprintExtractor::new(config, rest, 25, 20).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut scratch = extractor.scratch();
        let mut split = 0;
        for round in 0..60 {
            // Blobs of points a few radii apart, some touching through a thin chain.
            let blobs = 1 + round % 4;
            let mut points = Vec::new();
            for b in 0..blobs {
                let (cy, cz) = (0.035 * b as f64, rng.random_range(-0.02..0.02));
                let spread = rng.random_range(0.002..0.03);
                for _ in 0..rng.random_range(1..120) {
                    points.push(Point3::new(
                        rng.random_range(-0.01..0.01),
                        cy + rng.random_range(-spread..spread),
                        cz + rng.random_range(-spread..spread),
                    ));
                }
            }
            let want = largest_cluster_by_every_pair(&points, r);
            split += usize::from(want.len() < points.len());
            scratch.points.clear();
            scratch.points.extend(&points);
            scratch.selected.clear();
            scratch
                .selected
                .extend((0..points.len()).map(|i| Candidate {
                    pixel: i as u32,
                    deformation_m: 0.004,
                }));
            extractor.keep_largest_cluster(&mut scratch);
            let got: Vec<usize> = scratch.selected.iter().map(|c| c.pixel as usize).collect();
            assert_eq!(got, want, "round {round}: {} points", points.len());
            assert_eq!(scratch.points.len(), want.len());
        }
        assert!(
            split >= 15,
            "only {split} of 60 clouds had more than one cluster"
        );
    }

    #[test]
    fn lazy_upsampling_matches_the_processing_chain() {
        use membrane_core::processing::upsample_bilinear;
        let up = LazyUpsampler::new(25, 20, 175, 140);
        assert_eq!(up.dst_size(), (175, 140));
        let mut state = 12345u32;
        let mut next = move || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        for round in 0..20 {
            let data: Vec<f32> = (0..500)
                .map(|_| {
                    let r = next();
                    if round % 2 == 1 && r < 0.1 {
                        f32::NAN
                    } else {
                        0.008 * next()
                    }
                })
                .collect();
            let src = DeformationMap::new(25, 20, data).unwrap();
            let full = upsample_bilinear(&src, 175, 140);
            let thr = 0.003f32;
            let mut got = Vec::new();
            up.for_each_at_least(&src.data_m, thr, |i, v| got.push((i, v)));
            let want: Vec<(usize, f32)> = full
                .data_m
                .iter()
                .enumerate()
                .filter(|(_, v)| **v >= thr)
                .map(|(i, v)| (i, *v))
                .collect();
            assert_eq!(got, want, "round {round}");
        }
    }

    #[test]
    fn the_camera_rig_gives_the_grippers_poses_to_the_bit() {
        let g = GripperModel::load_default().unwrap();
        let rig = CameraRig::new(&g);
        let bits = |p: &Pose3| {
            let t = p.translation.vector;
            let q = p.rotation.coords;
            [t.x, t.y, t.z, q.x, q.y, q.z, q.w].map(f64::to_bits)
        };
        for i in 0..=200 {
            let w = -0.01 + 0.0003 * i as f64;
            let (got, want) = (rig.poses(w), camera_poses(&g, w));
            for s in 0..2 {
                assert_eq!(bits(&got[s]), bits(&want[s]), "width {w} side {s}");
            }
        }
    }

    #[test]
    fn principal_axis_of_a_line() {
        let pts: Vec<Point3> = (0..10)
            .map(|i| Point3::new(0.0, -0.5 * i as f64, i as f64))
            .collect();
        let (_, a) = principal_axis_yz(&pts, &Vector3::z());
        let want = Vector3::new(0.0, -0.5, 1.0).normalize();
        assert!((a - want).norm() < 1e-9);
    }
}
