//! Point-to-point ICP against any [`ClosestPoint`] surface, planar or SE(3).
//!
//! [`register`] finds `x_target_source` such that the source points, moved into the target's
//! frame, lie on the target surface. For the observation model the source is the imprint (grasp
//! frame) and the target the tool surface (tool frame), so the result is `x_tool_grasp` and the
//! tool pose is its inverse: the tool model is registered to the imprint.
//!
//! Each iteration pairs every moved point with its closest surface point and solves the
//! least-squares rigid update in closed form (Kabsch/Umeyama; in the plane a single `atan2`),
//! accumulating sums in one pass so an iteration allocates nothing.

use crate::config::{IcpConfig, IcpVariant};
use crate::error::{Error, Result};
use crate::surface::ClosestPoint;
use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3};

/// The outcome of a registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// The transform taking source points into the target frame.
    pub x_target_source: Pose3,
    /// Root mean square distance from the moved source points to the surface, all points, metres.
    pub rmse_m: f64,
    /// The same over the inliers (pairs closer than `max_correspondence_m`), metres.
    pub inlier_rmse_m: f64,
    /// Number of inliers at the final pose.
    pub inliers: usize,
    /// Iterations run.
    pub iterations: usize,
}

#[derive(Default)]
struct Sums {
    n: usize,
    q: Vector3,
    c: Vector3,
    /// `sum q c^T`.
    qc: Matrix3,
}

/// `hints`: one nearest-neighbour hint per source point (empty when the target takes none).
fn accumulate<S: ClosestPoint + ?Sized>(
    source: &[Point3],
    target: &S,
    x: &Pose3,
    max_d2: f64,
    hints: &mut [u32],
) -> (Sums, f64, f64, usize) {
    let mut s = Sums::default();
    let mut all = 0.0;
    let mut inl = 0.0;
    let r = x.rotation.to_rotation_matrix().into_inner();
    let t = x.translation.vector;
    for (i, p) in source.iter().enumerate() {
        let q = Point3::from(r * p.coords + t);
        let c = match hints.get_mut(i) {
            Some(h) => target.closest_point_hinted(&q, h),
            None => target.closest_point(&q),
        };
        let d2 = (c - q).norm_squared();
        all += d2;
        if d2 <= max_d2 {
            inl += d2;
            s.n += 1;
            s.q += q.coords;
            s.c += c.coords;
            s.qc += q.coords * c.coords.transpose();
        }
    }
    let n = s.n;
    (s, all, inl, n)
}

fn solve(s: &Sums, variant: IcpVariant) -> Option<Pose3> {
    if s.n < 3 {
        return None;
    }
    let n = s.n as f64;
    let qm = s.q / n;
    let cm = s.c / n;
    let h = s.qc - n * qm * cm.transpose();
    let rot = match variant {
        IcpVariant::Planar => {
            // Rotation about x in the y-z plane: maximise sum c~ . R q~.
            let num = h[(1, 2)] - h[(2, 1)];
            let den = h[(1, 1)] + h[(2, 2)];
            let a = if num == 0.0 && den == 0.0 {
                0.0
            } else {
                num.atan2(den)
            };
            UnitQuat::from_axis_angle(&Vector3::x_axis(), a)
        }
        IcpVariant::Se3 => {
            let svd = h.svd(true, true);
            let (u, v_t) = (svd.u?, svd.v_t?);
            let v = v_t.transpose();
            let d = (v * u.transpose()).determinant().signum();
            let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
            UnitQuat::from_matrix(&r)
        }
    };
    let mut t = cm - rot * qm;
    if variant == IcpVariant::Planar {
        t.x = 0.0;
    }
    Some(Pose3::from_parts(t.into(), rot))
}

/// Length that turns radians into metres in the acceleration's parameter vector.
const ANGLE_SCALE_M: f64 = 0.01;

type Params = [f64; 6];

fn to_params(x: &Pose3, variant: IcpVariant) -> Params {
    let t = x.translation.vector;
    match variant {
        IcpVariant::Planar => {
            let th = membrane_core::math::planar_from_pose(x).theta_rad;
            [0.0, t.y, t.z, th * ANGLE_SCALE_M, 0.0, 0.0]
        }
        IcpVariant::Se3 => {
            let r = x.rotation.scaled_axis() * ANGLE_SCALE_M;
            [t.x, t.y, t.z, r.x, r.y, r.z]
        }
    }
}

fn from_params(u: &Params, variant: IcpVariant) -> Pose3 {
    match variant {
        IcpVariant::Planar => membrane_core::math::planar_pose(u[1], u[2], u[3] / ANGLE_SCALE_M),
        IcpVariant::Se3 => Pose3::new(
            Vector3::new(u[0], u[1], u[2]),
            Vector3::new(u[3], u[4], u[5]) / ANGLE_SCALE_M,
        ),
    }
}

fn sub(a: &Params, b: &Params) -> Params {
    std::array::from_fn(|i| a[i] - b[i])
}

fn dot(a: &Params, b: &Params) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Anderson acceleration over the last (up to) two ICP steps: `g` the plain step results,
/// `f = g - u` the residuals, newest last. Returns `None` when the least squares is singular.
fn anderson(g: &[Params], f: &[Params]) -> Option<Params> {
    let k = f.len() - 1;
    let fk = &f[k];
    let gk = &g[k];
    let m = k.min(2);
    let d_f = |j: usize| sub(&f[k - j], &f[k - j - 1]);
    let d_g = |j: usize| sub(&g[k - j], &g[k - j - 1]);
    let mut out = *gk;
    match m {
        1 => {
            let a = d_f(0);
            let aa = dot(&a, &a);
            if aa <= 1e-30 {
                return None;
            }
            let gamma = dot(&a, fk) / aa;
            let b = d_g(0);
            for i in 0..6 {
                out[i] -= gamma * b[i];
            }
        }
        2 => {
            let (a0, a1) = (d_f(0), d_f(1));
            let (m00, m01, m11) = (dot(&a0, &a0), dot(&a0, &a1), dot(&a1, &a1));
            let det = m00 * m11 - m01 * m01;
            if det.abs() <= 1e-12 * (m00 * m11).max(1e-300) {
                return None;
            }
            let (r0, r1) = (dot(&a0, fk), dot(&a1, fk));
            let g0 = (m11 * r0 - m01 * r1) / det;
            let g1 = (m00 * r1 - m01 * r0) / det;
            let (b0, b1) = (d_g(0), d_g(1));
            for i in 0..6 {
                out[i] -= g0 * b0[i] + g1 * b1[i];
            }
        }
        _ => return None,
    }
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// Runs ICP from `init` (`x_target_source`).
///
/// With [`IcpVariant::Planar`], `init` must itself be planar (rotation about x, no x
/// translation) for the result to be (it is projected onto the plane otherwise).
///
/// With `config.anderson_depth > 0` the iterates are Anderson-accelerated (AA-ICP, Pavlov et
/// al. 2018): each step still pairs points with their closest surface points and solves the
/// point-to-point update, but the next iterate extrapolates from the last steps; an
/// extrapolation that raises the error is rejected for the plain step.
pub fn register<S: ClosestPoint + ?Sized>(
    source: &[Point3],
    target: &S,
    init: Pose3,
    config: &IcpConfig,
) -> Result<IcpResult> {
    register_with(source, target, init, config, &mut Vec::new())
}

/// [`register`] with the caller's buffer for the per-point neighbour hints (resized to the
/// source; no allocation once its capacity suffices).
pub fn register_with<S: ClosestPoint + ?Sized>(
    source: &[Point3],
    target: &S,
    init: Pose3,
    config: &IcpConfig,
    hints: &mut Vec<u32>,
) -> Result<IcpResult> {
    if source.len() < 3 {
        return Err(Error::TooFewPoints {
            got: source.len(),
            needed: 3,
        });
    }
    let variant = config.variant;
    let max_d2 = config
        .max_correspondence_m
        .map(|d| d * d)
        .unwrap_or(f64::INFINITY);
    let depth = config.anderson_depth.min(2);
    // History of plain steps (g) and residuals (f), newest last, at most depth + 1 entries.
    let mut hist_g: [Params; 3] = [[0.0; 6]; 3];
    let mut hist_f: [Params; 3] = [[0.0; 6]; 3];
    let mut hist_n = 0usize;
    let mut u = to_params(&init, variant);
    let mut last_plain: Option<Params> = None;
    let mut accelerated = false;
    let mut e_prev = f64::INFINITY;
    let mut iterations = 0;
    // Each point's last neighbour bounds its next search (kd-tree targets).
    hints.clear();
    if config.neighbour_hints && target.uses_hints() {
        hints.resize(source.len(), u32::MAX);
    }
    // The last iterate's inlier RMSE and inlier count (Open3D's stopping rule).
    let mut last_fit: Option<(f64, usize)> = None;
    for _ in 0..config.iterations {
        let mut x = from_params(&u, variant);
        let (mut sums, mut err, mut inl, mut inliers) =
            accumulate(source, target, &x, max_d2, hints);
        if accelerated
            && err > e_prev
            && let Some(plain) = last_plain
        {
            // The extrapolation made things worse: take the plain step instead.
            u = plain;
            hist_n = 0;
            x = from_params(&u, variant);
            (sums, err, inl, inliers) = accumulate(source, target, &x, max_d2, hints);
        }
        let stalled = !accelerated && err >= e_prev * (1.0 - config.relative_tolerance);
        e_prev = err;
        if stalled && iterations > 0 {
            break;
        }
        if config.rmse_change_tolerance_m > 0.0 {
            let rmse = if inliers > 0 {
                (inl / inliers as f64).sqrt()
            } else {
                0.0
            };
            if let Some((last_rmse, last_inliers)) = last_fit
                && inliers == last_inliers
                && (rmse - last_rmse).abs() < config.rmse_change_tolerance_m
            {
                break;
            }
            last_fit = Some((rmse, inliers));
        }
        let Some(delta) = solve(&sums, variant) else {
            break;
        };
        iterations += 1;
        let g = to_params(&(delta * x), variant);
        let small = delta.translation.vector.norm() < config.tolerance_translation_m
            && delta.rotation.angle() < config.tolerance_rotation_rad;
        if small {
            u = g;
            break;
        }
        let f = sub(&g, &u);
        if hist_n == depth + 1 {
            hist_g.copy_within(1.., 0);
            hist_f.copy_within(1.., 0);
            hist_n -= 1;
        }
        hist_g[hist_n] = g;
        hist_f[hist_n] = f;
        hist_n += 1;
        last_plain = Some(g);
        accelerated = false;
        u = g;
        if depth > 0
            && hist_n >= 2
            && let Some(a) = anderson(&hist_g[..hist_n], &hist_f[..hist_n])
        {
            u = a;
            accelerated = true;
        }
    }
    let mut x = from_params(&u, variant);
    let (_, mut all, mut inl, mut inliers) = accumulate(source, target, &x, max_d2, hints);
    if accelerated
        && all > e_prev
        && let Some(plain) = last_plain
    {
        x = from_params(&plain, variant);
        (_, all, inl, inliers) = accumulate(source, target, &x, max_d2, hints);
    }
    let rmse_m = (all / source.len() as f64).sqrt();
    let inlier_rmse_m = if inliers > 0 {
        (inl / inliers as f64).sqrt()
    } else {
        rmse_m
    };
    let finite = x.translation.vector.iter().all(|v| v.is_finite())
        && x.rotation.coords.iter().all(|v| v.is_finite())
        && rmse_m.is_finite();
    if !finite {
        return Err(Error::Diverged { iterations });
    }
    if let Some(max_correspondence_m) = config.max_correspondence_m
        && inliers < 3
    {
        return Err(Error::NoCorrespondence {
            inliers,
            points: source.len(),
            max_correspondence_m,
        });
    }
    Ok(IcpResult {
        x_target_source: x,
        rmse_m,
        inlier_rmse_m,
        inliers,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::PointCloudSurface;

    /// `n` points along a helix-like curve, a few centimetres long.
    fn helix(n: usize) -> Vec<Point3> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.3;
                Point3::new(0.01 * t.sin(), 0.02 * t.cos(), 0.003 * t)
            })
            .collect()
    }

    /// The points moved by `truth`, as a registration target.
    fn moved_target(pts: &[Point3], truth: &Pose3) -> PointCloudSurface {
        let moved: Vec<Point3> = pts.iter().map(|p| truth * p).collect();
        PointCloudSurface::new(&moved).unwrap()
    }

    #[test]
    fn no_point_within_the_correspondence_distance_is_an_error() {
        let model: Vec<Point3> = (0..10)
            .map(|i| Point3::new(0.0, 0.001 * i as f64, 0.0))
            .collect();
        let far: Vec<Point3> = model
            .iter()
            .map(|p| p + Vector3::new(0.0, 0.0, 0.5))
            .collect();
        let target = PointCloudSurface::new(&model).unwrap();
        let config = IcpConfig {
            max_correspondence_m: Some(0.01),
            ..IcpConfig::default()
        };
        let r = register(&far, &target, Pose3::identity(), &config);
        assert!(
            matches!(
                r,
                Err(Error::NoCorrespondence {
                    inliers: 0,
                    points: 10,
                    ..
                })
            ),
            "{r:?}"
        );
    }

    #[test]
    fn planar_solve_recovers_a_rotation() {
        let pts = helix(20);
        let truth = Pose3::from_parts(
            Vector3::new(0.0, 0.004, -0.002).into(),
            UnitQuat::from_axis_angle(&Vector3::x_axis(), 0.2),
        );
        let target = moved_target(&pts, &truth);
        let r = register(&pts, &target, Pose3::identity(), &IcpConfig::default()).unwrap();
        let err = r.x_target_source.inverse() * truth;
        assert!(err.translation.vector.norm() < 1e-9, "{err:?}");
        assert!(err.rotation.angle() < 1e-9);
        assert!(r.rmse_m < 1e-9);
    }

    /// Open3D's rule stops once the inlier RMSE moves by less than the tolerance: a loose one
    /// after the first update, none at all never on it.
    #[test]
    fn the_rmse_change_rule_stops_on_a_small_change() {
        let pts = helix(40);
        let truth = Pose3::from_parts(
            Vector3::new(0.001, 0.003, -0.002).into(),
            UnitQuat::from_axis_angle(&Vector3::z_axis(), 0.15),
        );
        let target = moved_target(&pts, &truth);
        let plain = IcpConfig {
            variant: IcpVariant::Se3,
            anderson_depth: 0,
            tolerance_translation_m: 0.0,
            tolerance_rotation_rad: 0.0,
            relative_tolerance: 0.0,
            ..IcpConfig::default()
        };
        let all = register(&pts, &target, Pose3::identity(), &plain).unwrap();
        let loose = IcpConfig {
            rmse_change_tolerance_m: 1.0,
            ..plain
        };
        let early = register(&pts, &target, Pose3::identity(), &loose).unwrap();
        assert_eq!(early.iterations, 1, "{early:?}");
        assert!(all.iterations > 1, "{all:?}");
        assert!(all.rmse_m < early.rmse_m, "{all:?} {early:?}");
    }

    #[test]
    fn too_few_points_is_typed() {
        let target = PointCloudSurface::new(&[Point3::origin()]).unwrap();
        let r = register(
            &[Point3::origin()],
            &target,
            Pose3::identity(),
            &IcpConfig::default(),
        );
        assert!(matches!(r, Err(Error::TooFewPoints { got: 1, .. })));
    }
}
