//! The optimised imprint extraction (two passes, a histogram threshold, lazy upsampling, a
//! breadth-first cluster) equals the rules done the straightforward way, bit for bit: every
//! map upsampled, every candidate listed and sorted, union-find clustering.

mod common;

use membrane_core::math::{Point3, Pose3, planar_pose};
use membrane_core::processing::{avg_pool, upsample_bilinear};
use membrane_core::state::{CROP_HEIGHT, CROP_WIDTH};
use membrane_core::{CameraInfo, DeformationMap, Side};
use membrane_observation::imprint::{ImprintScratch, camera_poses};
use membrane_observation::model::{CROP_U0, CROP_V0};
use membrane_observation::*;
use membrane_scene::GripperModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The imprint and axis points by the rules, with the cameras' own rays.
fn reference(
    m: &ObservationModel,
    maps: &[DeformationMap; 2],
    pooled: bool,
    cams: &[Pose3; 2],
) -> Option<(Vec<Point3>, Vec<Point3>)> {
    let cfg = *m.extractor().config();
    let rest = m.extractor().rest();
    let (w, h) = (rest[0].width(), rest[0].height());
    let cameras = Side::BOTH.map(|s| {
        CameraInfo::pico_flexx(s.camera_frame_id()).cropped(
            CROP_U0,
            CROP_V0,
            CROP_WIDTH,
            CROP_HEIGHT,
        )
    });
    let thr = cfg.min_deformation_m as f32;
    let mut cands = Vec::new();
    for s in 0..2 {
        let full = if pooled {
            upsample_bilinear(&maps[s], w, h)
        } else {
            maps[s].clone()
        };
        for (i, &d) in full.data_m.iter().enumerate() {
            if d.is_finite() && d >= thr && rest[s].rest_depth_m(i % w, i / w).is_some() {
                cands.push((s, i, d));
            }
        }
    }
    let n = cands.len();
    if n == 0 {
        return None;
    }
    let k = ((cfg.top_fraction * n as f64).ceil() as usize).clamp(1, n);
    let mut sorted: Vec<f32> = cands.iter().map(|c| c.2).collect();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let tau = sorted[k - 1];
    let mut ties = k - sorted.iter().filter(|&&d| d > tau).count();
    let mut sel = Vec::new();
    for &c in &cands {
        if c.2 > tau {
            sel.push(c);
        } else if c.2 == tau && ties > 0 {
            ties -= 1;
            sel.push(c);
        }
    }
    let cap = if pooled {
        cfg.max_points
    } else {
        cfg.max_points_full
    };
    if cap != 0 && sel.len() > cap {
        let top = sel.len();
        sel = (0..cap).map(|j| sel[j * top / cap]).collect();
    }
    let point = |&(s, i, d): &(usize, usize, f32)| {
        let r = cameras[s].ray((i % w) as f64, (i / w) as f64);
        let z = f64::from(rest[s].rest_depth_m(i % w, i / w).unwrap()) - f64::from(d);
        cams[s] * Point3::new(r.x * z, r.y * z, r.z * z)
    };
    let mut pts: Vec<Point3> = sel.iter().map(point).collect();
    // Union-find, the root the smallest index; the largest cluster, the first on a tie.
    let r2 = cfg.cluster_radius_m * cfg.cluster_radius_m;
    let mut parent: Vec<usize> = (0..pts.len()).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            i = p[i];
        }
        i
    }
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            let (dy, dz) = (pts[i].y - pts[j].y, pts[i].z - pts[j].z);
            if dy * dy + dz * dz <= r2 {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut size = vec![0usize; pts.len()];
    for i in 0..pts.len() {
        size[find(&mut parent, i)] += 1;
    }
    let best = (0..pts.len()).fold(0, |b, i| if size[i] > size[b] { i } else { b });
    let keep: Vec<bool> = (0..pts.len())
        .map(|i| find(&mut parent, i) == best)
        .collect();
    let mut it = keep.iter();
    pts.retain(|_| *it.next().unwrap());
    if pts.len() < cfg.min_points {
        return None;
    }
    let axis_cap = if pooled {
        cfg.axis_points
    } else {
        cfg.axis_points_full
    };
    let mut axis = Vec::new();
    if axis_cap > 0 {
        let inv = 1.0 / pts.len() as f64;
        let (my, mz) = pts
            .iter()
            .fold((0.0, 0.0), |(y, z), p| (y + p.y * inv, z + p.z * inv));
        let reach = pts
            .iter()
            .map(|p| (p.y - my).hypot(p.z - mz))
            .fold(0.0, f64::max)
            + cfg.cluster_radius_m;
        let m = axis_cap.min(n);
        for j in 0..m {
            let at = if m == n {
                j
            } else {
                ((j as f64 * 0.618_033_988_749_894_9).fract() * n as f64) as usize
            };
            let p = point(&cands[at.min(n - 1)]);
            let (dy, dz) = (p.y - my, p.z - mz);
            if dy * dy + dz * dz <= reach * reach {
                axis.push(p);
            }
        }
    }
    Some((pts, axis))
}

fn check(m: &ObservationModel, maps: &[DeformationMap; 2], pooled: bool, width: f64, what: &str) {
    let g = GripperModel::load_default().unwrap();
    let cams = camera_poses(&g, width);
    let want = reference(m, maps, pooled, &cams);
    let deformation = if pooled {
        Deformation::Pooled([&maps[0], &maps[1]])
    } else {
        Deformation::Full([&maps[0], &maps[1]])
    };
    let mut scratch: ImprintScratch = m.extractor().scratch();
    for axis in [true, false] {
        let got = m
            .extractor()
            .extract_with(deformation, &cams, &mut scratch, axis)
            .ok()
            .map(|_| (scratch.points().to_vec(), scratch.axis_points().to_vec()));
        match (&want, got) {
            (None, None) => {}
            (Some((wp, wa)), Some((gp, ga))) => {
                assert_eq!(wp, &gp, "{what}: points");
                if axis {
                    assert_eq!(wa, &ga, "{what}: axis points");
                } else {
                    assert!(ga.is_empty(), "{what}");
                }
            }
            (w, g) => panic!("{what}: {:?} vs {:?}", w.is_some(), g.is_some()),
        }
    }
}

#[test]
fn optimised_extraction_equals_the_rules() {
    let tool = common::marker();
    let m = ObservationModel::with_nominal_rest(
        &tool,
        GripperModel::load_default().unwrap(),
        ObservationConfig::default(),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for i in 0..24 {
        let width = rng.random_range(0.02..0.03);
        let truth = planar_pose(
            rng.random_range(-0.008..0.008),
            rng.random_range(-0.008..0.008),
            rng.random_range(-0.6..0.6),
        );
        let full = common::render(&m, &tool, &truth, width);
        check(&m, &full, false, width, &format!("full {i}"));
        let mut pooled = [
            avg_pool(&full[0], 7).unwrap(),
            avg_pool(&full[1], 7).unwrap(),
        ];
        check(&m, &pooled, true, width, &format!("pooled {i}"));
        // Plateaus (ties at the threshold), NaN holes and noise, as a decoder's maps may have.
        for p in &mut pooled {
            for v in &mut p.data_m {
                let r: f64 = rng.random();
                if r < 0.05 {
                    *v = f32::NAN;
                } else if r < 0.3 {
                    *v = (*v * 500.0).round() / 500.0;
                } else {
                    *v += rng.random_range(-0.0005..0.0005);
                }
            }
        }
        check(&m, &pooled, true, width, &format!("noisy pooled {i}"));
    }
    // Broad, flat and empty maps.
    for level in [0.0f32, 0.0029, 0.003, 0.004, 0.02] {
        let flat = DeformationMap::new(25, 20, vec![level; 500]).unwrap();
        check(
            &m,
            &[flat.clone(), flat],
            true,
            0.025,
            &format!("flat {level}"),
        );
    }
}
