mod common;
use membrane_observation::*;
use membrane_scene::GripperModel;
use membrane_sensors::math::{planar_pose, wrap_angle};
use rand::{Rng, SeedableRng};

fn run(name: &str, tool: &membrane_scene::ToolModel, cfg: ObservationConfig, pooled: bool) {
    let model =
        ObservationModel::with_nominal_rest(tool, GripperModel::soft_bubble(), cfg).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut et, mut ep, mut ea) = (vec![], vec![], vec![]);
    let mut fails = 0;
    for i in 0..40 {
        let y = rng.random_range(-0.01..0.01);
        let z = rng.random_range(-0.01..0.01);
        let th = rng.random_range(-0.6..0.6);
        let w = rng.random_range(0.015..0.03);
        let truth = planar_pose(y, z, th);
        let maps = common::render(&model, tool, &truth, w);
        let pm = [
            membrane_observation::synthetic::avg_pool(&maps[0], 7),
            membrane_observation::synthetic::avg_pool(&maps[1], 7),
        ];
        let input = if pooled {
            ObservationInput::new(Deformation::Pooled([&pm[0], &pm[1]]), w)
        } else {
            ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), w)
        };
        match model.estimate(&input, i) {
            Ok(e) => {
                let (ey, ez, eth) = e.planar;
                et.push(wrap_angle(eth - th).abs().to_degrees());
                // perpendicular-to-axis position error
                let ax = (-th.sin(), th.cos());
                let (dy, dz) = (ey - y, ez - z);
                let along = dy * ax.0 + dz * ax.1;
                ep.push(((dy * dy + dz * dz) - along * along).max(0.0).sqrt() * 1000.0);
                ea.push((dy * dy + dz * dz).sqrt() * 1000.0);
            }
            Err(_) => fails += 1,
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        (v[v.len() / 2], v[v.len() * 9 / 10])
    };
    println!(
        "{name}: theta deg med/p90 {:?} perp mm {:?} total mm {:?} fails {fails}",
        med(&mut et),
        med(&mut ep),
        med(&mut ea)
    );
}

#[test]
fn dbg() {
    for (n, t) in [
        ("cyl7", common::cylinder(0.007)),
        ("marker", common::marker()),
    ] {
        for mp in [24, 48, 96] {
            for pooled in [false, true] {
                for j in [0.0, 20f64.to_radians()] {
                    let mut c = ObservationConfig::default();
                    c.imprint.max_points = mp;
                    c.icp.init_jitter_rad = j;
                    run(
                        &format!("{n} mp {mp} pooled {pooled} jitter {j:.2}"),
                        &t,
                        c,
                        pooled,
                    );
                }
            }
        }
    }
}
