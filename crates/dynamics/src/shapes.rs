//! Shape sets for PointNet pre-training: triangle meshes sampled into point clouds, either
//! procedural (seeded, always available) or from ModelNet40 ([`crate::off`]).
//!
//! The procedural set has five classes, each with random proportions at tool scale
//! (centimetres to decimetres), axis along z and a random turn about z:
//!
//! | class | shape | proportions (metres) |
//! |---|---|---|
//! | `cylinder` | 32-sided prism | radius 0.004-0.03, length 0.04-0.25 |
//! | `prism` | triangular, pentagonal or hexagonal prism | circumradius 0.005-0.03, length 0.04-0.25 |
//! | `cone` | cone on a 32-gon, sometimes truncated (top radius 0-0.5 of the base) | base radius 0.008-0.04, height 0.03-0.2 |
//! | `box` | rectangular box | sides 0.01-0.08, height 0.01-0.12 |
//! | `handle-with-head` | cylinder handle with a box or wide cylinder head at its end | handle radius 0.004-0.015, length 0.06-0.2; head 2-5 handle radii wide, 0.01-0.05 long |

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Error, Result};

/// A triangle mesh in `f32` (the scene's [`membrane_scene::Mesh`]).
pub type Mesh = membrane_scene::Mesh<f32>;

/// `n` points sampled uniformly on `mesh`'s surface (area-weighted triangle choice, uniform
/// barycentric coordinates; the scene's [`membrane_scene::SurfaceSampler`]), seeded.
pub fn sample_surface(mesh: &Mesh, n: usize, seed: u64) -> Result<Vec<[f32; 3]>> {
    let sampler = mesh.sampler().map_err(|e| Error::Dataset {
        reason: e.to_string(),
    })?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok(sampler
        .sample(n, &mut rng)
        .into_iter()
        .map(|p| [p.x, p.y, p.z])
        .collect())
}

/// A polygon in the x-y plane extruded from `z0` to `z1`, with both caps.
pub fn extrude(polygon: &[[f32; 2]], z0: f32, z1: f32) -> Mesh {
    let n = polygon.len() as u32;
    let mut m = Mesh::default();
    for &[x, y] in polygon {
        m.vertices.push(Point3::new(x, y, z0));
    }
    for &[x, y] in polygon {
        m.vertices.push(Point3::new(x, y, z1));
    }
    for i in 0..n {
        let j = (i + 1) % n;
        m.triangles.push([i, j, n + j]);
        m.triangles.push([i, n + j, n + i]);
    }
    for i in 1..n.saturating_sub(1) {
        m.triangles.push([0, i + 1, i]);
        m.triangles.push([n, n + i, n + i + 1]);
    }
    m
}

/// A cone (or frustum when `top_radius > 0`) on a regular `sides`-gon.
pub fn cone(sides: usize, radius: f32, top_radius: f32, z0: f32, z1: f32) -> Mesh {
    let mut m = Mesh::default();
    let n = sides as u32;
    for i in 0..sides {
        let a = i as f32 * std::f32::consts::TAU / sides as f32;
        m.vertices
            .push(Point3::new(radius * a.cos(), radius * a.sin(), z0));
    }
    for i in 0..sides {
        let a = i as f32 * std::f32::consts::TAU / sides as f32;
        m.vertices
            .push(Point3::new(top_radius * a.cos(), top_radius * a.sin(), z1));
    }
    for i in 0..n {
        let j = (i + 1) % n;
        m.triangles.push([i, j, n + j]);
        if top_radius > 0.0 {
            m.triangles.push([i, n + j, n + i]);
        }
    }
    for i in 1..n - 1 {
        m.triangles.push([0, i + 1, i]);
        if top_radius > 0.0 {
            m.triangles.push([n, n + i, n + i + 1]);
        }
    }
    m
}

/// A regular polygon of circumradius `r`.
pub fn regular_polygon(sides: usize, r: f32) -> Vec<[f32; 2]> {
    (0..sides)
        .map(|i| {
            let a = i as f32 * std::f32::consts::TAU / sides as f32;
            [r * a.cos(), r * a.sin()]
        })
        .collect()
}

/// A rectangle of sides `w` (x) by `d` (y), centred.
pub fn rectangle(w: f32, d: f32) -> Vec<[f32; 2]> {
    vec![
        [-w / 2.0, -d / 2.0],
        [w / 2.0, -d / 2.0],
        [w / 2.0, d / 2.0],
        [-w / 2.0, d / 2.0],
    ]
}

/// Labelled point clouds (metres) for classification.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShapeSet {
    /// Class names; labels index into this.
    pub classes: Vec<String>,
    /// One cloud per shape.
    pub clouds: Vec<Vec<[f32; 3]>>,
    /// Class label per cloud.
    pub labels: Vec<u32>,
}

/// The procedural class names, in label order.
pub const PROCEDURAL_CLASSES: [&str; 5] = ["cylinder", "prism", "cone", "box", "handle-with-head"];

/// One procedural mesh of class `class` (index into [`PROCEDURAL_CLASSES`]).
pub fn procedural_mesh(class: usize, rng: &mut ChaCha8Rng) -> Mesh {
    let len = |rng: &mut ChaCha8Rng| rng.random_range(0.04f32..0.25);
    let mut mesh = match class {
        0 => {
            let l = len(rng);
            extrude(
                &regular_polygon(32, rng.random_range(0.004..0.03)),
                -l / 2.0,
                l / 2.0,
            )
        }
        1 => {
            let sides = [3, 5, 6][rng.random_range(0..3)];
            let l = len(rng);
            extrude(
                &regular_polygon(sides, rng.random_range(0.005..0.03)),
                -l / 2.0,
                l / 2.0,
            )
        }
        2 => {
            let r = rng.random_range(0.008f32..0.04);
            let h = rng.random_range(0.03f32..0.2);
            let top = if rng.random_bool(0.5) {
                0.0
            } else {
                r * rng.random_range(0.1..0.5)
            };
            cone(32, r, top, -h / 2.0, h / 2.0)
        }
        3 => {
            let h = rng.random_range(0.01f32..0.12);
            extrude(
                &rectangle(rng.random_range(0.01..0.08), rng.random_range(0.01..0.08)),
                -h / 2.0,
                h / 2.0,
            )
        }
        _ => {
            let r = rng.random_range(0.004f32..0.015);
            let l = rng.random_range(0.06f32..0.2);
            let head_l = rng.random_range(0.01f32..0.05);
            let mut m = extrude(&regular_polygon(24, r), -l / 2.0, l / 2.0);
            let w = r * rng.random_range(2.0..5.0);
            let head = if rng.random_bool(0.5) {
                extrude(
                    &rectangle(2.0 * w, rng.random_range(0.3f32..1.0) * w),
                    l / 2.0,
                    l / 2.0 + head_l,
                )
            } else {
                extrude(&regular_polygon(24, w), l / 2.0, l / 2.0 + head_l)
            };
            m.merge(&head);
            m
        }
    };
    let turn = rng.random_range(0.0..std::f32::consts::TAU);
    let (s, c) = turn.sin_cos();
    for v in &mut mesh.vertices {
        let (x, y, z) = (v.x, v.y, v.z);
        *v = Point3::new(c * x - s * y, s * x + c * y, z);
    }
    mesh
}

/// The seeded procedural set: `per_class` shapes of each of the five classes, `points` surface
/// points each.
pub fn procedural_set(per_class: usize, points: usize, seed: u64) -> Result<ShapeSet> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut set = ShapeSet {
        classes: PROCEDURAL_CLASSES.iter().map(|s| s.to_string()).collect(),
        ..ShapeSet::default()
    };
    for i in 0..per_class {
        for class in 0..PROCEDURAL_CLASSES.len() {
            let mesh = procedural_mesh(class, &mut rng);
            let cloud_seed = seed ^ ((i * PROCEDURAL_CLASSES.len() + class) as u64) << 20;
            set.clouds.push(sample_surface(&mesh, points, cloud_seed)?);
            set.labels.push(class as u32);
        }
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_set_is_seeded_and_sized() {
        let a = procedural_set(2, 50, 7).unwrap();
        let b = procedural_set(2, 50, 7).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.clouds.len(), 10);
        assert!(a.clouds.iter().all(|c| c.len() == 50));
        let c = procedural_set(2, 50, 8).unwrap();
        assert_ne!(a.clouds, c.clouds);
        // Tool scale: every point within 0.3 m of the origin.
        assert!(
            a.clouds
                .iter()
                .flatten()
                .all(|p| p.iter().all(|v| v.abs() < 0.3))
        );
    }

    #[test]
    fn samples_lie_on_the_box() {
        let m = extrude(&rectangle(0.02, 0.04), -0.05, 0.05);
        let pts = sample_surface(&m, 500, 1).unwrap();
        for p in pts {
            let on_face = (p[0].abs() - 0.01).abs() < 1e-5
                || (p[1].abs() - 0.02).abs() < 1e-5
                || (p[2].abs() - 0.05).abs() < 1e-5;
            assert!(on_face, "{p:?}");
        }
    }
}
