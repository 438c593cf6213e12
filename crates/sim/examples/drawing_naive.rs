//! How hard the 0.6 m evaluation line is for a controller that assumes a rigid grasp: every
//! marker of the catalogue, the paper's drawing action space and start protocol (the values of
//! `assets/config/tasks/drawing.toml`), coverage of the line's ink mask.
//!
//! `cargo run --release -p membrane-sim --example drawing_naive [MARKER]`
//!
//! Per marker: fed with each membrane squeezed 4 mm (width clamped to 10-40 mm), perpendicular
//! to the board, tip 3 mm above the line's start, pressed until the board pushes back with
//! 1.5 N. Each action then aims the tip at the next goal (every 10 mm along the line, 2 mm
//! into the board, at least 1 mm ahead of the assumed tip), assuming the tool stays at the in-hand pose it had at the start; the
//! action is clamped to the bounds, the width kept. The episode ends when the assumed tip
//! reaches the line's end (within 5 mm), after 80 actions or when the marker drops. Coverage:
//! the fraction of the line's ink-wide mask (at least one pixel wide, as the simulator's ink)
//! that was inked (the paper's score). `MARKER`
//! picks one marker (`builder_marker` is the code-built one of the benches).
use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3, planar_from_pose};
use membrane_core::{GripperAction, InHandPose};
use membrane_scene::{Catalogue, GripperModel, ToolKind};
use membrane_sim::geometry::support_point;
use membrane_sim::{SimConfig, Surface, World};

const LINE_START: [f64; 2] = [-0.3, 0.0];
const LINE_LENGTH_M: f64 = 0.6;
const GOAL_SPACING_M: f64 = 0.01;
const END_TOLERANCE_M: f64 = 0.005;
const REACHED_M: f64 = 0.001;
const PRESS_DEPTH_M: f64 = 0.002;
const SQUEEZE_M: f64 = 0.004;
const MAX_ACTIONS: usize = 80;
const LOW: [f64; 4] = [0.010, 0.0, -0.005, -std::f64::consts::PI / 36.0];
const HIGH: [f64; 4] = [0.040, 0.020, 0.005, std::f64::consts::PI / 36.0];

/// What one episode gave.
struct Outcome {
    coverage: f64,
    actions: usize,
    failed: usize,
    dropped: bool,
    tip_progress_m: f64,
    max_tilt_deg: f64,
    final_tilt_deg: f64,
    mean_force_n: f64,
    inked_fraction_of_actions: f64,
}

fn episode(tool: &membrane_scene::ToolModel, seed: u64) -> anyhow::Result<Outcome> {
    let gripper = GripperModel::load_default()?;
    let mut world = World::new(SimConfig::soft_bubble()?, gripper.clone(), seed)?;
    let board = Surface::load("whiteboard")?;
    let x_ws = *board.x_world_surface();
    world.set_surface(Some(board));
    let tip = tool
        .marker
        .ok_or_else(|| anyhow::anyhow!("{} has no tip", tool.name))?
        .tip_tool;
    // The drawing grasp frame: y along the line, z into the board.
    let n_w = x_ws.rotation * Vector3::z();
    let y = x_ws.rotation * Vector3::x();
    let z = -n_w;
    let rot = UnitQuat::from_matrix(&Matrix3::from_columns(&[y.cross(&z), y, z]));
    let radius = support_point(tool, &Pose3::identity(), &Vector3::x()).x;
    let gap = 2.0 * radius - 2.0 * SQUEEZE_M;
    let width = ((gap - gripper.apex_gap_at_zero_width_m) / gripper.apex_gap_per_width)
        .clamp(LOW[0], HIGH[0]);
    let board_pt = |s: f64| x_ws * Point3::new(LINE_START[0] + s, LINE_START[1], 0.0);
    let q0 = InHandPose::default();
    let above = board_pt(0.0) + n_w * 0.05;
    let x_world_grasp = Pose3::from_parts((above.coords - rot * tip.coords).into(), rot);
    world.grasp(tool.clone(), x_world_grasp, width, q0)?;
    world.press_onto_surface(1.5, 0.003, 0.001, 12)?;
    // The rigid-grasp assumption: the in-hand pose at the start, for good.
    let q_assumed = world
        .ground_truth()
        .in_hand
        .ok_or_else(|| anyhow::anyhow!("{} dropped while pressing", tool.name))?
        .to_pose();
    let (mut failed, mut actions, mut max_tilt, mut force_sum, mut inked) = (0, 0, 0.0f64, 0.0, 0);
    let ink_before = |w: &World| w.ink_mask().map_or(0, |m| m.count());
    for _ in 0..MAX_ACTIONS {
        let x_wg = world.x_world_grasp();
        let tip_assumed = x_wg * q_assumed * tip;
        let s = x_ws.inverse_transform_point(&tip_assumed).x - LINE_START[0];
        if s >= LINE_LENGTH_M - END_TOLERANCE_M {
            break;
        }
        // The next goal at least `REACHED_M` ahead: a goal the assumed tip is within that of
        // counts as reached (the impedance lag keeps the measured pose a few micrometres
        // short of the command, and aiming at a goal that close stalls the controller).
        let s_next = ((((s + REACHED_M) / GOAL_SPACING_M).floor() + 1.0) * GOAL_SPACING_M)
            .min(LINE_LENGTH_M);
        let goal_tip = board_pt(s_next) - n_w * PRESS_DEPTH_M;
        let x_target_tool = Pose3::from_parts((goal_tip.coords - rot * tip.coords).into(), rot);
        let rel = x_wg.inverse() * (x_target_tool * q_assumed.inverse());
        let p = planar_from_pose(&rel);
        let a = [width, p.y_m, p.z_m, p.theta_rad];
        let a: [f64; 4] = std::array::from_fn(|i| a[i].clamp(LOW[i], HIGH[i]));
        let before = ink_before(&world);
        let r = world.execute(GripperAction::new(a[0], a[1], a[2], a[3]))?;
        actions += 1;
        failed += usize::from(r.failed);
        let gt = world.ground_truth();
        if gt.dropped {
            break;
        }
        inked += usize::from(ink_before(&world) > before);
        let tilt = gt.in_hand.map_or(0.0, |q| q.theta_rad.to_degrees());
        max_tilt = max_tilt.max(tilt.abs());
        force_sum += n_w.dot(&gt.env_force_world_n);
    }
    let gt = world.ground_truth();
    let tip_progress_m = gt.x_world_tool.map_or(f64::NAN, |x| {
        x_ws.inverse_transform_point(&(x * tip)).x - LINE_START[0]
    });
    // Coverage of the line's mask, as wide as the ink.
    let ink_w = tool.marker.map_or(0.0, |m| m.ink_width_m);
    let mask = world
        .ink_mask()
        .ok_or_else(|| anyhow::anyhow!("no board"))?;
    let (mut want, mut both) = (0usize, 0usize);
    for row in 0..mask.height_px {
        for col in 0..mask.width_px {
            let (x, y) = mask.pixel_centre_m(col, row);
            let t = (x - LINE_START[0]).clamp(0.0, LINE_LENGTH_M);
            let d = (x - LINE_START[0] - t).hypot(y - LINE_START[1]);
            if d <= (0.5 * ink_w).max(0.5 * mask.resolution_m) {
                want += 1;
                both += usize::from(mask.get(col, row));
            }
        }
    }
    Ok(Outcome {
        coverage: if want == 0 {
            0.0
        } else {
            both as f64 / want as f64
        },
        actions,
        failed,
        dropped: gt.dropped,
        tip_progress_m,
        max_tilt_deg: max_tilt,
        final_tilt_deg: gt.in_hand.map_or(f64::NAN, |q| q.theta_rad.to_degrees()),
        mean_force_n: force_sum / actions.max(1) as f64,
        inked_fraction_of_actions: inked as f64 / actions.max(1) as f64,
    })
}

fn main() -> anyhow::Result<()> {
    let only = std::env::args().nth(1);
    let catalogue = Catalogue::load_default()?;
    // The catalogue's markers, plus the code-built marker of the benches (analytic shapes: a
    // cylinder body and a capsule tip).
    let mut tools = catalogue.tools().to_vec();
    tools.push(
        membrane_scene::ToolBuilder::marker("builder_marker", 0.13, 0.007, 0.01)
            .mass_kg(0.015)
            .build()?,
    );
    println!(
        "| marker | coverage | actions | failed | dropped | tip progress | max tilt | final tilt | mean force | actions inking |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut sum = 0.0;
    let mut n = 0;
    for tool in &tools {
        if tool.kind != ToolKind::Marker || only.as_ref().is_some_and(|o| *o != tool.name) {
            continue;
        }
        match episode(tool, 7) {
            Ok(o) => {
                println!(
                    "| {} | {:.2} | {} | {} | {} | {:.0} mm | {:.1} deg | {:.1} deg | {:.2} N | {:.2} |",
                    tool.name,
                    o.coverage,
                    o.actions,
                    o.failed,
                    o.dropped,
                    o.tip_progress_m * 1e3,
                    o.max_tilt_deg,
                    o.final_tilt_deg,
                    o.mean_force_n,
                    o.inked_fraction_of_actions
                );
                sum += o.coverage;
                n += 1;
            }
            Err(e) => println!("| {} | error: {e} |", tool.name),
        }
    }
    println!(
        "mean coverage {:.2} over {n} markers",
        sum / n.max(1) as f64
    );
    Ok(())
}
