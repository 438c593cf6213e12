//! Seeded random actions from the paper's two action spaces, on the start states of the two
//! tasks: what data collection runs, used by the transition bench and the `throughput` example.
//!
//! Bounds are the paper's (appendix, "Experimental Setup"): drawing, width 10-40 mm,
//! dy 0-20 mm, dz -5..5 mm (the upper bound is the impedance's reach, taken as 5 mm),
//! dphi within pi/36; pivoting, width 5-40 mm, dy within 40 mm, dz from -d_env to 20 mm
//! (d_env = 20 mm), dphi within pi/6.

use crate::config::SimConfig;
use crate::error::Result;
use crate::world::{ActionReport, Surface, World};
use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::math::{Pose3, Vector3};
use membrane_scene::{GripperModel, ToolBuilder};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// One of the paper's tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// A marker on the whiteboard.
    Drawing,
    /// A probe pivoted against the table.
    Pivoting,
}

impl Task {
    /// `(low, high)` of (width m, dy m, dz m, dphi rad).
    pub fn bounds(self) -> ([f64; 4], [f64; 4]) {
        match self {
            Task::Drawing => (
                [0.010, 0.0, -0.005, -PI / 36.0],
                [0.040, 0.020, 0.005, PI / 36.0],
            ),
            Task::Pivoting => (
                [0.005, -0.040, -0.020, -PI / 6.0],
                [0.040, 0.040, 0.020, PI / 6.0],
            ),
        }
    }

    /// The task's start state for episode `episode`: drawing, a 13 cm marker grasped
    /// fingertips-down at 25 mm and pressed on the whiteboard with 1 N; pivoting, a 14 cm probe
    /// fed at +45 deg (even episodes) or -45 deg (odd ones), pressed on the table with 1 N.
    pub fn start(self, episode: u64) -> Result<World> {
        let mut world = World::new(
            SimConfig::soft_bubble()?,
            GripperModel::load_default()?,
            episode,
        )?;
        let down = Pose3::translation(0.0, 0.0, 0.3) * Pose3::rotation(Vector3::x() * PI);
        let (tool, theta) = match self {
            Task::Drawing => {
                world.set_surface(Some(Surface::load("whiteboard")?));
                (
                    ToolBuilder::marker("marker", 0.13, 0.007, 0.01).build()?,
                    0.0,
                )
            }
            Task::Pivoting => {
                world.set_surface(Some(Surface::load("table")?));
                let sign = if episode.is_multiple_of(2) { 1.0 } else { -1.0 };
                (
                    ToolBuilder::capsule("probe", 0.14, 0.007)
                        .mass_kg(0.03)
                        .build()?,
                    sign * PI / 4.0,
                )
            }
        };
        world.grasp(tool, down, 0.025, InHandPose::new(0.0, 0.0, theta))?;
        world.press_onto_surface(1.0, 0.001, 0.0005, 40)?;
        Ok(world)
    }

    /// `n` seeded actions drawn uniformly from the task's bounds.
    pub fn random_actions(self, n: usize, seed: u64) -> Vec<GripperAction> {
        let (lo, hi) = self.bounds();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let a: [f64; 4] = std::array::from_fn(|i| rng.random_range(lo[i]..=hi[i]));
                GripperAction::new(a[0], a[1], a[2], a[3])
            })
            .collect()
    }
}

/// Runs `actions` on `world` as transitions (each followed by two noisy renders and one F/T
/// sample, as collection does); returns each action's report.
pub fn run_transitions(world: &mut World, actions: &[GripperAction]) -> Result<Vec<ActionReport>> {
    let mut reports = Vec::with_capacity(actions.len());
    for a in actions {
        let r = world.execute(*a)?;
        std::hint::black_box(world.render_both());
        std::hint::black_box(world.read_ft());
        reports.push(r);
        if world.dropped() {
            break;
        }
    }
    Ok(reports)
}
