mod common;
use membrane_observation::*;
use membrane_scene::GripperModel;
use membrane_sensors::math::planar_pose;

#[test]
fn dbg2() {
    let tool = common::cylinder(0.007);
    for depth in [0, 2] {
    for it in [1, 2, 3, 5, 10, 20] {
        let mut c = ObservationConfig::default();
        c.icp.iterations = it; c.icp.anderson_depth = depth;
        let model = ObservationModel::with_nominal_rest(&tool, GripperModel::soft_bubble(), c).unwrap();
        let truth = planar_pose(0.004, -0.003, 0.3);
        let maps = common::render(&model, &tool, &truth, 0.02);
        let input = ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), 0.02);
        let e = model.estimate(&input, 7).unwrap();
        println!("depth {depth} it {it}: {:?} rmse {:.2e} iters {}", e.planar, e.rmse_m, e.iterations);
    }}
}
