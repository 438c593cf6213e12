//! The object-pose loss of the paper's eq. 1 for planar in-hand poses `q = (y, z, theta)`:
//! the mean squared distance between the tool's model points placed by two poses,
//! `L(q1, q2) = 1/M sum_i |H(q1) z_i - H(q2) z_i|^2` (the paper's `- 1` cancels the homogeneous
//! coordinate in its notation; here the distance is taken in R^3, so it is omitted).
//!
//! `H(q)` turns by `theta` about the grasp x axis and shifts by `(0, y, z)`, so only the points'
//! `(y, z)` coordinates enter, and the mean over points reduces exactly to three statistics of
//! the cloud ([`PoseLossStats`]): with `d = (y1 - y2, z1 - z2)` and `R = R(theta1) - R(theta2)`,
//! `L = |d|^2 + 2 d . (R m) + 2 (1 - cos(theta1 - theta2)) s`, `m` the mean `(y, z)` of the
//! points and `s` the mean of `y^2 + z^2`.

use candle_core::Tensor;

/// The statistics of a tool cloud that the loss needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseLossStats {
    /// Mean y of the points, tool frame, metres.
    pub mean_y_m: f32,
    /// Mean z of the points.
    pub mean_z_m: f32,
    /// Mean of `y^2 + z^2`, square metres.
    pub mean_r2_m2: f32,
}

impl PoseLossStats {
    /// Statistics of `points_tool`.
    pub fn of(points_tool: &[[f32; 3]]) -> Self {
        let n = points_tool.len().max(1) as f64;
        let (mut y, mut z, mut r2) = (0.0f64, 0.0f64, 0.0f64);
        for p in points_tool {
            let (py, pz) = (f64::from(p[1]), f64::from(p[2]));
            y += py;
            z += pz;
            r2 += py * py + pz * pz;
        }
        Self {
            mean_y_m: (y / n) as f32,
            mean_z_m: (z / n) as f32,
            mean_r2_m2: (r2 / n) as f32,
        }
    }
}

/// The loss by its definition: the mean over the points, square metres.
pub fn object_pose_loss(q1: [f32; 3], q2: [f32; 3], points_tool: &[[f32; 3]]) -> f64 {
    let place = |q: [f32; 3], p: [f32; 3]| -> [f64; 2] {
        let (s, c) = f64::from(q[2]).sin_cos();
        let (py, pz) = (f64::from(p[1]), f64::from(p[2]));
        [
            f64::from(q[0]) + c * py - s * pz,
            f64::from(q[1]) + s * py + c * pz,
        ]
    };
    let n = points_tool.len().max(1) as f64;
    points_tool
        .iter()
        .map(|&p| {
            let (a, b) = (place(q1, p), place(q2, p));
            (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
        })
        .sum::<f64>()
        / n
}

/// The loss from the cloud's statistics (exactly [`object_pose_loss`] up to rounding).
pub fn object_pose_loss_stats(q1: [f32; 3], q2: [f32; 3], s: &PoseLossStats) -> f64 {
    let (dy, dz) = (f64::from(q1[0] - q2[0]), f64::from(q1[1] - q2[1]));
    let (t1, t2) = (f64::from(q1[2]), f64::from(q2[2]));
    let (dc, ds) = (t1.cos() - t2.cos(), t1.sin() - t2.sin());
    let (my, mz) = (f64::from(s.mean_y_m), f64::from(s.mean_z_m));
    let rm = [dc * my - ds * mz, ds * my + dc * mz];
    dy * dy
        + dz * dz
        + 2.0 * (dy * rm[0] + dz * rm[1])
        + 2.0 * (1.0 - (t1 - t2).cos()) * f64::from(s.mean_r2_m2)
}

/// The mean loss over a batch: `q1`, `q2` `[B, 3]`, `stats` `[B, 3]` rows
/// `(mean_y, mean_z, mean_r2)` of each sample's tool. Differentiable in both poses.
pub(crate) fn object_pose_loss_tensor(
    q1: &Tensor,
    q2: &Tensor,
    stats: &Tensor,
) -> candle_core::Result<Tensor> {
    let col = |t: &Tensor, i: usize| t.narrow(1, i, 1);
    let (dy, dz) = ((col(q1, 0)? - col(q2, 0)?)?, (col(q1, 1)? - col(q2, 1)?)?);
    let (t1, t2) = (col(q1, 2)?, col(q2, 2)?);
    let dc = (t1.cos()? - t2.cos()?)?;
    let ds = (t1.sin()? - t2.sin()?)?;
    let (my, mz, r2) = (col(stats, 0)?, col(stats, 1)?, col(stats, 2)?);
    let rm0 = ((&dc * &my)? - (&ds * &mz)?)?;
    let rm1 = ((&ds * &my)? + (&dc * &mz)?)?;
    let cross = (((&dy * rm0)? + (&dz * rm1)?)? * 2.0)?;
    let rot = (((t1 - t2)?.cos()?.affine(-1.0, 1.0)? * r2)? * 2.0)?;
    let l = ((dy.sqr()? + dz.sqr()?)? + cross)?;
    (l + rot)?.mean_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_matches_definition() {
        let pts: Vec<[f32; 3]> = (0..40)
            .map(|i| {
                let a = i as f32 * 0.3;
                [
                    0.01 * a.cos(),
                    0.01 * a.sin() + 0.002,
                    -0.07 + 0.0035 * i as f32,
                ]
            })
            .collect();
        let s = PoseLossStats::of(&pts);
        for (q1, q2) in [
            ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
            ([0.01, -0.02, 0.3], [0.0, 0.01, -0.2]),
            ([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),
        ] {
            let a = object_pose_loss(q1, q2, &pts);
            let b = object_pose_loss_stats(q1, q2, &s);
            assert!((a - b).abs() < 1e-9 + 1e-5 * a, "{a} {b}");
            let t =
                |q: [f32; 3]| Tensor::from_slice(&q, (1, 3), &candle_core::Device::Cpu).unwrap();
            let st = Tensor::from_slice(
                &[s.mean_y_m, s.mean_z_m, s.mean_r2_m2],
                (1, 3),
                &candle_core::Device::Cpu,
            )
            .unwrap();
            let c = f64::from(
                object_pose_loss_tensor(&t(q1), &t(q2), &st)
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap(),
            );
            assert!((a - c).abs() < 1e-7 + 1e-4 * a, "{a} {c}");
        }
        assert_eq!(
            object_pose_loss([0.1, 0.2, 0.3], [0.1, 0.2, 0.3], &pts),
            0.0
        );
    }
}
