//! Loading costs: the whole tool catalogue, one tool's surface sampling, the gripper.
// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use membrane_scene::{Catalogue, GripperModel};

fn bench(c: &mut Criterion) {
    let assets = membrane_scene::assets_dir();
    let tools = assets.join("urdf/tools");
    c.bench_function("catalogue_load_16_tools_1024_points", |b| {
        b.iter(|| Catalogue::load(&tools, &assets, 1024, 0).unwrap())
    });
    let catalogue = Catalogue::load(&tools, &assets, 0, 0).unwrap();
    for name in ["rod_aluminium", "tapered_marker", "screwdriver"] {
        let tool = catalogue.tool(name).unwrap();
        c.bench_function(&format!("sample_1024_points_{name}"), |b| {
            b.iter(|| tool.sample_surface_points(1024, 1).unwrap())
        });
    }
    c.bench_function("gripper_from_urdf", |b| {
        b.iter(|| GripperModel::load_default().unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
