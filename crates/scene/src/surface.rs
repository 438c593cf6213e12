//! Environment surfaces: a plane patch (whiteboard, table) with Coulomb friction.

use std::path::Path;

use membrane_core::math::{Point3, Pose3, Vector3};
use serde::{Deserialize, Serialize};

use crate::urdf::{Source, pose_from_urdf, read_text};
use crate::{Result, ToolModel};

/// A rectangular planar surface in the world.
///
/// The surface frame S has its origin at the centre of the top face, z along the outward normal
/// and x, y along the rectangle's sides (`extent_m[0]` along x).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// Name (the URDF robot name).
    pub name: String,
    /// Pose of the surface frame in the world (the URDF root link's frame).
    pub x_world_surface: Pose3,
    /// Outward unit normal in the world (the surface frame's z axis).
    pub normal_world: Vector3,
    /// Side lengths along the surface frame's x and y, metres.
    pub extent_m: [f64; 2],
    /// Coulomb friction coefficient of the surface material.
    pub friction: f64,
}

impl Surface {
    /// Loads a surface URDF: `<membrane:surface link=... friction=...>` names a link whose first
    /// `<collision>` is a `<box>`; the plane is the box's top (+z) face.
    pub fn from_urdf(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = read_text(path)?;
        let src = Source::parse(path, &text)?;
        let el = src.ext_one("surface")?;
        let link_name = el.str("link")?;
        let friction = el.f64_in("friction", 0.0, 3.0, true)?;
        let link = src.link(link_name)?;
        let Some(collision) = link.collision.first() else {
            return Err(src.error_at(
                "link",
                Some(link_name),
                "the surface link has no <collision>",
            ));
        };
        let urdf_rs::Geometry::Box { size } = &collision.geometry else {
            return Err(src.error_at(
                "link",
                Some(link_name),
                "the surface's first <collision> must be a <box>",
            ));
        };
        let [sx, sy, sz] = size.0;
        if !(sx > 0.0 && sy > 0.0 && sz > 0.0) {
            return Err(src.error_at("box", None, "box dimensions must be positive"));
        }
        let poses = src.link_poses(&|_| 0.0)?;
        let x_world_link = poses
            .get(link_name)
            .copied()
            .unwrap_or_else(Pose3::identity);
        let x_world_surface = x_world_link
            * pose_from_urdf(&collision.origin)
            * Pose3::translation(0.0, 0.0, sz / 2.0);
        Ok(Self {
            name: src.robot.name.clone(),
            normal_world: x_world_surface.rotation * Vector3::z(),
            x_world_surface,
            extent_m: [sx, sy],
            friction,
        })
    }

    /// Loads a shipped surface by name (`whiteboard`, `table`) from `assets/urdf/surfaces/`.
    pub fn load(name: &str) -> Result<Self> {
        Self::from_urdf(
            crate::assets_dir()
                .join("urdf/surfaces")
                .join(format!("{name}.urdf")),
        )
    }

    /// Signed height of a world point above the plane, metres (negative below).
    pub fn height_m(&self, p_world: &Point3) -> f64 {
        (p_world.coords - self.x_world_surface.translation.vector).dot(&self.normal_world)
    }

    /// Whether a world point's projection onto the plane lies inside the rectangle.
    pub fn contains_projection(&self, p_world: &Point3) -> bool {
        let p = self.x_world_surface.inverse_transform_point(p_world);
        p.x.abs() <= self.extent_m[0] / 2.0 && p.y.abs() <= self.extent_m[1] / 2.0
    }

    /// Friction coefficient between this surface and a tool: the geometric mean of the two
    /// materials' coefficients (the combination rule of ODE and Bullet).
    pub fn friction_with(&self, tool: &ToolModel) -> f64 {
        (self.friction * tool.friction_environment).sqrt()
    }
}
