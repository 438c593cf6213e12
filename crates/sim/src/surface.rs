//! The simulator's view of an environment surface: the scene's surface and the ink on it.

use crate::error::Result;
use crate::ink::InkMask;
use membrane_core::math::Pose3;
use membrane_scene::ToolModel;

/// An environment surface as the simulator sees it: the scene's surface (loaded from its URDF,
/// the only description of it) and the ink a marker left on it.
#[derive(Debug, Clone, PartialEq)]
pub struct InkedSurface {
    /// The surface: frame (origin at the centre of the top face, z out of it), extent along
    /// the frame's x and y, friction.
    pub scene: membrane_scene::Surface,
    /// The ink a marker left (1 px/mm, columns along the surface's x).
    pub ink: InkMask,
}

impl InkedSurface {
    /// The simulator's view of a surface of the scene, with an empty 1 px/mm ink mask.
    pub fn from_scene(scene: membrane_scene::Surface) -> Self {
        let ink = InkMask::new(scene.extent_m, 0.001);
        Self { scene, ink }
    }

    /// Loads a shipped surface by name (`whiteboard`, `table`), see
    /// [`membrane_scene::Surface::load`].
    pub fn load(name: &str) -> Result<Self> {
        Ok(Self::from_scene(membrane_scene::Surface::load(name)?))
    }

    /// Pose of the surface frame in the world.
    pub fn x_world_surface(&self) -> &Pose3 {
        &self.scene.x_world_surface
    }

    /// Coulomb friction between this surface and a tool (the scene's combination rule,
    /// [`membrane_scene::Surface::friction_with`]).
    pub fn friction_with(&self, tool: &ToolModel) -> f64 {
        self.scene.friction_with(tool)
    }
}
