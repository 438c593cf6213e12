//! Diagnostic: replays the actions of a `membrane run --task drawing` output (its step lines,
//! read from stdin) on the simulated world after the drawing start protocol (fed at
//! `FEED_WIDTH_MM`, in-hand pose 0, placed 3 mm above the line's start, pressed to 1.5 N), and
//! prints the simulator's truth per step: the width, the in-hand pose, the wrist's turn, the
//! tip's height and the tool's lowest point above the board, the hand's lowest corner, the
//! forces of the board on the tool and on the hand, where the board touches the tool (tool
//! frame), the grip, the slip flags, the wrist's force change along the board normal (true
//! and as the compensated sensor reads it). docs/control.md (the jumbo marker) used it.
//!
//! `membrane run --task drawing --tool TOOL --seed S | cargo run --release -p membrane-sim
//! --example replay_drawing -- TOOL FEED_WIDTH_MM`
//!
//! Variations, by environment variable: `REPLAY_WIDTH_MM` holds the width; `REPLAY_FORCE_N`
//! moves 10 mm forward per action and servoes the press to hold the board's force on the tool
//! at that value; `REPLAY_TILT_GAIN` turns the wrist by that fraction of the tool's tilt from
//! the board normal (within 5 deg per action); `REPLAY_Z_MM` feeds the tool that far along
//! the grasp frame's z.
use std::io::BufRead;

use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3};
use membrane_core::{GripperAction, InHandPose};
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::{InkedSurface, SimConfig, World};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let name = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "jumbo_marker".into());
    let feed_w: f64 = args.get(2).map_or(Ok(14.2857), |s| s.parse())? * 1e-3;
    let cat = Catalogue::load_default()?;
    let tool = cat
        .tools()
        .iter()
        .find(|t| t.name == name)
        .ok_or_else(|| anyhow::anyhow!("no tool {name}"))?
        .clone();
    let tip = tool
        .marker
        .ok_or_else(|| anyhow::anyhow!("no tip"))?
        .tip_tool;
    let gripper = GripperModel::load_default()?;
    let (a, b) = (
        gripper.bubble.semi_axis_long_m,
        gripper.bubble.semi_axis_short_m,
    );
    let mut world = World::new(SimConfig::soft_bubble()?, gripper.clone(), 1)?;
    let board = InkedSurface::load("whiteboard")?;
    let x_ws = *board.x_world_surface();
    world.set_surface(Some(board));
    let n_w = x_ws.rotation * Vector3::z();
    let y = x_ws.rotation * Vector3::x();
    let z = -n_w;
    let rot = UnitQuat::from_matrix(&Matrix3::from_columns(&[y.cross(&z), y, z]));
    let start = x_ws * Point3::new(-0.3, 0.0, 0.0);
    let above = start + n_w * 0.05;
    let x_world_grasp = Pose3::from_parts((above.coords - rot * tip.coords).into(), rot);
    let z0: f64 = std::env::var("REPLAY_Z_MM")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let x_world_grasp = x_world_grasp * Pose3::translation(0.0, 0.0, -z0 * 1e-3);
    world.grasp(
        tool.clone(),
        x_world_grasp,
        feed_w,
        InHandPose::new(0.0, z0 * 1e-3, 0.0),
    )?;
    let wrist_world = |w: &World| {
        let x_wft = w.x_world_grasp() * w.gripper().x_grasp_ft;
        x_wft.rotation * w.true_wrench().force_n
    };
    world.execute(GripperAction::new(feed_w, 0.0, 0.0, 0.0))?;
    let f_bias = wrist_world(&world);
    world.bias_ft();
    let payload = gripper.payload();
    let g_bias = payload.gravity_wrench_ft(&world.x_world_grasp());
    world.press_onto_surface(1.5, 0.003, 0.001, 12)?;
    let report = |world: &mut World, k: i64, w: f64| {
        let wrist_n = n_w.dot(&(wrist_world(world) - f_bias));
        let xg_now = world.x_world_grasp();
        let raw = world.read_ft().wrench;
        let comp = raw - (payload.gravity_wrench_ft(&xg_now) - g_bias);
        let meas_n = n_w.dot(&((xg_now * gripper.x_grasp_ft).rotation * comp.force_n));
        let gt = world.ground_truth();
        let Some(q) = gt.in_hand else {
            println!("{k}: dropped");
            return;
        };
        let x_wt = gt.x_world_tool.unwrap_or_else(Pose3::identity);
        let h = |p: &Point3| n_w.dot(&(p.coords - x_ws.translation.vector));
        let tip_h = h(&(x_wt * tip));
        let xg = gt.x_world_grasp;
        let hand_low = [(-b, a), (b, a), (-b, -a), (b, -a)]
            .iter()
            .map(|&(py, pz)| h(&(xg * Point3::new(0.0, py, pz))))
            .fold(f64::INFINITY, f64::min);
        let lowest_tool = tool.points_tool.iter().map(|p| (h(&(x_wt * p)), *p)).fold(
            (f64::INFINITY, Point3::origin()),
            |m, x| {
                if x.0 < m.0 { x } else { m }
            },
        );
        let c = gt
            .env_contact_world
            .map(|p| x_wt.inverse_transform_point(&p));
        let zg = xg.rotation * Vector3::z();
        let wrist_tilt = (-y.dot(&zg)).atan2(zg.dot(&-n_w)).to_degrees();
        println!(
            "{k:3} w {:5.1} q y {:6.1} z {:6.1} th {:6.1} | wrist tilt {:5.1} | tip h {:5.2} low tool {:5.2} at ({:5.1} {:5.1} {:5.1}) hand low {:6.2} mm | F tool n {:6.2} t {:6.2} hand n {:6.2} t {:6.2} | contact tool {} | grip {:5.2} {:5.2} slip t{} r{} env{} | wrist n {:6.2} meas {:6.2}",
            w * 1e3,
            q.y_m * 1e3,
            q.z_m * 1e3,
            q.theta_rad.to_degrees(),
            wrist_tilt,
            tip_h * 1e3,
            lowest_tool.0 * 1e3,
            lowest_tool.1.x * 1e3,
            lowest_tool.1.y * 1e3,
            lowest_tool.1.z * 1e3,
            hand_low * 1e3,
            n_w.dot(&gt.env_force_world_n),
            y.dot(&gt.env_force_world_n),
            n_w.dot(&gt.hand_env_force_world_n),
            y.dot(&gt.hand_env_force_world_n),
            c.map_or("-".to_string(), |c| format!(
                "({:5.1} {:5.1} {:5.1})",
                c.x * 1e3,
                c.y * 1e3,
                c.z * 1e3
            )),
            gt.grip_n[0],
            gt.grip_n[1],
            u8::from(gt.slip_translation),
            u8::from(gt.slip_rotation),
            u8::from(gt.env_sliding),
            wrist_n,
            meas_n,
        );
    };
    report(&mut world, -1, feed_w);
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        if !line.starts_with("step") {
            continue;
        }
        let k: i64 = line.split_whitespace().nth(1).unwrap_or("0").parse()?;
        let Some(i) = line.find(" a [") else { continue };
        let rest = &line[i + 4..];
        let end = rest.find(']').unwrap_or(rest.len());
        let nums: Vec<f64> = rest[..end]
            .split_whitespace()
            .filter_map(|s| s.parse().ok())
            .collect();
        if nums.len() < 4 {
            continue;
        }
        let w_cmd = std::env::var("REPLAY_WIDTH_MM")
            .ok()
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(nums[0]);
        // REPLAY_TILT_GAIN: the wrist turns against the tool's world tilt (in the grasp
        // plane) by this fraction of it per action, within 5 deg.
        let dphi = match std::env::var("REPLAY_TILT_GAIN")
            .ok()
            .and_then(|v| v.parse::<f64>().ok())
        {
            Some(g) => {
                let gt = world.ground_truth();
                let xt = gt.x_world_tool.unwrap_or_else(Pose3::identity);
                // Tool axis in the grasp frame, angle from the board's inward normal about grasp x.
                let axis_g = gt.x_world_grasp.rotation.inverse() * (xt.rotation * Vector3::z());
                let down_g = gt.x_world_grasp.rotation.inverse() * (-n_w);
                let tilt = (down_g.y * axis_g.z - down_g.z * axis_g.y).atan2(down_g.dot(&axis_g));
                (g * tilt).clamp(-5f64.to_radians(), 5f64.to_radians())
            }
            None => nums[3].to_radians(),
        };
        // REPLAY_FORCE_N: dy 10 mm, dz holds the true tool force at this value.
        let (dy, dz) = match std::env::var("REPLAY_FORCE_N")
            .ok()
            .and_then(|v| v.parse::<f64>().ok())
        {
            Some(f) => {
                let now = n_w.dot(&world.ground_truth().env_force_world_n);
                (0.010, (0.0005 * (f - now)).clamp(-0.005, 0.005))
            }
            None => (nums[1] * 1e-3, nums[2] * 1e-3),
        };
        let act = GripperAction::new(w_cmd * 1e-3, dy, dz, dphi);
        world.execute(act)?;
        report(&mut world, k, w_cmd * 1e-3);
    }
    Ok(())
}
