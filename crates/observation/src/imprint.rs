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

use crate::config::ImprintConfig;
use crate::error::{Error, Result};
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_core::processing::{Reference, bilinear_nan_aware, bilinear_source};
use membrane_core::{CameraInfo, DeformationMap, DepthFrame};
use membrane_scene::GripperModel;

/// The undeformed membrane seen by one camera: per pixel, its ray and rest depth.
#[derive(Debug, Clone)]
pub struct RestSurface {
    width: usize,
    height: usize,
    /// Per pixel the ray with unit z (so `ray * depth` is the point), camera frame.
    rays: Vec<[f64; 3]>,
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
        let mut rays = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let r = camera.ray(u as f64, v as f64);
                rays.push([r.x, r.y, r.z]);
            }
        }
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
        let r = self.rays[i];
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

/// The value of the NaN-aware bilinear blend at weights `(wx, wy)` of corners
/// `a = (x0, y0)`, `b = (x1, y0)`, `c = (x0, y1)`, `d = (x1, y1)`, in the processing chain's
/// order of operations; with a `NaN` corner the finite corners' weights are renormalised.
#[inline]
fn blend(a: f32, b: f32, c: f32, d: f32, wx: f32, wy: f32) -> f32 {
    let top = a + wy * (c - a);
    let bottom = b + wy * (d - b);
    let v = top + wx * (bottom - top);
    if v.is_nan() {
        bilinear_nan_aware(a, b, c, d, wx, wy)
    } else {
        v
    }
}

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
    /// Source widths above 256 samples are not supported by the block mask (pixels beyond it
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
        mut f: impl FnMut(usize, f32),
    ) -> Option<f32> {
        let sw = self.src_width;
        let dw = self.cols.weight.len();
        let mut max: Option<f32> = None;
        for &(v_start, v_end, j0, j1) in &self.rows.runs {
            // Which column runs of this row run can hold a value >= threshold.
            let mut live = [0u64; 4];
            let mut any = false;
            for (k, &(_, _, i0, i1)) in self.cols.runs.iter().enumerate() {
                let corners = [
                    src[j0 * sw + i0],
                    src[j0 * sw + i1],
                    src[j1 * sw + i0],
                    src[j1 * sw + i1],
                ];
                let m = corners
                    .into_iter()
                    .filter(|v| v.is_finite())
                    .reduce(f32::max);
                let Some(m) = m else { continue };
                max = Some(max.map_or(m, |x: f32| x.max(m)));
                if m >= threshold && k < 256 {
                    live[k / 64] |= 1 << (k % 64);
                    any = true;
                }
            }
            if !any {
                continue;
            }
            for v in v_start..v_end {
                let wv = self.rows.weight[v];
                for (k, &(u_start, u_end, i0, i1)) in self.cols.runs.iter().enumerate() {
                    if k >= 256 || live[k / 64] & (1 << (k % 64)) == 0 {
                        continue;
                    }
                    let a = src[j0 * sw + i0];
                    let b = src[j0 * sw + i1];
                    let c = src[j1 * sw + i0];
                    let d = src[j1 * sw + i1];
                    for u in u_start..u_end {
                        let val = blend(a, b, c, d, self.cols.weight[u], wv);
                        if val >= threshold {
                            f(v * dw + u, val);
                        }
                    }
                }
            }
        }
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

#[derive(Debug, Clone, Copy)]
struct Candidate {
    side: u8,
    index: u32,
    deformation_m: f32,
}

/// Reusable buffers of the imprint extraction.
#[derive(Debug, Clone, Default)]
pub struct ImprintScratch {
    candidates: Vec<Candidate>,
    values: Vec<f32>,
    bins: Vec<u32>,
    selected: Vec<Candidate>,
    points: Vec<Point3>,
    axis_points: Vec<Point3>,
    parent: Vec<u32>,
    size: Vec<u32>,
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
            values: Vec::with_capacity(2 * pixels),
            bins: Vec::with_capacity(HISTOGRAM_BINS),
            selected: Vec::with_capacity(2 * pixels),
            points: Vec::with_capacity(p),
            axis_points: Vec::with_capacity(2 * pixels),
            parent: Vec::with_capacity(p),
            size: Vec::with_capacity(p),
        }
    }

    /// The imprint points of the last extraction, grasp frame.
    pub fn points(&self) -> &[Point3] {
        &self.points
    }

    /// The points of the last extraction that give the ICP start's main axis (grasp frame):
    /// candidates subsampled to `ImprintConfig::axis_points` (pooled maps) or
    /// `axis_points_full` and gated to the imprint cluster's
    /// reach; empty when `axis_points` is 0.
    pub fn axis_points(&self) -> &[Point3] {
        &self.axis_points
    }

    /// The pixels of the last extraction's points: `(side, u, v, deformation_m)`, in the order
    /// of [`ImprintScratch::points`]; `width` is the map width.
    pub fn pixels(&self, width: usize) -> impl Iterator<Item = (Side, usize, usize, f32)> + '_ {
        self.selected.iter().map(move |c| {
            let side = if c.side == 0 { Side::Left } else { Side::Right };
            let i = c.index as usize;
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
}

/// Bins of [`kth_largest`]'s histogram.
const HISTOGRAM_BINS: usize = 2048;

/// The `k`-th largest deformation of `candidates` (`1 <= k <= len`; finite, non-negative
/// values): the value `select_nth_unstable` would put at `len - k`, found by a histogram of
/// the values' bit patterns (ordered like the values for non-negative floats) and a selection
/// within the one bin that holds it, so the candidates are read twice and never sorted.
fn kth_largest(
    candidates: &[Candidate],
    k: usize,
    bins: &mut Vec<u32>,
    values: &mut Vec<f32>,
) -> f32 {
    let key = |c: &Candidate| c.deformation_m.to_bits();
    let (mut lo, mut hi) = (u32::MAX, 0u32);
    for c in candidates {
        lo = lo.min(key(c));
        hi = hi.max(key(c));
    }
    let span = hi - lo;
    let mut shift = 0;
    while (span >> shift) as usize >= HISTOGRAM_BINS {
        shift += 1;
    }
    bins.clear();
    bins.resize(HISTOGRAM_BINS, 0);
    for c in candidates {
        bins[((key(c) - lo) >> shift) as usize] += 1;
    }
    // The bin holding the k-th largest, and how many lie above it.
    let mut above = 0usize;
    let mut bin = HISTOGRAM_BINS - 1;
    loop {
        let here = bins[bin] as usize;
        if above + here >= k || bin == 0 {
            break;
        }
        above += here;
        bin -= 1;
    }
    values.clear();
    values.extend(
        candidates
            .iter()
            .filter(|c| ((key(c) - lo) >> shift) as usize == bin)
            .map(|c| c.deformation_m),
    );
    let m = values.len();
    let (_, tau, _) = values.select_nth_unstable_by(m - (k - above), |a, b| a.total_cmp(b));
    *tau
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[i as usize];
        parent[i as usize] = parent[p as usize];
        i = p;
    }
    i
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
        let upsampler =
            LazyUpsampler::new(pooled_width, pooled_height, rest[0].width, rest[0].height);
        Ok(Self {
            config,
            rest,
            upsampler,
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
        ImprintScratch::with_capacity(self.rest[0].width * self.rest[0].height, cap)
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
    /// `x_grasp_camera` (left, right).
    pub fn extract(
        &self,
        maps: Deformation<'_>,
        x_grasp_camera: &[Pose3; 2],
        scratch: &mut ImprintScratch,
    ) -> Result<ImprintStats> {
        let cfg = &self.config;
        let thr = cfg.min_deformation_m as f32;
        scratch.candidates.clear();
        let mut max: Option<f32> = None;
        let full = (self.rest[0].width, self.rest[0].height);
        match maps {
            Deformation::Full(m) => {
                for (s, map) in m.iter().enumerate() {
                    self.check(map, full, "full deformation map")?;
                    let rest = &self.rest[s].rest_depth_m;
                    for (i, &d) in map.data_m.iter().enumerate() {
                        if !d.is_finite() {
                            continue;
                        }
                        max = Some(max.map_or(d, |x: f32| x.max(d)));
                        if d >= thr && rest[i].is_finite() {
                            scratch.candidates.push(Candidate {
                                side: s as u8,
                                index: i as u32,
                                deformation_m: d,
                            });
                        }
                    }
                }
            }
            Deformation::Pooled(m) => {
                for (s, map) in m.iter().enumerate() {
                    self.check(map, self.upsampler.src_size(), "pooled deformation map")?;
                    let rest = &self.rest[s].rest_depth_m;
                    let cands = &mut scratch.candidates;
                    let mm = self.upsampler.for_each_at_least(&map.data_m, thr, |i, d| {
                        if rest[i].is_finite() {
                            cands.push(Candidate {
                                side: s as u8,
                                index: i as u32,
                                deformation_m: d,
                            });
                        }
                    });
                    if let Some(mm) = mm {
                        max = Some(max.map_or(mm, |x: f32| x.max(mm)));
                    }
                }
            }
        }
        let n = scratch.candidates.len();
        if n == 0 {
            return Err(Error::NoImprint {
                max_deformation_m: max.map(f64::from),
                min_deformation_m: cfg.min_deformation_m,
            });
        }

        // Top fraction, ties in pixel order.
        let k = ((cfg.top_fraction * n as f64).ceil() as usize).clamp(1, n);
        scratch.selected.clear();
        if k == n {
            scratch.selected.extend_from_slice(&scratch.candidates);
        } else {
            let tau = kth_largest(
                &scratch.candidates,
                k,
                &mut scratch.bins,
                &mut scratch.values,
            );
            let above = scratch
                .candidates
                .iter()
                .filter(|c| c.deformation_m > tau)
                .count();
            let mut ties = k - above;
            for c in &scratch.candidates {
                if c.deformation_m > tau {
                    scratch.selected.push(*c);
                } else if c.deformation_m == tau && ties > 0 {
                    ties -= 1;
                    scratch.selected.push(*c);
                }
            }
        }
        let top = scratch.selected.len();

        // Even subsampling in pixel order.
        let cap = match maps {
            Deformation::Full(_) => cfg.max_points_full,
            Deformation::Pooled(_) => cfg.max_points,
        };
        if cap != 0 && top > cap {
            let m = cap;
            for j in 0..m {
                let src = j * top / m;
                scratch.selected[j] = scratch.selected[src];
            }
            scratch.selected.truncate(m);
        }

        // Deproject into the grasp frame.
        scratch.points.clear();
        for c in &scratch.selected {
            let s = c.side as usize;
            let p_cam = self.rest[s].deproject(c.index as usize, c.deformation_m);
            scratch.points.push(x_grasp_camera[s] * p_cam);
        }

        self.keep_largest_cluster(scratch);
        let points = scratch.points.len();
        if points < cfg.min_points {
            return Err(Error::TooFewPoints {
                got: points,
                needed: cfg.min_points,
            });
        }
        let axis_cap = match maps {
            Deformation::Full(_) => cfg.axis_points_full,
            Deformation::Pooled(_) => cfg.axis_points,
        };
        self.gather_axis_points(axis_cap, x_grasp_camera, scratch);
        Ok(ImprintStats {
            candidates: n,
            top,
            points,
        })
    }

    /// Deprojects up to `cap` candidates, spread over them by a golden-ratio sequence, and keeps those within
    /// the imprint cluster's reach (its farthest point from its mean, plus the cluster radius,
    /// in the grasp y-z plane), so that noise far from the tool does not turn the axis.
    fn gather_axis_points(
        &self,
        cap: usize,
        x_grasp_camera: &[Pose3; 2],
        scratch: &mut ImprintScratch,
    ) {
        scratch.axis_points.clear();
        let n = scratch.candidates.len();
        if cap == 0 || n == 0 {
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
            let s = c.side as usize;
            let p = x_grasp_camera[s] * self.rest[s].deproject(c.index as usize, c.deformation_m);
            let (dy, dz) = (p.y - my, p.z - mz);
            if dy * dy + dz * dz <= reach2 {
                scratch.axis_points.push(p);
            }
        }
    }

    /// Single-linkage clustering in the grasp y-z plane; keeps the largest cluster (the first
    /// in point order on a tie).
    fn keep_largest_cluster(&self, scratch: &mut ImprintScratch) {
        let n = scratch.points.len();
        if n < 2 {
            return;
        }
        let r2 = self.config.cluster_radius_m * self.config.cluster_radius_m;
        scratch.parent.clear();
        scratch.parent.extend(0..n as u32);
        for i in 0..n {
            let pi = scratch.points[i];
            for j in (i + 1)..n {
                let pj = scratch.points[j];
                let (dy, dz) = (pi.y - pj.y, pi.z - pj.z);
                if dy * dy + dz * dz <= r2 {
                    let (a, b) = (
                        find(&mut scratch.parent, i as u32),
                        find(&mut scratch.parent, j as u32),
                    );
                    if a != b {
                        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                        scratch.parent[hi as usize] = lo;
                    }
                }
            }
        }
        scratch.size.clear();
        scratch.size.resize(n, 0);
        for i in 0..n {
            let r = find(&mut scratch.parent, i as u32);
            scratch.size[r as usize] += 1;
        }
        let mut best = 0usize;
        for i in 0..n {
            if scratch.size[i] > scratch.size[best] {
                best = i;
            }
        }
        if scratch.size[best] as usize == n {
            return;
        }
        let mut w = 0;
        for i in 0..n {
            if find(&mut scratch.parent, i as u32) as usize == best {
                scratch.points[w] = scratch.points[i];
                scratch.selected[w] = scratch.selected[i];
                w += 1;
            }
        }
        scratch.points.truncate(w);
        scratch.selected.truncate(w);
    }
}

/// The grasp-frame poses of both cameras for a grasp width, left then right.
pub fn camera_poses(gripper: &GripperModel, grasp_width_m: f64) -> [Pose3; 2] {
    [
        gripper.x_grasp_camera(Side::Left, grasp_width_m),
        gripper.x_grasp_camera(Side::Right, grasp_width_m),
    ]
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
        let (mut bins, mut values) = (Vec::new(), Vec::new());
        for n in [1usize, 2, 3, 10, 1000, 20000] {
            for ties in [false, true] {
                let cands: Vec<Candidate> = (0..n)
                    .map(|i| {
                        let d: f32 = if ties {
                            0.003 + 0.001 * rng.random_range(0..4) as f32
                        } else {
                            rng.random_range(0.003..0.03)
                        };
                        Candidate {
                            side: 0,
                            index: i as u32,
                            deformation_m: d,
                        }
                    })
                    .collect();
                for k in [1, n.div_ceil(10), n.div_ceil(2), n] {
                    let mut v: Vec<f32> = cands.iter().map(|c| c.deformation_m).collect();
                    let (_, want, _) = v.select_nth_unstable_by(n - k, |a, b| a.total_cmp(b));
                    let got = kth_largest(&cands, k, &mut bins, &mut values);
                    assert_eq!(got.to_bits(), want.to_bits(), "n {n} k {k} ties {ties}");
                }
            }
        }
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
    fn principal_axis_of_a_line() {
        let pts: Vec<Point3> = (0..10)
            .map(|i| Point3::new(0.0, -0.5 * i as f64, i as f64))
            .collect();
        let (_, a) = principal_axis_yz(&pts, &Vector3::z());
        let want = Vector3::new(0.0, -0.5, 1.0).normalize();
        assert!((a - want).norm() < 1e-9);
    }
}
