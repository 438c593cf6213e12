//! Seeded random actions drawn uniformly from an action space, on the start states of the two
//! tasks: what data collection runs, used by the transition bench and the `throughput` example.
//!
//! The action spaces are the tasks' (`assets/config/tasks/*.toml`, read by `membrane-tasks`):
//! the caller passes them in, this crate sits above the tasks and does not read their files.

use crate::config::SimConfig;
use crate::error::Result;
use crate::surface::InkedSurface;
use crate::world::{ActionReport, World};
use membrane_core::InHandPose;
use membrane_core::math::{Pose3, Vector3};
use membrane_core::{ActionBounds, GripperAction};
use membrane_scene::{GripperModel, ToolBuilder};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// The start state of one of the paper's tasks, as a simulated world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartState {
    /// Drawing: a marker pressed on the whiteboard.
    MarkerOnBoard,
    /// Pivoting: a probe pressed on the table.
    ProbeOnTable,
}

impl StartState {
    /// The start state of episode `episode`: drawing, a 13 cm marker grasped fingertips-down
    /// at 25 mm and pressed on the whiteboard with 1 N; pivoting, a 14 cm probe fed at +45 deg
    /// (even episodes) or -45 deg (odd ones), pressed on the table with 1 N.
    pub fn world(self, episode: u64) -> Result<World> {
        let mut world = World::new(
            SimConfig::soft_bubble()?,
            GripperModel::load_default()?,
            episode,
        )?;
        let down = Pose3::translation(0.0, 0.0, 0.3) * Pose3::rotation(Vector3::x() * PI);
        let (tool, theta) = match self {
            Self::MarkerOnBoard => {
                world.set_surface(Some(InkedSurface::load("whiteboard")?));
                (
                    ToolBuilder::marker("marker", 0.13, 0.007, 0.01).build()?,
                    0.0,
                )
            }
            Self::ProbeOnTable => {
                world.set_surface(Some(InkedSurface::load("table")?));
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
}

/// `n` seeded actions drawn uniformly from `bounds` (each dimension within its closed range).
pub fn random_actions(bounds: &ActionBounds, n: usize, seed: u64) -> Vec<GripperAction> {
    let (lo, hi) = (bounds.low().to_array(), bounds.high().to_array());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let a: [f64; 4] = std::array::from_fn(|i| rng.random_range(lo[i]..=hi[i]));
            GripperAction::new(a[0], a[1], a[2], a[3])
        })
        .collect()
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
