//! The cost on known poses, both scores on crafted masks and angles, config errors.

use membrane_core::Wrench;
use membrane_core::math::{Point3, Pose3, Vector3, planar_pose};
use membrane_scene::Catalogue;
use membrane_tasks::config::{CostWeights, DrawingConfig, PivotingConfig, tasks_config_dir};
use membrane_tasks::cost::{Goal, PoseFrame, TaskCost, TaskState, object_pose_loss_points};
use membrane_tasks::drawing::DrawingTask;
use membrane_tasks::score::{BoardMask, drawing_score, pivoting_score_deg};
use std::path::Path;

fn rod_points() -> Vec<Point3> {
    // A 0.1 m rod along the tool z axis, 11 points.
    (0..=10)
        .map(|i| Point3::new(0.0, 0.0, -0.05 + 0.01 * i as f64))
        .collect()
}

fn weights() -> CostWeights {
    CostWeights {
        pose_weight: 1.0,
        wrench_weight: 1e-4,
    }
}

#[test]
fn cost_on_known_poses() {
    let pts = rod_points();
    let cost = TaskCost::new(weights(), &pts, &Pose3::identity()).unwrap();
    let goal = Goal {
        frame: PoseFrame::Grasp,
        x_frame_tool: Pose3::identity(),
        force_world_n: Vector3::zeros(),
    };
    let g = cost.prepare(&goal);
    let state = |x: Pose3, f: Vector3| TaskState {
        x_grasp_tool: x,
        wrench_ft: Wrench::new(f, Vector3::zeros()),
        x_world_grasp: Pose3::identity(),
    };
    // Equal poses, zero wrench: 0.
    assert_eq!(
        cost.cost(&g, &state(Pose3::identity(), Vector3::zeros())),
        0.0
    );
    // A 3 mm shift moves every point 3 mm: 9e-6 m^2.
    let c = cost.cost(
        &g,
        &state(Pose3::translation(0.0, 0.003, 0.0), Vector3::zeros()),
    );
    assert!((c - 9e-6).abs() < 1e-15, "{c}");
    // A rotation by 90 deg about x: point at z moves by sqrt(2) |z|; mean of 2 z^2.
    let q = planar_pose(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    let expect = pts.iter().map(|p| 2.0 * p.z * p.z).sum::<f64>() / pts.len() as f64;
    let c = cost.cost(&g, &state(q, Vector3::zeros()));
    assert!((c - expect).abs() < 1e-12, "{c} vs {expect}");
    // Wrench term: 6 N along x against a zero goal is MSE 36/6 = 6, times 1e-4.
    let c = cost.cost(&g, &state(Pose3::identity(), Vector3::new(6.0, 0.0, 0.0)));
    assert!((c - 6e-4).abs() < 1e-15, "{c}");
}

#[test]
fn moment_form_equals_the_point_sum() {
    let tools = Catalogue::load_default().unwrap();
    let tool = tools.tool("hex_marker").unwrap();
    let cost = TaskCost::new(weights(), &tool.points_tool, &Pose3::identity()).unwrap();
    let a = Pose3::new(
        Vector3::new(0.01, -0.02, 0.03),
        Vector3::new(0.1, 0.4, -0.2),
    );
    let b = Pose3::new(
        Vector3::new(-0.004, 0.0, 0.012),
        Vector3::new(-0.3, 0.0, 0.25),
    );
    let direct = object_pose_loss_points(&tool.points_tool, &a, &b);
    let moments = cost.loss().between(&a, &b);
    assert!(
        (direct - moments).abs() < 1e-12 * direct.max(1.0),
        "{direct} vs {moments}"
    );
}

#[test]
fn batched_cost_matches_single_and_world_frame_goals() {
    let pts = rod_points();
    let x_grasp_ft = Pose3::new(Vector3::new(0.0, 0.0, -0.1), Vector3::new(0.0, 0.0, 0.3));
    let cost = TaskCost::new(weights(), &pts, &x_grasp_ft).unwrap();
    let goals: Vec<_> = (0..3)
        .map(|t| {
            cost.prepare(&Goal {
                frame: PoseFrame::World,
                x_frame_tool: Pose3::translation(0.01 * t as f64, 0.0, 0.1),
                force_world_n: Vector3::new(0.0, 0.0, 2.0),
            })
        })
        .collect();
    let (k, t) = (4, 3);
    let grasp: Vec<Pose3> = (0..k * t)
        .map(|i| {
            Pose3::new(
                Vector3::new(0.001 * i as f64, 0.0, 0.1),
                Vector3::x() * 0.01 * i as f64,
            )
        })
        .collect();
    let tool: Vec<Pose3> = (0..k * t)
        .map(|i| planar_pose(0.0, 0.002 * i as f64, 0.0))
        .collect();
    let wrench: Vec<[f64; 6]> = (0..k * t)
        .map(|i| [0.0, 0.0, i as f64, 0.0, 0.1, 0.0])
        .collect();
    let mut out = vec![0.0; k * t];
    cost.cost_batch(&goals, &grasp, &tool, &wrench, &mut out)
        .unwrap();
    for i in 0..k * t {
        let w = wrench[i];
        let s = TaskState {
            x_grasp_tool: tool[i],
            wrench_ft: Wrench::new(
                Vector3::new(w[0], w[1], w[2]),
                Vector3::new(w[3], w[4], w[5]),
            ),
            x_world_grasp: grasp[i],
        };
        let single = cost.cost(&goals[i % t], &s);
        assert!((single - out[i]).abs() < 1e-15);
    }
    // The tool exactly at the goal (world frame), the wrist measuring the goal force: 0.
    let goal_pose = Pose3::translation(0.0, 0.0, 0.1);
    let x_world_grasp = Pose3::new(Vector3::new(0.0, 0.05, 0.2), Vector3::x() * 0.4);
    let x_grasp_tool = x_world_grasp.inverse() * goal_pose;
    let f_ft = (x_world_grasp * x_grasp_ft).rotation.inverse() * Vector3::new(0.0, 0.0, 2.0);
    let s = TaskState {
        x_grasp_tool,
        wrench_ft: Wrench::new(f_ft, Vector3::zeros()),
        x_world_grasp,
    };
    let c = cost.cost(
        &cost.prepare(&Goal {
            frame: PoseFrame::World,
            x_frame_tool: goal_pose,
            force_world_n: Vector3::new(0.0, 0.0, 2.0),
        }),
        &s,
    );
    assert!(c.abs() < 1e-20, "{c}");
    // Sizes are checked.
    assert!(
        cost.cost_batch(&goals, &grasp[1..], &tool, &wrench, &mut out)
            .is_err()
    );
}

#[test]
fn drawing_scores_on_crafted_masks() {
    let task = DrawingTask::load_default().unwrap();
    let line = task.evaluation_line();
    let ink = 0.003;
    let goal = task.desired_mask(&line, ink, 0.001).unwrap();
    assert_eq!((goal.width_px, goal.height_px), (860, 560));
    // 0.6 m x 3 mm, round ends: 1800 mm^2, but the line runs along a pixel boundary of the
    // 1 px/mm grid, so the pixel centres at +-0.5 and +-1.5 mm lie within half the ink width
    // (the outer ones exactly on the edge, counted in by the stroke's 1 nm of slack, as the
    // simulator's ink does): 4 rows, 2400 px plus the ends.
    assert!((2395..2500).contains(&goal.count()), "{}", goal.count());
    // A line thinner than a pixel still sets the pixels it runs over (here the two rows it
    // separates), as the simulator's ink does: a 0.8 mm marker can be scored.
    let thin = task.desired_mask(&line, 0.0008, 0.001).unwrap();
    assert!((1195..1250).contains(&thin.count()), "{}", thin.count());
    let empty = BoardMask::empty([0.86, 0.56], 0.001).unwrap();
    let s = drawing_score(&empty, &goal).unwrap();
    assert_eq!((s.coverage, s.precision), (0.0, 0.0));
    let s = drawing_score(&goal, &goal).unwrap();
    assert_eq!((s.coverage, s.precision), (1.0, 1.0));
    // Offset across the line by more than the ink width: no overlap.
    let mut off = empty.clone();
    let d = 1.5 * ink;
    off.stroke([line.start_board_m[0], d], [line.end()[0], d], ink);
    let s = drawing_score(&off, &goal).unwrap();
    assert_eq!((s.coverage, s.precision), (0.0, 0.0));
    // Half the line drawn: coverage about 0.5, all ink on the line.
    let mut half = empty.clone();
    half.stroke(line.start_board_m, line.point(0.3), ink);
    let s = drawing_score(&half, &goal).unwrap();
    assert!((s.coverage - 0.5).abs() < 0.01, "{s:?}");
    assert_eq!(s.precision, 1.0);
    // The whole line plus a parallel stroke elsewhere: coverage 1, precision the line's share
    // of all ink (the stroke's own pixel count depends on how it meets the pixel grid).
    let mut extra = goal.clone();
    extra.stroke([line.start_board_m[0], 0.1], [line.end()[0], 0.1], ink);
    let mut elsewhere = empty.clone();
    elsewhere.stroke([line.start_board_m[0], 0.1], [line.end()[0], 0.1], ink);
    let s = drawing_score(&extra, &goal).unwrap();
    assert_eq!(s.coverage, 1.0);
    let share = goal.count() as f64 / (goal.count() + elsewhere.count()) as f64;
    assert!((s.precision - share).abs() < 1e-12, "{s:?}");
    assert!(s.precision < 0.6, "{s:?}");
    println!(
        "drawing scores: empty 0/0, perfect 1/1, offset 0/0, half {:.3}/1, extra 1/{:.3}",
        drawing_score(&half, &goal).unwrap().coverage,
        s.precision
    );
    // Different sizes are refused.
    assert!(drawing_score(&BoardMask::empty([0.5, 0.5], 0.001).unwrap(), &goal).is_err());
}

#[test]
fn pivoting_scores_on_crafted_angles() {
    let d = f64::to_radians;
    assert!((pivoting_score_deg(d(30.0), d(30.0))).abs() < 1e-12);
    assert!((pivoting_score_deg(d(30.0), d(26.0)) - 4.0).abs() < 1e-9);
    assert!((pivoting_score_deg(d(-150.0), d(45.0)) - 165.0).abs() < 1e-9);
    // Wrapped: 170 and -170 are 20 deg apart.
    assert!((pivoting_score_deg(d(170.0), d(-170.0)) - 20.0).abs() < 1e-9);
    assert!((pivoting_score_deg(d(90.0), d(-90.0)) - 180.0).abs() < 1e-9);
}

#[test]
fn shipped_configs_load_and_unknown_keys_name_file_and_key() {
    DrawingConfig::load_default().unwrap();
    PivotingConfig::load_default().unwrap();
    let path = tasks_config_dir().join("drawing.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = text.replace("goal_spacing_m", "goal_spaceing_m");
    let err = DrawingConfig::from_toml_str(&bad, &path)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("drawing.toml") && err.contains("goal_spaceing_m"),
        "{err}"
    );
    let bad = format!("{text}\n[extra]\nfoo = 1\n");
    let err = DrawingConfig::from_toml_str(&bad, &path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("extra"), "{err}");
    let bad = text.replace("length_m = 0.6", "length_m = -0.6");
    let err = DrawingConfig::from_toml_str(&bad, &path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("line.length_m"), "{err}");
    let p = Path::new("pivoting.toml");
    let text = std::fs::read_to_string(tasks_config_dir().join("pivoting.toml")).unwrap();
    let bad = text.replace("max_actions", "max_action");
    let err = PivotingConfig::from_toml_str(&bad, p)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("pivoting.toml") && err.contains("max_action"),
        "{err}"
    );
}

#[test]
fn the_grip_floor_raises_the_width_to_the_squeeze_and_never_leaves_the_bounds() {
    use membrane_tasks::config::{GripConfig, width_for_squeeze_m};
    let gripper = membrane_scene::GripperModel::load_default().unwrap();
    let drawing = DrawingConfig::load_default().unwrap();
    let bounds = drawing.action_bounds;
    let floor = GripConfig {
        min_squeeze_m: 0.010,
    };
    // A 9 mm marker: 10 mm of squeeze lies inside the range, and the width that gives it is
    // the new low bound (this gripper closes as the width grows).
    let w = width_for_squeeze_m(0.009, &gripper, 0.010).unwrap();
    assert!(w > bounds.low().grasp_width_m && w < bounds.high().grasp_width_m);
    let b = floor.planning_bounds(&bounds, 0.009, &gripper).unwrap();
    assert!((b.low().grasp_width_m - w).abs() < 1e-12);
    assert_eq!(b.high(), bounds.high());
    assert_eq!(
        (b.low().dy_m, b.low().dz_m, b.low().dphi_rad),
        (bounds.low().dy_m, bounds.low().dz_m, bounds.low().dphi_rad)
    );
    // The apex gap at that width is the tool's diameter less twice the squeeze.
    let gap = gripper.apex_gap_m(w);
    assert!((gap - (0.018 - 0.020)).abs() < 1e-12, "gap {gap}");
    // A thin tool cannot reach the floor inside the range: pinned at the tightest width.
    let thin = floor.planning_bounds(&bounds, 0.002, &gripper).unwrap();
    assert_eq!(thin.low().grasp_width_m, bounds.high().grasp_width_m);
    assert_eq!(thin.high().grasp_width_m, bounds.high().grasp_width_m);
    // No floor: the task's bounds.
    let none = GripConfig { min_squeeze_m: 0.0 };
    assert_eq!(
        none.planning_bounds(&bounds, 0.009, &gripper).unwrap(),
        bounds
    );
    // The shipped pivoting task plans within the widths its data hold: the planner's floor is
    // collection's, so any tool gets the same width range from both.
    let pivoting = PivotingConfig::load_default().unwrap();
    let tool = membrane_scene::ToolBuilder::cylinder("rod_9mm", 0.2, 0.009)
        .build()
        .unwrap();
    let planned = pivoting
        .grip
        .planning_bounds(&pivoting.action_bounds, tool.radius_m, &gripper)
        .unwrap();
    assert_ne!(planned, pivoting.action_bounds);
    assert_eq!(
        planned,
        pivoting
            .collect
            .gripping_bounds(&pivoting.action_bounds, &tool, &gripper)
            .unwrap()
    );
    // A negative floor in a file is refused, naming the key.
    let text = std::fs::read_to_string(tasks_config_dir().join("drawing.toml")).unwrap();
    let bad = text.replace("min_squeeze_m = 0.010", "min_squeeze_m = -0.001");
    let err = DrawingConfig::from_toml_str(&bad, Path::new("my.toml")).unwrap_err();
    assert!(err.to_string().contains("grip.min_squeeze_m"), "{err}");
    // Drawing collection has its own, lower floor: the shipped markers keep most of the range.
    let drawing = DrawingConfig::load_default().unwrap();
    assert_eq!(drawing.collect.min_squeeze_m, 0.004);
    let bad = text.replace("min_squeeze_m = 0.004", "min_squeeze_m = -0.001");
    let err = DrawingConfig::from_toml_str(&bad, Path::new("my.toml")).unwrap_err();
    assert!(err.to_string().contains("collect.min_squeeze_m"), "{err}");
    // A 9 mm marker: pressed 4 mm in where the apexes are 1 mm apart, (18 - 1) / 0.7 mm.
    let marker = membrane_scene::ToolBuilder::cylinder("marker_9mm", 0.14, 0.0045)
        .build()
        .unwrap();
    let b = membrane_tasks::config::gripping_bounds(
        &drawing.action_bounds,
        &marker,
        &gripper,
        drawing.collect.min_squeeze_m,
    )
    .unwrap();
    assert!((b.low().grasp_width_m - 0.017 / 0.7).abs() < 1e-12, "{b:?}");
    assert_eq!(b.high(), drawing.action_bounds.high());
}

#[test]
fn collection_draws_widths_that_grip_a_thin_tool_and_names_a_tool_no_width_holds() {
    use membrane_scene::{GripperModel, ToolBuilder};
    let gripper = GripperModel::load_default().unwrap();
    let pivoting = PivotingConfig::load_default().unwrap();
    let (bounds, collect) = (pivoting.action_bounds, pivoting.collect);
    assert_eq!(collect.min_squeeze_m, 0.006);
    // An 8 mm bar: the apexes are 14.5 mm apart at the lowest width (5 mm), so widths below
    // about 14 mm do not touch it. The floor is where each membrane is pressed 6 mm in: the
    // apexes 4 mm past each other, (18 + 4) / 0.7 = 31.4 mm.
    let bar = ToolBuilder::cylinder("steel_bar_8mm", 0.2, 0.004)
        .mass_kg(0.079)
        .build()
        .unwrap();
    let b = collect.gripping_bounds(&bounds, &bar, &gripper).unwrap();
    let lo = b.low().grasp_width_m;
    let squeeze = bar.radius_m - 0.5 * gripper.apex_gap_m(lo);
    assert!(
        (squeeze - 0.006).abs() < 1e-12,
        "width {lo} m squeezes {squeeze} m"
    );
    assert!((lo - 0.022 / 0.7).abs() < 1e-12, "{lo}");
    assert_eq!(b.high(), bounds.high());
    assert_eq!(
        (b.low().dy_m, b.low().dz_m, b.low().dphi_rad),
        (bounds.low().dy_m, bounds.low().dz_m, bounds.low().dphi_rad)
    );
    // A tool every width presses 6 mm in keeps the whole range (28 mm across: 14 - 7.25).
    let thick = ToolBuilder::cylinder("thick", 0.2, 0.014).build().unwrap();
    assert_eq!(
        collect.gripping_bounds(&bounds, &thick, &gripper).unwrap(),
        bounds
    );
    // No floor: the paper's whole range.
    let mut paper = collect;
    paper.min_squeeze_m = 0.0;
    assert_eq!(
        paper.gripping_bounds(&bounds, &bar, &gripper).unwrap(),
        bounds
    );
    // Widths up to 15 mm never press a 3 mm rod 6 mm in: an error naming it and why.
    let mut hi = bounds.high();
    hi.grasp_width_m = 0.015;
    let narrow = membrane_core::ActionBounds::new(bounds.low(), hi).unwrap();
    let rod = ToolBuilder::cylinder("thin_rod", 0.1, 0.0015)
        .build()
        .unwrap();
    let text = collect
        .gripping_bounds(&narrow, &rod, &gripper)
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("thin_rod") && text.contains("cannot be held") && text.contains("15.0 mm"),
        "{text}"
    );
    // A negative floor in a file is refused, naming the key.
    let file = std::fs::read_to_string(tasks_config_dir().join("pivoting.toml")).unwrap();
    // The last occurrence is `[collect]`'s (`[grip]` has the same floor).
    let key = "min_squeeze_m = 0.006";
    let i = file.rfind(key).unwrap();
    let bad = format!(
        "{}min_squeeze_m = -0.001{}",
        &file[..i],
        &file[i + key.len()..]
    );
    let err = PivotingConfig::from_toml_str(&bad, Path::new("my.toml")).unwrap_err();
    assert!(err.to_string().contains("collect.min_squeeze_m"), "{err}");
}

#[test]
fn paths_score_on_their_own_masks_and_the_line_is_the_task_line() {
    let task = DrawingTask::load_default().unwrap();
    let tools = Catalogue::load_default().unwrap();
    let tool = tools.tool("hex_marker").unwrap();
    let width = tool.marker.unwrap().ink_width_m;
    // The built-in line scores exactly as the task's line does, on any ink.
    let line = task.builtin_path("line").unwrap();
    let mut ink = BoardMask::empty([0.86, 0.56], 0.001).unwrap();
    ink.stroke([-0.3, 0.0], [0.05, 0.001], width);
    ink.stroke([0.1, 0.2], [0.2, 0.2], width);
    let a = task.score(&task.evaluation_line(), tool, &ink).unwrap();
    let b = task.score_path(&line, tool, &ink).unwrap();
    assert_eq!(a, b);
    // Every built-in fits the board and is drawable at the marker's ink width; a circle drawn
    // as its own mask scores 1 / 1, the square's ink on the circle's mask much less.
    for name in membrane_tasks::path::BUILTIN_NAMES {
        let p = task.builtin_path(name).unwrap();
        task.check_path(&p, tool).unwrap();
    }
    let circle = task.builtin_path("circle").unwrap();
    let own = task.path_mask(&circle, width, 0.001).unwrap();
    let s = task.score_path(&circle, tool, &own).unwrap();
    assert_eq!((s.coverage, s.precision), (1.0, 1.0));
    let square = task.builtin_path("square").unwrap();
    let sq_ink = task.path_mask(&square, width, 0.001).unwrap();
    let s = task.score_path(&circle, tool, &sq_ink).unwrap();
    assert!(s.coverage < 0.2 && s.precision < 0.2, "{s:?}");
    // A pivoting tool cannot be scored on a path.
    let spatula = tools.tool("spatula_wood").unwrap();
    assert!(task.score_path(&circle, spatula, &own).is_err());
}

#[test]
fn the_upright_grasp_holds_a_tilted_marker_perpendicular_to_the_board_along_the_heading() {
    use membrane_core::InHandPose;
    use membrane_tasks::task::Task;
    let task = DrawingTask::load_default().unwrap();
    let inward = -task.surface().normal_world;
    for (heading_deg, theta_deg) in [(0.0, 0.0), (30.0, 25.0), (-120.0, -40.0), (170.0, 55.0)] {
        let heading = f64::to_radians(heading_deg);
        let x_grasp_tool = InHandPose::new(0.002, -0.001, f64::to_radians(theta_deg)).to_pose();
        let r = task.upright_rotation(heading, &x_grasp_tool);
        // The tool's axis (z) along the board's inward normal.
        let axis = r * x_grasp_tool.rotation * Vector3::z();
        assert!(
            (axis - inward).norm() < 1e-9,
            "{heading_deg} {theta_deg}: {axis:?}"
        );
        // The grasp plane still along the heading: the turn is about the grasp axis only.
        let x = Pose3::from_parts(Vector3::zeros().into(), r);
        assert!((task.heading_of(&x) - heading).abs() < 1e-9);
        let along = task.grasp_rotation_along(heading) * Vector3::x();
        assert!((r * Vector3::x() - along).norm() < 1e-9);
    }
    // Turned in the hand past 60 deg, the hand turns 60 deg and no further: its grasp plane,
    // and the heading read from it, stay on the board's side.
    for theta_deg in [75.0f64, -100.0, 137.0] {
        let x_grasp_tool = InHandPose::new(0.0, 0.0, theta_deg.to_radians()).to_pose();
        let r = task.upright_rotation(0.3, &x_grasp_tool);
        let turn = r.angle_to(&task.grasp_rotation_along(0.3));
        assert!(
            (turn - 60f64.to_radians()).abs() < 1e-9,
            "{theta_deg}: {turn}"
        );
        let x = Pose3::from_parts(Vector3::zeros().into(), r);
        assert!((task.heading_of(&x) - 0.3).abs() < 1e-9, "{theta_deg}");
    }
}

#[test]
fn goals_on_a_curve_lie_one_spacing_ahead_of_the_tip_and_on_lines_and_polygons_on_the_grid() {
    use membrane_tasks::task::Task;
    let task = DrawingTask::load_default().unwrap();
    let cfg = task.config().clone();
    assert!(
        cfg.path.goals_from_tip,
        "the shipped config follows curves from the tip"
    );
    let h = cfg.line.goal_spacing_m;
    let turn = cfg.path.corner_turn_rad;
    for (name, curved) in [
        ("line", false),
        ("square", false),
        ("circle", true),
        ("wave", true),
    ] {
        let path = task.builtin_path(name).unwrap();
        assert_eq!(path.strokes[0].is_curved(turn), curved, "{name}");
        let mut ep = DrawingTask::episode_on(path, Point3::origin());
        ep.progress_m = 0.0234;
        let want = if curved {
            0.0234 + task.spacing(&ep)
        } else {
            0.03
        };
        assert!((task.next_goal_arc(&ep) - want).abs() < 1e-12, "{name}");
        // Never past where the goals stop (a corner, the stroke's end).
        ep.progress_m = task.stop_arc(&ep) - 0.1 * h;
        assert!(
            task.next_goal_arc(&ep) <= task.stop_arc(&ep) + 1e-12,
            "{name}"
        );
    }
    // With the flag off every path keeps the grid.
    let mut off = cfg.clone();
    off.path.goals_from_tip = false;
    let grid = DrawingTask::new(off, task.surface().clone());
    let mut ep = DrawingTask::episode_on(grid.builtin_path("circle").unwrap(), Point3::origin());
    ep.progress_m = 0.0234;
    assert!((grid.next_goal_arc(&ep) - 0.03).abs() < 1e-12);
}

#[test]
fn a_tight_curve_gets_closer_goals_shorter_moves_and_more_actions_and_a_line_none() {
    use membrane_tasks::task::Task;
    let task = DrawingTask::load_default().unwrap();
    let cfg = task.config().clone();
    let (h, sag) = (cfg.line.goal_spacing_m, cfg.path.curve_sag_m);
    assert!(
        sag > 0.0,
        "the shipped config shortens the steps on tight curves"
    );
    let bounds = task.action_bounds();
    for name in ["line", "square", "circle", "wave"] {
        let path = task.builtin_path(name).unwrap();
        let stroke = path.strokes[0].clone();
        let mut ep = DrawingTask::episode_on(path.clone(), Point3::origin());
        ep.progress_m = 0.0234;
        let spacing = task.spacing(&ep);
        let step = task.step_bounds(&ep, &bounds);
        if name == "circle" {
            // kappa h^2 / 8 = sag on the 0.12 m circle (its curvature read off the flattened
            // points, whose chords bend the three-point circle by up to a tenth).
            let want = (8.0 * sag * 0.12).sqrt();
            assert!((spacing - want).abs() < 0.1 * want, "{spacing} vs {want}");
            assert!(spacing < h);
            // The hand moves no further than the spacing; nothing else narrows.
            assert!((step.high().dy_m - spacing).abs() < 1e-12);
            assert_eq!(step.low(), bounds.low());
            assert_eq!(step.high().dz_m, bounds.high().dz_m);
            assert_eq!(step.high().grasp_width_m, bounds.high().grasp_width_m);
            // One action for each spacing: the budget grows by h / spacing.
            let mut flat = cfg.clone();
            flat.path.curve_sag_m = 0.0;
            let base = DrawingTask::new(flat, task.surface().clone());
            let ratio = task.action_budget(&path) as f64 / base.action_budget(&path) as f64;
            assert!(
                (ratio - h / spacing).abs() < 0.03 * ratio,
                "{ratio} vs {}",
                h / spacing
            );
            assert_eq!(base.step_bounds(&ep, &bounds), bounds);
        }
        if name == "line" || name == "square" {
            // Straight strokes: the spacing, the bounds and the budget as without it.
            assert_eq!(spacing, h, "{name}");
            assert_eq!(step, bounds, "{name}");
            let mut flat = cfg.clone();
            flat.path.curve_sag_m = 0.0;
            let base = DrawingTask::new(flat, task.surface().clone());
            assert_eq!(
                task.action_budget(&path),
                base.action_budget(&path),
                "{name}"
            );
        }
        // Tighter curves, closer goals, never closer than the floor.
        let mut ep_tight = ep.clone();
        for s in [0.01, 0.05, 0.1] {
            ep_tight.progress_m = s;
            let sp = task.spacing(&ep_tight);
            assert!(sp <= h + 1e-12 && sp >= cfg.path.curve_min_spacing_m.min(h) - 1e-12);
            let k = stroke.curvature_ahead(s, h, 0.0, stroke.length_m());
            if k > 1e-6 && sp < h && sp > cfg.path.curve_min_spacing_m {
                assert!((k * sp * sp / 8.0 - sag).abs() < 1e-9 * sag, "{name} {s}");
            }
        }
    }
}
