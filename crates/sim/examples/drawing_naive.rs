//! How hard the 0.6 m evaluation line is for a controller that assumes a rigid grasp: every
//! marker of the catalogue, the paper's drawing action space and start protocol (the values of
//! `assets/config/tasks/drawing.toml`), coverage of the line's ink mask.
//!
//! `cargo run --release -p membrane-sim --example drawing_naive [MARKER]`
//!
//! Per marker, with the values of `drawing.toml` (at the time of writing): fed with each
//! membrane squeezed `start.squeeze_m` (8 mm; width clamped to the action bounds, 10-40 mm),
//! perpendicular to the board, tip `start.gap_m` (3 mm) above the line's start, pressed until
//! the board pushes back with `start.press_force_n` (1.5 N). Each action then aims the tip at
//! the next goal (every `line.goal_spacing_m` along the line, `collect.press_depth_m` into the
//! board, at least 1 mm ahead of the assumed tip), assuming the tool stays at the in-hand pose
//! it had at the start; the action is clamped to the bounds, the width kept. The episode ends
//! when the assumed tip reaches the line's end (within `line.end_tolerance_m`), after
//! `episode.max_actions` actions or when the marker drops. Coverage: the fraction of the
//! line's ink-wide mask (at least one pixel wide, as the simulator's ink) that was inked (the
//! paper's score). `MARKER` picks one marker (`builder_marker` is the code-built one of the
//! benches).
use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3, planar_from_pose};
use membrane_core::{GripperAction, InHandPose};
use membrane_scene::{Catalogue, GripperModel, ToolKind};
use membrane_sim::geometry::support_point;
use membrane_sim::{InkedSurface, SimConfig, World};

const REACHED_M: f64 = 0.001;

/// The drawing protocol, read from `assets/config/tasks/drawing.toml` (the task's own file:
/// the start protocol and the action space are the evaluation's).
struct Protocol {
    line_start: [f64; 2],
    line_length_m: f64,
    goal_spacing_m: f64,
    end_tolerance_m: f64,
    press_depth_m: f64,
    squeeze_m: f64,
    gap_m: f64,
    press_force_n: f64,
    press_step_m: f64,
    press_max_steps: usize,
    max_actions: usize,
    low: [f64; 4],
    high: [f64; 4],
}

impl Protocol {
    fn load() -> anyhow::Result<Self> {
        let path = membrane_scene::assets_dir().join("config/tasks/drawing.toml");
        let v: toml::Value = toml::from_str(&std::fs::read_to_string(&path)?)?;
        let f = |table: &str, key: &str| -> anyhow::Result<f64> {
            v.get(table)
                .and_then(|t| t.get(key))
                .and_then(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                .ok_or_else(|| anyhow::anyhow!("{}: no number {table}.{key}", path.display()))
        };
        let bound = |side: &str| -> anyhow::Result<[f64; 4]> {
            let t = v
                .get("action_bounds")
                .and_then(|b| b.get(side))
                .ok_or_else(|| anyhow::anyhow!("{}: no action_bounds.{side}", path.display()))?;
            let g = |k: &str| {
                t.get(k).and_then(toml::Value::as_float).ok_or_else(|| {
                    anyhow::anyhow!("{}: no action_bounds.{side}.{k}", path.display())
                })
            };
            Ok([g("grasp_width_m")?, g("dy_m")?, g("dz_m")?, g("dphi_rad")?])
        };
        let start = v
            .get("line")
            .and_then(|l| l.get("start_board_m"))
            .and_then(toml::Value::as_array)
            .and_then(|a| Some([a.first()?.as_float()?, a.get(1)?.as_float()?]))
            .ok_or_else(|| anyhow::anyhow!("{}: no line.start_board_m", path.display()))?;
        if f("line", "angle_rad")? != 0.0 {
            anyhow::bail!(
                "{}: the example draws along the board's x only",
                path.display()
            );
        }
        Ok(Self {
            line_start: start,
            line_length_m: f("line", "length_m")?,
            goal_spacing_m: f("line", "goal_spacing_m")?,
            end_tolerance_m: f("line", "end_tolerance_m")?,
            press_depth_m: f("collect", "press_depth_m")?,
            squeeze_m: f("start", "squeeze_m")?,
            gap_m: f("start", "gap_m")?,
            press_force_n: f("start", "press_force_n")?,
            press_step_m: f("start", "press_step_m")?,
            press_max_steps: f("start", "press_max_steps")? as usize,
            max_actions: f("episode", "max_actions")? as usize,
            low: bound("low")?,
            high: bound("high")?,
        })
    }
}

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

fn episode(tool: &membrane_scene::ToolModel, pr: &Protocol, seed: u64) -> anyhow::Result<Outcome> {
    let gripper = GripperModel::load_default()?;
    let mut world = World::new(SimConfig::soft_bubble()?, gripper.clone(), seed)?;
    let board = InkedSurface::load("whiteboard")?;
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
    let gap = 2.0 * radius - 2.0 * pr.squeeze_m;
    let width = gripper
        .width_for_apex_gap_m(gap)
        .ok_or_else(|| anyhow::anyhow!("the gripper's apex gap does not change with the width"))?
        .clamp(pr.low[0], pr.high[0]);
    let board_pt = |s: f64| x_ws * Point3::new(pr.line_start[0] + s, pr.line_start[1], 0.0);
    let q0 = InHandPose::default();
    let above = board_pt(0.0) + n_w * 0.05;
    let x_world_grasp = Pose3::from_parts((above.coords - rot * tip.coords).into(), rot);
    world.grasp(tool.clone(), x_world_grasp, width, q0)?;
    world.press_onto_surface(
        pr.press_force_n,
        pr.gap_m,
        pr.press_step_m,
        pr.press_max_steps,
    )?;
    // The rigid-grasp assumption: the in-hand pose at the start, for good.
    let q_assumed = world
        .ground_truth()
        .in_hand
        .ok_or_else(|| anyhow::anyhow!("{} dropped while pressing", tool.name))?
        .to_pose();
    let (mut failed, mut actions, mut max_tilt, mut force_sum, mut inked) = (0, 0, 0.0f64, 0.0, 0);
    let ink_before = |w: &World| w.ink_mask().map_or(0, |m| m.count());
    for _ in 0..pr.max_actions {
        let x_wg = world.x_world_grasp();
        let tip_assumed = x_wg * q_assumed * tip;
        let s = x_ws.inverse_transform_point(&tip_assumed).x - pr.line_start[0];
        if s >= pr.line_length_m - pr.end_tolerance_m {
            break;
        }
        // The next goal at least `REACHED_M` ahead: a goal the assumed tip is within that of
        // counts as reached (the impedance lag keeps the measured pose a few micrometres
        // short of the command, and aiming at a goal that close stalls the controller).
        let h = pr.goal_spacing_m;
        let s_next = ((((s + REACHED_M) / h).floor() + 1.0) * h).min(pr.line_length_m);
        let goal_tip = board_pt(s_next) - n_w * pr.press_depth_m;
        let x_target_tool = Pose3::from_parts((goal_tip.coords - rot * tip.coords).into(), rot);
        let rel = x_wg.inverse() * (x_target_tool * q_assumed.inverse());
        let p = planar_from_pose(&rel);
        let a = [width, p.y_m, p.z_m, p.theta_rad];
        let a: [f64; 4] = std::array::from_fn(|i| a[i].clamp(pr.low[i], pr.high[i]));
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
        x_ws.inverse_transform_point(&(x * tip)).x - pr.line_start[0]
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
            let t = (x - pr.line_start[0]).clamp(0.0, pr.line_length_m);
            let d = (x - pr.line_start[0] - t).hypot(y - pr.line_start[1]);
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

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// Only the marker of this name (default: every marker).
    only: Option<String>,
}

fn main() -> anyhow::Result<()> {
    let only = <Args as clap::Parser>::parse().only;
    let catalogue = Catalogue::load_default()?;
    let protocol = Protocol::load()?;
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
        match episode(tool, &protocol, 7) {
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
