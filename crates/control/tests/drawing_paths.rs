//! Drawing a path that is not a straight line on the simulated rig: the wrist yaws along a
//! curve, turns off the board at a corner and lifts the pen between strokes
//! (`membrane_tasks::drawing::DrawingTask::follow`), with the data collection's Jacobian
//! controller acting and the simulator's truth checking where the tip went.

use membrane_control::sim_rig::{SimLabeller, SimRig, build_rig};
use membrane_core::math::{Pose3, Vector3};
use membrane_core::{GripperAction, InHandPose};
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::{Catalogue, GripperModel, ToolModel};
use membrane_sim::Oracle;
use membrane_tasks::drawing::{DrawingEpisode, DrawingTask, FollowMove};
use membrane_tasks::path::{DrawingPath, Placement};
use membrane_tasks::task::{Task, estimate, surface_plane, task_state};

fn marker() -> ToolModel {
    Catalogue::load_default()
        .unwrap()
        .tool("hex_marker")
        .unwrap()
        .clone()
}

fn observer(tool: &ToolModel) -> ObservationModel {
    let settings = ObservationSettings::load_default().unwrap();
    ObservationModel::with_nominal_rest(
        tool,
        GripperModel::load_default().unwrap(),
        settings.config_for(&tool.name),
    )
    .unwrap()
}

fn rig(task: &DrawingTask, seed: u64) -> (SimRig, SimLabeller, Oracle) {
    build_rig(
        task.surface(),
        task.action_bounds(),
        &GripperModel::load_default().unwrap(),
        seed,
    )
    .unwrap()
}

/// One step of the drawn path: the move the wrist made after the action, the true tip on the
/// board after it (x, y, height), the marker's true tilt from the board's normal and the
/// episode after it.
struct Step {
    moved: Option<FollowMove>,
    tip_board_m: [f64; 3],
    tilt_rad: f64,
    episode: DrawingEpisode,
    heading_rad: f64,
}

/// Draws `path` with `tool` for at most `actions` Jacobian actions (each followed by
/// [`DrawingTask::follow`]), stopping where the task ends the episode.
fn draw(path: DrawingPath, tool: &ToolModel, actions: usize, seed: u64) -> (Vec<Step>, Oracle) {
    let task = DrawingTask::load_default()
        .unwrap()
        .with_path(path)
        .unwrap();
    let (mut rig, _, oracle) = rig(&task, seed);
    let obs_model = observer(tool);
    let plane = surface_plane(task.surface()).unwrap();
    let (mut ep, mut obs, mut est) = task.start(&mut rig, tool, &obs_model, seed).unwrap();
    let tip_tool = DrawingTask::tip(tool).unwrap();
    let board = task.surface().x_world_surface;
    let mut out = Vec::new();
    for k in 0..actions {
        let a = translate_tip(
            &task,
            &ep,
            &obs.state.x_world_grasp,
            &est.x_grasp_tool,
            &obs,
        );
        rig.execute(a).unwrap();
        obs = rig.observe().unwrap();
        est = estimate(
            &obs_model,
            &obs,
            &plane,
            Some(&est.x_grasp_tool),
            seed + k as u64,
        )
        .unwrap();
        let end = task.update(&mut ep, &obs, Some(&task_state(&obs, &est)), k + 1);
        let moved = if end.is_none() {
            match task
                .follow(&mut ep, &mut rig, tool, &obs_model, &obs, &est, seed)
                .unwrap()
            {
                Some((m, o, e)) => {
                    obs = o;
                    est = e;
                    Some(m)
                }
                None => None,
            }
        } else {
            None
        };
        let gt = oracle.ground_truth().unwrap();
        let x_world_tool = gt.x_world_tool.unwrap();
        let tip = board.inverse_transform_point(&(x_world_tool * tip_tool));
        // The marker's axis (the tool's z, tip ahead) against the board's inward normal.
        let axis = x_world_tool.rotation * Vector3::z();
        let tilt_rad = axis
            .dot(&-task.surface().normal_world)
            .clamp(-1.0, 1.0)
            .acos();
        out.push(Step {
            moved,
            tip_board_m: [tip.x, tip.y, tip.z],
            tilt_rad,
            episode: ep.clone(),
            heading_rad: task.heading_of(&obs.state.x_world_grasp),
        });
        if end.is_some() {
            break;
        }
    }
    (out, oracle)
}

/// The test's controller: the translation (no turn) that brings the estimated tip to the
/// episode's next goal 1 mm into the board, inside the action bounds, the width kept.
fn translate_tip(
    task: &DrawingTask,
    ep: &DrawingEpisode,
    x_world_grasp: &Pose3,
    x_grasp_tool: &Pose3,
    obs: &membrane_tasks::rig::Observed,
) -> GripperAction {
    // The next goal, or the one after where the tip is within half a spacing of it (as the
    // wrist's pursuit does): a tip that stops just short of a goal must not stall on it.
    let mut s = task.next_goal_arc(ep);
    if s - ep.progress_m < 0.005 {
        s = (s + 0.01).min(task.stop_arc(ep));
    }
    let goal = task.goal_pose(ep, s, 0.001) * ep.tip_tool;
    let tip = x_world_grasp * x_grasp_tool * ep.tip_tool;
    let d = x_world_grasp.rotation.inverse() * (goal - tip);
    let (dy, dz, _) = membrane_core::robot_model::action_for_motion(
        x_world_grasp,
        &InHandPose::new(d.y, d.z, 0.0),
    );
    task.action_bounds()
        .clamp(GripperAction::new(obs.state.grasp_width_m, dy, dz, 0.0))
        .get()
}

fn builtin(name: &str) -> DrawingPath {
    DrawingTask::load_default()
        .unwrap()
        .builtin_path(name)
        .unwrap()
}

#[test]
fn the_wrist_yaws_along_a_circle_and_the_tip_stays_on_it() {
    let circle = builtin("circle");
    let r = membrane_tasks::path::CIRCLE_RADIUS_M;
    let (steps, _) = draw(circle, &marker(), 15, 3);
    assert_eq!(steps.len(), 15, "the episode ended early");
    let yaws = steps
        .iter()
        .filter(|s| matches!(s.moved, Some(FollowMove::Yaw(_))))
        .count();
    assert!(yaws >= 8, "{yaws} yaws in 15 actions");
    for (k, s) in steps.iter().enumerate() {
        let [x, y, _] = s.tip_board_m;
        let off = x.hypot(y) - r;
        assert!(
            off.abs() < 0.002,
            "step {k}: the true tip is {off} m off the circle"
        );
        // The grasp plane along the circle's tangent at the tip (counter-clockwise).
        let tangent = y.atan2(x) + 0.5 * std::f64::consts::PI;
        let err = membrane_core::math::wrap_angle(s.heading_rad - tangent);
        assert!(
            err.abs() < 12f64.to_radians(),
            "step {k}: heading {err} rad off the tangent"
        );
    }
    let turned = {
        let [x, y, _] = steps.last().unwrap().tip_board_m;
        membrane_core::math::wrap_angle(y.atan2(x) - std::f64::consts::PI)
    };
    assert!(
        turned > 25f64.to_radians(),
        "the tip went {turned} rad round the circle"
    );
}

/// `points` (SVG user units, millimetres) as one polyline path centred on the board.
fn polyline(points: &str) -> DrawingPath {
    let svg = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg"><polyline id="p" points="{points}"/></svg>"#
    );
    let placement = Placement::Millimetres {
        origin_board_m: [0.0, 0.0],
    };
    DrawingPath::from_svg(&svg, "corner.svg", placement).unwrap()
}

#[test]
fn the_wrist_turns_off_the_board_at_a_corner_and_draws_no_overrun() {
    // An L: 50 mm along +x, then 50 mm along the board's y (SVG y runs the other way).
    let path = polyline("0,0 50,0 50,50");
    let pts = path.strokes[0].points_board_m.clone();
    let side2 = (pts[2][1] - pts[1][1]).atan2(pts[2][0] - pts[1][0]);
    let side1 = (pts[1][1] - pts[0][1]).atan2(pts[1][0] - pts[0][0]);
    let (steps, oracle) = draw(path, &marker(), 30, 4);
    let corner = steps
        .iter()
        .position(|s| matches!(s.moved, Some(FollowMove::Corner(_))))
        .expect("no turn at the corner");
    let Some(FollowMove::Corner(yaw)) = steps[corner].moved else {
        unreachable!()
    };
    let want = membrane_core::math::wrap_angle(side2 - side1);
    assert!(
        (yaw - want).abs() < 10f64.to_radians(),
        "turned {yaw} rad at the corner, the path turns {want}"
    );
    // Up to the corner along the first side, then along the second.
    for s in &steps[..corner] {
        assert!(
            (s.tip_board_m[1] - pts[0][1]).abs() < 0.002,
            "{:?}",
            s.tip_board_m
        );
    }
    let after = &steps[corner + 1..];
    assert!(after.len() >= 2, "the episode ended at the corner");
    for s in after {
        assert!(
            (s.tip_board_m[0] - pts[1][0]).abs() < 0.003,
            "{:?}",
            s.tip_board_m
        );
    }
    let along = (after.last().unwrap().tip_board_m[1] - pts[1][1]).abs();
    assert!(along > 0.02, "went {along} m along the second side");
    // The turn is made in the air with the tip put back over the corner: no ink runs on
    // past it along the first side.
    let ink = oracle.ink_mask().unwrap().unwrap();
    let dir = [side1.cos(), side1.sin()];
    for past_m in [0.006, 0.012, 0.02] {
        let p = [pts[1][0] + past_m * dir[0], pts[1][1] + past_m * dir[1]];
        assert_eq!(
            ink.inked_at(p[0], p[1]),
            Some(false),
            "ink {past_m} m past the corner"
        );
    }
}

#[test]
fn the_pen_rises_between_strokes_and_draws_the_next() {
    // Two 40 mm strokes, the second 40 mm on and 40 mm aside (millimetres, centred).
    let svg = r#"<svg xmlns="http://www.w3.org/2000/svg">
        <line id="first" x1="0" y1="0" x2="40" y2="0"/>
        <line id="second" x1="80" y1="40" x2="120" y2="40"/>
    </svg>"#;
    let placement = Placement::Millimetres {
        origin_board_m: [0.0, 0.0],
    };
    let path = DrawingPath::from_svg(svg, "two.svg", placement).unwrap();
    let second_start = path.strokes[1].points_board_m[0];
    let first_end = *path.strokes[0].points_board_m.last().unwrap();
    let (steps, oracle) = draw(path, &marker(), 24, 5);
    let up = steps
        .iter()
        .position(|s| s.moved == Some(FollowMove::PenUp))
        .expect("no pen-up move");
    assert_eq!(steps[up].episode.stroke, 1);
    // Placed from the estimate, whose error along the marker (here up to 5 mm) the true tip
    // carries.
    let [x, y, _] = steps[up].tip_board_m;
    assert!(
        (x - second_start[0]).hypot(y - second_start[1]) < 0.006,
        "down at ({x}, {y}), the second stroke starts at {second_start:?}"
    );
    assert!(
        steps.last().unwrap().episode.progress_m > 0.02,
        "the second stroke was not drawn"
    );
    // The hand turned so that the marker came down perpendicular to the board, whatever
    // the drag had tilted it in the hand.
    let tilt_before = steps[up - 1].tilt_rad.to_degrees();
    let tilt_down = steps[up].tilt_rad.to_degrees();
    eprintln!("tilt before the pen-up {tilt_before:.1} deg, placed {tilt_down:.1} deg");
    assert!(tilt_down < 4.0, "placed {tilt_down} deg from the normal");
    // No ink on the board between the strokes (the pen-up move is off the board), neither
    // past the first stroke's end (the hand moved back over the tip before the lift) nor
    // before the second one's start (the marker came down upright and did not slide back
    // under the press).
    let ink = oracle.ink_mask().unwrap().unwrap();
    for past_m in [0.006, 0.012] {
        assert_eq!(
            ink.inked_at(first_end[0] + past_m, first_end[1]),
            Some(false),
            "ink {past_m} m past the first stroke's end"
        );
        assert_eq!(
            ink.inked_at(second_start[0] - past_m, second_start[1]),
            Some(false),
            "ink {past_m} m before the second stroke's start"
        );
    }
    for t in [0.2, 0.5, 0.8] {
        let p = Vector3::new(
            first_end[0] + t * (second_start[0] - first_end[0]),
            first_end[1] + t * (second_start[1] - first_end[1]),
            0.0,
        );
        assert_eq!(ink.inked_at(p.x, p.y), Some(false), "ink at {p:?}");
    }
}

#[test]
fn the_command_line_path_is_a_built_in_or_an_svg_placed_on_the_board() {
    use membrane_control::tools::resolve_path;
    assert_eq!(resolve_path("circle", None, None).unwrap().name, "circle");
    let err = resolve_path("spiral", None, None).unwrap_err().to_string();
    assert!(err.contains("spiral") && err.contains("circle"), "{err}");
    let err = resolve_path("square", Some("0,0"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--path-origin"), "{err}");
    let dir = std::env::temp_dir().join(format!("membrane-path-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("l.svg");
    std::fs::write(
        &file,
        r#"<svg xmlns="http://www.w3.org/2000/svg"><line x1="0" y1="0" x2="10" y2="0"/></svg>"#,
    )
    .unwrap();
    let spec = file.to_str().unwrap();
    // Fitted: 0.2 m long, centred on (0.1, -0.05).
    let p = resolve_path(spec, Some("0.1,-0.05"), Some(0.2)).unwrap();
    let pts = &p.strokes[0].points_board_m;
    assert!(
        (pts[0][0] - 0.0).abs() < 1e-9 && (pts[1][0] - 0.2).abs() < 1e-9,
        "{pts:?}"
    );
    assert!((pts[0][1] + 0.05).abs() < 1e-9, "{pts:?}");
    // In the SVG's millimetres: 10 mm.
    let p = resolve_path(spec, None, None).unwrap();
    assert!((p.length_m() - 0.01).abs() < 1e-9);
    for (origin, size) in [
        (Some("1,2,3"), None),
        (Some("x,0"), None),
        (None, Some(-1.0)),
    ] {
        assert!(
            resolve_path(spec, origin, size).is_err(),
            "{origin:?} {size:?}"
        );
    }
    // A path off the board is an error naming the element, before any episode.
    let task = DrawingTask::load_default().unwrap();
    let far = resolve_path(spec, Some("2,0"), Some(0.2)).unwrap();
    let err = task.with_path(far).unwrap_err().to_string();
    assert!(err.contains("<line") && err.contains("board"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
