//! The PicoFlexx processing chain on 224x171 frames: each step, and the whole chain.
// criterion's macros generate undocumented items.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use membrane_core::math::{Pose3, Vector3};
use membrane_core::processing::{
    CropWindow, DeprojectedCloud, RayTable, Reference, avg_pool, avg_pool_into, crop, crop_into,
    deformation, deformation_into, deproject_into, deproject_rays_into, upsample_bilinear_into,
};
use membrane_core::{CameraInfo, DeformationMap, DepthFrame};
use std::hint::black_box;

/// A membrane 40 mm away with a 6 mm spherical-cap imprint and a few invalid pixels.
fn frame(frame_id: &str, pressed: bool) -> DepthFrame {
    let cam = CameraInfo::pico_flexx(frame_id);
    let (w, h) = (cam.width, cam.height);
    let data = (0..w * h)
        .map(|i| {
            let (u, v) = ((i % w) as f32, (i / w) as f32);
            if (u as usize + 3 * v as usize).is_multiple_of(97) {
                return f32::NAN;
            }
            let r2 = ((u - 112.0).powi(2) + (v - 85.0).powi(2)) / 900.0;
            let imprint = if pressed && r2 < 1.0 {
                0.006 * (1.0 - r2)
            } else {
                0.0
            };
            0.040 - imprint
        })
        .collect();
    DepthFrame::new(frame_id, w, h, data).unwrap()
}

struct Bubble {
    camera: CameraInfo,
    rays: RayTable,
    reference: Reference,
    frame: DepthFrame,
    x_grasp_camera: Pose3,
}

fn bubble(frame_id: &str, side: f64) -> Bubble {
    let window = CropWindow::default();
    let camera = window
        .camera_info(&CameraInfo::pico_flexx(frame_id))
        .unwrap();
    let refs: Vec<DepthFrame> = (0..10)
        .map(|_| crop(&frame(frame_id, false), &window).unwrap())
        .collect();
    Bubble {
        rays: RayTable::new(&camera).unwrap(),
        camera,
        reference: Reference::capture(&refs).unwrap(),
        frame: frame(frame_id, true),
        x_grasp_camera: Pose3::new(
            Vector3::new(side * 0.05, 0.0, 0.1),
            Vector3::y() * side * 1.57,
        ),
    }
}

/// Reusable buffers of one bubble's chain.
struct Buffers {
    cropped: DepthFrame,
    map: DeformationMap,
    pooled: DeformationMap,
    up: DeformationMap,
    cloud: DeprojectedCloud,
}

impl Buffers {
    fn new() -> Self {
        Self {
            cropped: DepthFrame::new("", 0, 0, Vec::new()).unwrap(),
            map: DeformationMap::zeros(0, 0),
            pooled: DeformationMap::zeros(0, 0),
            up: DeformationMap::zeros(175, 140),
            cloud: DeprojectedCloud::default(),
        }
    }
}

fn chain(b: &Bubble, buf: &mut Buffers) -> usize {
    let window = CropWindow::default();
    crop_into(&b.frame, &window, &mut buf.cropped).unwrap();
    deformation_into(&b.reference, &buf.cropped, &mut buf.map).unwrap();
    avg_pool_into(&buf.map, 7, &mut buf.pooled).unwrap();
    upsample_bilinear_into(&buf.pooled, &mut buf.up);
    deproject_rays_into(
        &buf.up,
        b.reference.depth_m(),
        &b.rays,
        &b.x_grasp_camera,
        &mut buf.cloud,
    )
    .unwrap();
    buf.cloud.len()
}

fn steps(c: &mut Criterion) {
    let b = bubble("left", 1.0);
    let window = CropWindow::default();
    let cropped = crop(&b.frame, &window).unwrap();
    let map = deformation(&b.reference, &cropped).unwrap();
    let pooled = avg_pool(&map, 7).unwrap();
    let mut buf = Buffers::new();

    c.bench_function("crop 224x171 -> 175x140", |bench| {
        bench.iter(|| crop_into(black_box(&b.frame), &window, &mut buf.cropped).unwrap())
    });
    c.bench_function("deformation 175x140", |bench| {
        bench.iter(|| deformation_into(&b.reference, black_box(&cropped), &mut buf.map).unwrap())
    });
    c.bench_function("avg_pool 7x7 175x140 -> 25x20", |bench| {
        bench.iter(|| avg_pool_into(black_box(&map), 7, &mut buf.pooled).unwrap())
    });
    c.bench_function("upsample_bilinear_into 25x20 -> 175x140", |bench| {
        bench.iter(|| upsample_bilinear_into(black_box(&pooled), &mut buf.up))
    });
    let up = buf.up.clone();
    c.bench_function("deproject_into 175x140 (pinhole intrinsics)", |bench| {
        bench.iter(|| {
            deproject_into(
                black_box(&up),
                b.reference.depth_m(),
                &b.camera,
                &b.x_grasp_camera,
                &mut buf.cloud,
            )
            .unwrap()
        })
    });
    c.bench_function("deproject_rays_into 175x140 (ray table)", |bench| {
        bench.iter(|| {
            deproject_rays_into(
                black_box(&up),
                b.reference.depth_m(),
                &b.rays,
                &b.x_grasp_camera,
                &mut buf.cloud,
            )
            .unwrap()
        })
    });
    let reference_frames: Vec<DepthFrame> = (0..30).map(|_| cropped.clone()).collect();
    c.bench_function("reference capture, 30 frames 175x140", |bench| {
        bench.iter(|| Reference::capture(black_box(&reference_frames)).unwrap())
    });
}

fn whole_chain(c: &mut Criterion) {
    let left = bubble("left", 1.0);
    let right = bubble("right", -1.0);
    let (mut bl, mut br) = (Buffers::new(), Buffers::new());
    c.bench_function("chain: one 224x171 frame", |bench| {
        bench.iter(|| chain(black_box(&left), &mut bl))
    });
    c.bench_function("chain: pair of 224x171 frames (left + right)", |bench| {
        bench.iter(|| chain(black_box(&left), &mut bl) + chain(black_box(&right), &mut br))
    });
}

criterion_group!(benches, steps, whole_chain);
criterion_main!(benches);
