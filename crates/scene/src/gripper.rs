//! The gripper: two Soft Bubble fingers on a parallel gripper, their frames and rest geometry.
//!
//! Frames: the grasp frame G has x along the grasp axis (from the left membrane
//! to the right one), y-z the grasp plane, z from palm to fingertips. Each bubble has a
//! *footprint frame*: origin at the centre of its elliptical footprint on the finger plate,
//! z along the membrane's outward normal (towards the tool), x along grasp z, so the footprint's
//! long semi-axis lies along grasp z. Its ToF camera sits on the footprint frame's -z axis,
//! looking along +z, with image columns (optical x) along grasp z.

use std::path::Path;

use membrane_core::math::{Matrix3, Pose3, UnitQuat, Vector3};
use membrane_core::{Payload, Side};
use serde::{Deserialize, Serialize};

use crate::Result;
use crate::urdf::{Source, read_text};

/// Link names the gripper URDF must have (see `assets/urdf/gripper.urdf`).
pub const GRASP_FRAME: &str = "grasp_frame";
/// The wrist F/T sensor frame.
pub const FT_FRAME: &str = "ft_sensor";
/// Footprint frame link of each bubble, by [`Side::index`].
pub const FOOTPRINT_FRAMES: [&str; 2] = ["left_bubble_footprint", "right_bubble_footprint"];

/// Rest geometry of one Soft Bubble membrane: a cap over an elliptical footprint.
///
/// Along the long semi-axis `a` the cap is a spherical cap of apex height `h` (radius
/// `R = (a^2 + h^2) / (2h)`); the short axis has the same profile scaled by `b / a`, so the
/// height depends on the elliptical radius `rho = sqrt((x/a)^2 + (y/b)^2)` only. Coordinates
/// `(x, y)` are in the footprint plane, `x` along the long axis; the camera sits
/// `camera_depth_m` behind the plane on the footprint's centre, looking through it. The
/// simulator solves its membranes over this shape and the observation model's nominal rest
/// surfaces are ray cast against it, so both see the same bubble.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BubbleGeometry {
    /// Footprint semi-axis along grasp z (the long one), metres.
    pub semi_axis_long_m: f64,
    /// Footprint semi-axis along grasp y, metres.
    pub semi_axis_short_m: f64,
    /// Height of the cap's apex above the footprint plane, metres.
    pub apex_height_m: f64,
    /// Distance from the camera's optical centre to the footprint plane, metres.
    pub camera_depth_m: f64,
}

impl BubbleGeometry {
    /// The cap's radius of curvature along the long axis, `(a^2 + h^2) / (2h)`, metres.
    pub fn cap_radius_m(&self) -> f64 {
        let (a, h) = (self.semi_axis_long_m, self.apex_height_m);
        (a * a + h * h) / (2.0 * h)
    }

    /// Squared elliptical radius `(x/a)^2 + (y/b)^2`; the footprint is `< 1`.
    pub fn rho2(&self, x_m: f64, y_m: f64) -> f64 {
        let u = x_m / self.semi_axis_long_m;
        let v = y_m / self.semi_axis_short_m;
        u * u + v * v
    }

    /// Height of the rest surface above the footprint plane at `(x, y)`; 0 outside the
    /// footprint.
    pub fn rest_height_m(&self, x_m: f64, y_m: f64) -> f64 {
        let rho2 = self.rho2(x_m, y_m);
        if rho2 >= 1.0 {
            return 0.0;
        }
        let a = self.semi_axis_long_m;
        let r = self.cap_radius_m();
        ((r * r - rho2 * a * a).max(0.0)).sqrt() - (r - self.apex_height_m)
    }

    /// Where the camera ray `(rx, ry, 1)` (camera frame, axes parallel to the footprint's)
    /// meets the rest surface: its z-depth `t` from the optical centre and the footprint
    /// coordinates `(t rx, t ry)`. `None` when the ray crosses the plate outside the
    /// footprint.
    pub fn rest_hit(&self, rx: f64, ry: f64) -> Option<(f64, f64, f64)> {
        let d = self.camera_depth_m;
        // f(t) = (t - d) - z_rest(t rx, t ry) is negative below the surface; bisect from the
        // plate up to beyond the apex.
        let f = |t: f64| (t - d) - self.rest_height_m(t * rx, t * ry);
        if self.rho2(d * rx, d * ry) >= 1.0 {
            return None;
        }
        let (mut lo, mut hi) = (d, d + self.apex_height_m + 1e-6);
        if f(lo) > 0.0 || f(hi) < 0.0 {
            return None;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if f(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let t = 0.5 * (lo + hi);
        Some((t, t * rx, t * ry))
    }
}

/// The gripper's frames and bubbles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GripperModel {
    /// Pose of the wrist F/T sensor frame in the grasp frame.
    pub x_grasp_ft: Pose3,
    /// Rest geometry, shared by both bubbles.
    pub bubble: BubbleGeometry,
    /// Distance between the two undeformed apexes at `grasp_width_m = 0`, metres.
    pub apex_gap_at_zero_width_m: f64,
    /// Change of the apex gap per metre of commanded grasp width (negative: a larger
    /// command closes the gripper harder, as in the paper's action spaces).
    pub apex_gap_per_width: f64,
    /// Mass of the hand below the F/T sensor, kg: the `<inertial>` masses of every link the
    /// sensor's link carries (0 when the URDF gives none).
    #[serde(default)]
    pub hand_mass_kg: f64,
    /// The hand's centre of mass in the grasp frame, metres.
    #[serde(default)]
    pub hand_com_grasp_m: Vector3,
}

impl GripperModel {
    /// Loads the gripper from a URDF file (the shipped one is `assets/urdf/gripper.urdf`).
    ///
    /// Frames come from the joint tree: links [`GRASP_FRAME`], [`FT_FRAME`],
    /// [`FOOTPRINT_FRAMES`] and the camera optical frames of [`Side::camera_frame_id`]; the
    /// footprints must follow this module's frame convention at zero joint position, each camera
    /// on its footprint's axis with parallel axes. The `<membrane:bubble>` element gives the
    /// rest shape, `<membrane:gripper>` the finger joint and the width-to-gap mapping (the
    /// finger joints move each footprint along its +z by [`Self::finger_joint_m`]).
    pub fn from_urdf(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = read_text(path)?;
        let src = Source::parse(path, &text)?;
        let bubble_el = src.ext_one("bubble")?;
        let bubble = BubbleGeometry {
            semi_axis_long_m: bubble_el.f64_in("semi_axis_long", 0.0, 1.0, true)?,
            semi_axis_short_m: bubble_el.f64_in("semi_axis_short", 0.0, 1.0, true)?,
            apex_height_m: bubble_el.f64_in("apex_height", 0.0, 1.0, true)?,
            camera_depth_m: 0.0,
        };
        let gripper_el = src.ext_one("gripper")?;
        let apex_gap_per_width = gripper_el.f64("apex_gap_per_width")?;
        let finger = gripper_el.str("finger_joint")?;
        let finger_joint = src.joint(finger)?;
        if finger_joint.joint_type != urdf_rs::JointType::Prismatic
            || (Vector3::from(finger_joint.axis.xyz.0) - Vector3::z()).norm() > 1e-9
        {
            return Err(src.error_at(
                "joint",
                Some(finger),
                "the finger joint must be prismatic with axis \"0 0 1\" (the footprint normal)",
            ));
        }
        let poses = src.link_poses(&|_| 0.0)?;
        let pose = |link: &str| {
            poses.get(link).copied().ok_or_else(|| {
                let mut known: Vec<_> = poses.keys().map(String::as_str).collect();
                known.sort_unstable();
                src.error_at(
                    "robot",
                    None,
                    format!("no link {link:?}; links: {}", known.join(", ")),
                )
            })
        };
        let x_root_grasp = pose(GRASP_FRAME)?;
        let x_grasp_ft = x_root_grasp.inverse() * pose(FT_FRAME)?;
        let (hand_mass_kg, hand_com_grasp_m) = hand_inertia(&src, &poses, &x_root_grasp)?;
        let nominal = Self {
            x_grasp_ft,
            bubble,
            apex_gap_at_zero_width_m: 0.0,
            apex_gap_per_width,
            hand_mass_kg,
            hand_com_grasp_m,
        };
        let mut gaps = [0.0; 2];
        let mut depths = [0.0; 2];
        for side in Side::BOTH {
            let footprint = FOOTPRINT_FRAMES[side.index()];
            let x_grasp_fp = x_root_grasp.inverse() * pose(footprint)?;
            // The convention's footprint at zero gap, to compare rotation and axis.
            let expected = nominal.x_grasp_footprint(side, 0.0);
            let offset = x_grasp_fp.translation.vector;
            if x_grasp_fp.rotation.angle_to(&expected.rotation) > 1e-6
                || offset.y.abs() > 1e-9
                || offset.z.abs() > 1e-9
            {
                return Err(src.error_at(
                    "link",
                    Some(footprint),
                    "footprint frame does not follow the convention (on the grasp x axis, z \
                     towards the other finger, x along grasp z)",
                ));
            }
            gaps[side.index()] = 2.0 * (offset.x.abs() - bubble.apex_height_m);
            let camera = side.camera_frame_id();
            let x_fp_cam = pose(footprint)?.inverse() * pose(camera)?;
            let t = x_fp_cam.translation.vector;
            if x_fp_cam.rotation.angle() > 1e-6
                || t.x.abs() > 1e-9
                || t.y.abs() > 1e-9
                || t.z >= 0.0
            {
                return Err(src.error_at(
                    "link",
                    Some(camera),
                    "camera optical frame must sit on its footprint's -z axis with parallel axes",
                ));
            }
            depths[side.index()] = -t.z;
        }
        if (gaps[0] - gaps[1]).abs() > 1e-9 || (depths[0] - depths[1]).abs() > 1e-9 {
            return Err(src.error_at(
                "robot",
                None,
                format!(
                    "the two fingers are not symmetric (apex gaps {gaps:?} m, camera depths \
                     {depths:?} m)"
                ),
            ));
        }
        let right = src
            .robot
            .joints
            .iter()
            .find(|j| j.child.link == FOOTPRINT_FRAMES[1]);
        let left = src
            .robot
            .joints
            .iter()
            .find(|j| j.child.link == FOOTPRINT_FRAMES[0]);
        for j in [left, right].into_iter().flatten() {
            let mimics = j.mimic.as_ref().is_some_and(|m| {
                m.joint == finger
                    && m.multiplier.unwrap_or(1.0) == 1.0
                    && m.offset.unwrap_or(0.0) == 0.0
            });
            if j.name != finger && !mimics {
                return Err(src.error_at(
                    "joint",
                    Some(&j.name),
                    format!("must be {finger:?} or mimic it with multiplier 1 and offset 0"),
                ));
            }
        }
        Ok(Self {
            bubble: BubbleGeometry {
                camera_depth_m: depths[0],
                ..bubble
            },
            apex_gap_at_zero_width_m: gaps[0],
            ..nominal
        })
    }

    /// The hand below the wrist sensor as a payload, for the F/T sensor's gravity compensation
    /// ([`membrane_core::StateAssembler::bias_wrench_with_payload`]).
    pub fn payload(&self) -> Payload {
        Payload {
            mass_kg: self.hand_mass_kg,
            com_grasp_m: self.hand_com_grasp_m.into(),
            x_grasp_ft: self.x_grasp_ft,
        }
    }

    /// Loads the shipped gripper, `assets/urdf/gripper.urdf` (see [`crate::assets_dir`]).
    pub fn load_default() -> Result<Self> {
        Self::from_urdf(crate::assets_dir().join("urdf/gripper.urdf"))
    }

    /// Position of the finger joints for a commanded grasp width, metres: how far each
    /// footprint moves along its +z (towards the other finger) from its place at zero width.
    pub fn finger_joint_m(&self, grasp_width_m: f64) -> f64 {
        -0.5 * self.apex_gap_per_width * grasp_width_m
    }

    /// Distance between the undeformed apexes for a commanded grasp width, metres.
    /// Negative values mean the rest shapes would overlap (the tool holds them apart).
    pub fn apex_gap_m(&self, grasp_width_m: f64) -> f64 {
        self.apex_gap_at_zero_width_m + self.apex_gap_per_width * grasp_width_m
    }

    /// The commanded grasp width that puts the undeformed apexes `apex_gap_m` apart (the
    /// inverse of [`GripperModel::apex_gap_m`], unclamped); `None` when the gap does not
    /// change with the width.
    pub fn width_for_apex_gap_m(&self, apex_gap_m: f64) -> Option<f64> {
        (self.apex_gap_per_width.abs() > 1e-12)
            .then(|| (apex_gap_m - self.apex_gap_at_zero_width_m) / self.apex_gap_per_width)
    }

    /// How far each footprint plate lies from the grasp frame along grasp x at a commanded
    /// width (the left one at `-offset`, the right one at `+offset`; see
    /// [`GripperModel::x_grasp_footprint`]).
    pub fn footprint_offset_m(&self, grasp_width_m: f64) -> f64 {
        0.5 * self.apex_gap_m(grasp_width_m) + self.bubble.apex_height_m
    }

    /// Pose of a bubble's footprint frame in the grasp frame for a commanded width.
    pub fn x_grasp_footprint(&self, side: Side, grasp_width_m: f64) -> Pose3 {
        let offset = self.footprint_offset_m(grasp_width_m);
        // Footprint x along grasp z; footprint z along the outward normal (towards the tool).
        let (x_axis, z_axis, x_pos) = match side {
            Side::Left => (Vector3::z(), Vector3::x(), -offset),
            Side::Right => (Vector3::z(), -Vector3::x(), offset),
        };
        let y_axis = z_axis.cross(&x_axis);
        let rot = UnitQuat::from_matrix(&Matrix3::from_columns(&[x_axis, y_axis, z_axis]));
        Pose3::from_parts(Vector3::new(x_pos, 0.0, 0.0).into(), rot)
    }

    /// Pose of a bubble's camera optical frame in the grasp frame for a commanded width
    /// (`x_grasp_camera`): on the footprint's axis, `camera_depth_m` behind the plate, axes
    /// parallel to the footprint frame.
    pub fn x_grasp_camera(&self, side: Side, grasp_width_m: f64) -> Pose3 {
        self.x_grasp_footprint(side, grasp_width_m)
            * Pose3::translation(0.0, 0.0, -self.bubble.camera_depth_m)
    }
}

/// The mass and centre of mass (grasp frame) of every link below [`FT_FRAME`] in the joint
/// tree, from their `<inertial>` elements; fails on a negative or non-finite mass.
fn hand_inertia(
    src: &Source<'_>,
    poses: &std::collections::HashMap<String, Pose3>,
    x_root_grasp: &Pose3,
) -> Result<(f64, Vector3)> {
    let mut below = vec![FT_FRAME.to_owned()];
    let mut i = 0;
    while i < below.len() {
        let parent = below[i].clone();
        below.extend(
            src.robot
                .joints
                .iter()
                .filter(|j| j.parent.link == parent)
                .map(|j| j.child.link.clone()),
        );
        i += 1;
    }
    let (mut mass_kg, mut moment) = (0.0, Vector3::zeros());
    for name in below.iter().skip(1) {
        let link = src.link(name)?;
        let m = link.inertial.mass.value;
        if !(m.is_finite() && m >= 0.0) {
            return Err(src.error_at(
                "link",
                Some(name),
                format!("inertial mass must be finite and non-negative, got {m}"),
            ));
        }
        let Some(x_root_link) = poses.get(name) else {
            continue;
        };
        let origin = Vector3::from(link.inertial.origin.xyz.0);
        let com_grasp = x_root_grasp.inverse() * (x_root_link * nalgebra::Point3::from(origin));
        mass_kg += m;
        moment += m * com_grasp.coords;
    }
    let com = if mass_kg > 0.0 {
        moment / mass_kg
    } else {
        Vector3::zeros()
    };
    Ok((mass_kg, com))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_hits_lie_on_the_rest_surface() {
        let g = GripperModel::load_default().unwrap().bubble;
        let d = g.camera_depth_m;
        // The central ray meets the apex.
        let (t, x, y) = g.rest_hit(0.0, 0.0).unwrap();
        assert!((t - (d + g.apex_height_m)).abs() < 1e-12 && x == 0.0 && y == 0.0);
        assert_eq!(g.rest_height_m(0.0, 0.0), g.apex_height_m);
        for (rx, ry) in [(0.2, 0.1), (-0.35, 0.0), (0.0, -0.3), (0.3, 0.25)] {
            let (t, x, y) = g.rest_hit(rx, ry).unwrap();
            assert!(((t - d) - g.rest_height_m(x, y)).abs() < 1e-9, "{rx} {ry}");
            assert!(g.rho2(x, y) < 1.0);
        }
        // Rays that cross the plate outside the footprint miss; the rim is at height 0.
        assert!(g.rest_hit(0.6, 0.0).is_none());
        assert_eq!(g.rest_height_m(g.semi_axis_long_m, 0.0), 0.0);
        assert!(g.rest_height_m(0.0, 0.99 * g.semi_axis_short_m) > 0.0);
    }

    fn close(a: &Pose3, b: &Pose3, tol: f64) -> bool {
        (a.translation.vector - b.translation.vector).norm() < tol
            && a.rotation.angle_to(&b.rotation) < tol
    }

    #[test]
    fn shipped_urdf_is_the_gripper_of_the_docs() {
        // docs/assets.md and docs/simulator.md: 80 x 60 mm footprints, 25 mm apex, cameras
        // 80 mm behind the plates, the F/T sensor 0.12 m behind the grasp frame, apexes 18 mm
        // apart at width 0, closing 0.7 m per metre of width.
        let g = GripperModel::load_default().unwrap();
        assert!(close(
            &g.x_grasp_ft,
            &Pose3::translation(0.0, 0.0, -0.12),
            1e-12
        ));
        for (a, b) in [
            (g.bubble.semi_axis_long_m, 0.040),
            (g.bubble.semi_axis_short_m, 0.030),
            (g.bubble.apex_height_m, 0.025),
            (g.bubble.camera_depth_m, 0.080),
            (g.apex_gap_at_zero_width_m, 0.018),
            (g.apex_gap_per_width, -0.7),
            // The hand below the sensor: 1.2 kg, 70 mm behind the grasp frame.
            (g.hand_mass_kg, 1.2),
            (g.hand_com_grasp_m.z, -0.07),
            (g.hand_com_grasp_m.xy().norm(), 0.0),
        ] {
            assert!((a - b).abs() < 1e-12, "{a} != {b}");
        }
        let payload = g.payload();
        assert_eq!(payload.mass_kg, 1.2);
        assert_eq!(payload.x_grasp_ft, g.x_grasp_ft);
    }

    #[test]
    fn camera_extrinsics_follow_the_urdf_joints_at_every_width() {
        let path = crate::assets_dir().join("urdf/gripper.urdf");
        let text = read_text(&path).unwrap();
        let src = Source::parse(&path, &text).unwrap();
        let g = GripperModel::from_urdf(&path).unwrap();
        for width in [-0.01, 0.0, 0.012, 0.025, 0.04] {
            let q = g.finger_joint_m(width);
            let poses = src
                .link_poses(&|j| if j == "left_finger_joint" { q } else { 0.0 })
                .unwrap();
            let x_root_grasp = poses[GRASP_FRAME];
            for side in Side::BOTH {
                let x_grasp_cam = x_root_grasp.inverse() * poses[side.camera_frame_id()];
                let model = g.x_grasp_camera(side, width);
                assert!(
                    close(&x_grasp_cam, &model, 1e-9),
                    "{side:?} at {width}: urdf {x_grasp_cam} vs model {model}"
                );
                let x_grasp_fp = x_root_grasp.inverse() * poses[FOOTPRINT_FRAMES[side.index()]];
                assert!(close(&x_grasp_fp, &g.x_grasp_footprint(side, width), 1e-9));
            }
        }
    }

    #[test]
    fn bad_gripper_urdfs_name_file_and_element() {
        let dir = tempfile::tempdir().unwrap();
        let good = read_text(&crate::assets_dir().join("urdf/gripper.urdf")).unwrap();
        let cases = [
            (
                good.replace("apex_height=\"0.025\"", "apex_heigth=\"0.025\""),
                "membrane:bubble",
                "unknown attribute \"apex_heigth\"; known attributes: semi_axis_long",
            ),
            (
                good.replace("semi_axis_short=\"0.030\"", "semi_axis_short=\"-1\""),
                "membrane:bubble",
                "out of range",
            ),
            (
                good.replace(
                    "<membrane:gripper finger_joint=\"left_finger_joint\"",
                    "<membrane:gripper finger_joint=\"left_joint\"",
                ),
                "robot",
                "no joint \"left_joint\"; joints: ft_sensor_joint",
            ),
            (
                good.replace(
                    "<origin xyz=\"0 0 -0.08\" rpy=\"0 0 0\"/>",
                    "<origin xyz=\"0 0.01 -0.08\"/>",
                ),
                "link name=\"pico_flexx_left_optical_frame\"",
                "camera optical frame must sit",
            ),
            (
                good.replace(
                    "<mimic joint=\"left_finger_joint\" multiplier=\"1\"",
                    "<mimic joint=\"left_finger_joint\" multiplier=\"2\"",
                ),
                "joint name=\"right_finger_joint\"",
                "mimic it",
            ),
            (good.replace("</robot>", ""), "", "malformed xml"),
        ];
        for (i, (text, element, reason)) in cases.iter().enumerate() {
            let path = dir.path().join(format!("bad{i}.urdf"));
            std::fs::write(&path, text).unwrap();
            let e = GripperModel::from_urdf(&path).unwrap_err().to_string();
            assert!(e.contains(&format!("bad{i}.urdf")), "{e}");
            assert!(e.contains(element), "case {i}: {e}");
            assert!(e.contains(reason), "case {i}: {e}");
        }
    }

    #[test]
    fn cameras_look_at_each_other() {
        let g = GripperModel::load_default().unwrap();
        let l = g.x_grasp_camera(Side::Left, 0.02);
        let r = g.x_grasp_camera(Side::Right, 0.02);
        let zl = l.rotation * Vector3::z();
        let zr = r.rotation * Vector3::z();
        assert!((zl - Vector3::x()).norm() < 1e-12);
        assert!((zr + Vector3::x()).norm() < 1e-12);
        // Image columns run along grasp z on both cameras.
        assert!((l.rotation * Vector3::x() - Vector3::z()).norm() < 1e-12);
        assert!((r.rotation * Vector3::x() - Vector3::z()).norm() < 1e-12);
        // Apexes are apex_gap apart.
        let apex = Pose3::translation(0.0, 0.0, g.bubble.apex_height_m);
        let al = (g.x_grasp_footprint(Side::Left, 0.02) * apex)
            .translation
            .vector;
        let ar = (g.x_grasp_footprint(Side::Right, 0.02) * apex)
            .translation
            .vector;
        assert!(((ar - al).norm() - g.apex_gap_m(0.02).abs()).abs() < 1e-12);
    }
}
