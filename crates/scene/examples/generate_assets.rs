//! Writes the tool URDFs (`assets/urdf/tools/*.urdf`) and every mesh (`assets/meshes/`) from the
//! tool table below: geometry, inertia from the shapes at the tool's mass, and the membrane
//! extension (friction, marker tip, split).
//!
//! ```text
//! cargo run -p membrane-scene --example generate_assets            # into assets/
//! cargo run -p membrane-scene --example generate_assets -- OUT_DIR
//! ```
//!
//! The test `tests/generated_assets.rs` regenerates in memory and checks the committed files are
//! identical, so edit this table, not the generated files. A hand-written tool URDF needs only
//! to follow `docs/formats.md`; it does not have to come from here.

use membrane_output::outln;
use std::f64::consts::{FRAC_PI_2, TAU};
use std::path::{Path, PathBuf};

use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3};
use membrane_scene::Mesh;
use parry3d_f64::mass_properties::MassProperties;
use parry3d_f64::shape::SharedShape;

/// How a mesh is written.
#[derive(Clone, Copy)]
enum Format {
    Obj,
    /// Binary STL in metres.
    Stl,
    /// Binary STL in millimetres (as CAD exports), loaded with `scale="0.001 0.001 0.001"`.
    StlMm,
}

/// One part of a tool, in the tool frame (z along the axis, towards the working end).
enum Part {
    /// Cylinder along z from `z0` to `z1`.
    Cyl { r: f64, z0: f64, z1: f64 },
    /// Box centred on the axis, `sx` along x (the grasp axis), `sy` along y, from `z0` to `z1`.
    Box { sx: f64, sy: f64, z0: f64, z1: f64 },
    /// Sphere centred on the axis at `z`.
    Sphere { r: f64, z: f64 },
    /// Disc (cylinder) with its axis along x, centred on the axis at `z`.
    DiscX { r: f64, thickness: f64, z: f64 },
    /// A mesh file; vertices in the tool frame.
    Mesh {
        file: &'static str,
        mesh: Mesh,
        format: Format,
    },
}

/// A point mass added to the shapes' uniform density (a magnet, a steel insert).
struct PointMass {
    mass_kg: f64,
    z_m: f64,
}

struct Spec {
    name: String,
    what: String,
    kind: &'static str,
    split: &'static str,
    length_m: f64,
    grasp_radius_m: f64,
    mass_kg: f64,
    friction_membrane: f64,
    friction_environment: f64,
    /// Marker ink width; the tip is at `(0, 0, length / 2)`.
    ink_width_m: Option<f64>,
    parts: Vec<Part>,
    point_mass: Option<PointMass>,
}

/// A closed loft between two convex rings (counter-clockwise seen from +z, same vertex count)
/// at heights `z0 < z1`, with fan-triangulated caps; outward winding.
fn loft(ring0: &[(f64, f64)], z0: f64, ring1: &[(f64, f64)], z1: f64) -> Mesh {
    let n = ring0.len();
    assert_eq!(n, ring1.len());
    let mut vertices: Vec<Point3> = Vec::with_capacity(2 * n + 2);
    vertices.extend(ring0.iter().map(|&(x, y)| Point3::new(x, y, z0)));
    vertices.extend(ring1.iter().map(|&(x, y)| Point3::new(x, y, z1)));
    let c0 = vertices.len() as u32;
    vertices.push(Point3::new(0.0, 0.0, z0));
    vertices.push(Point3::new(0.0, 0.0, z1));
    let mut triangles = Vec::with_capacity(4 * n);
    for k in 0..n as u32 {
        let k1 = (k + 1) % n as u32;
        let (b0, b1, t0, t1) = (k, k1, n as u32 + k, n as u32 + k1);
        triangles.push([b0, b1, t1]);
        triangles.push([b0, t1, t0]);
        triangles.push([c0, b1, b0]);
        triangles.push([c0 + 1, t0, t1]);
    }
    Mesh {
        vertices,
        triangles,
    }
}

fn circle(r: f64, n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let a = TAU * k as f64 / n as f64;
            (r * a.cos(), r * a.sin())
        })
        .collect()
}

/// A regular hexagon with flats facing +-x (half width across flats along x: `r cos 30deg`).
fn hexagon(r: f64) -> Vec<(f64, f64)> {
    (0..6)
        .map(|k| {
            let a = TAU * (k as f64 + 0.5) / 6.0;
            (r * a.cos(), r * a.sin())
        })
        .collect()
}

fn rect(hx: f64, hy: f64) -> Vec<(f64, f64)> {
    vec![(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
}

fn frustum(r0: f64, r1: f64, z0: f64, z1: f64) -> Mesh {
    loft(&circle(r0, 32), z0, &circle(r1, 32), z1)
}

fn mm(mesh: Mesh) -> Mesh {
    mesh.scaled(Vector3::repeat(1000.0))
}

/// The bubble's rest shape over its footprint (footprint frame: x long axis, z outward), closed
/// by the footprint plane; for visualisation.
fn bubble_rest(a: f64, b: f64, h: f64) -> Mesh {
    let (rings, segs) = (12, 48);
    let mut vertices = vec![Point3::new(0.0, 0.0, h), Point3::new(0.0, 0.0, 0.0)];
    for i in 1..=rings {
        let rho = i as f64 / rings as f64;
        for k in 0..segs {
            let phi = TAU * k as f64 / segs as f64;
            let z = h * (1.0 - rho * rho).max(0.0).sqrt();
            vertices.push(Point3::new(a * rho * phi.cos(), b * rho * phi.sin(), z));
        }
    }
    let idx = |i: u32, k: u32| 2 + (i - 1) * segs + (k % segs);
    let mut triangles = Vec::new();
    for k in 0..segs {
        triangles.push([0, idx(1, k), idx(1, k + 1)]);
        for i in 1..rings {
            triangles.push([idx(i, k), idx(i + 1, k), idx(i + 1, k + 1)]);
            triangles.push([idx(i, k), idx(i + 1, k + 1), idx(i, k + 1)]);
        }
        triangles.push([1, idx(rings, k + 1), idx(rings, k)]);
    }
    Mesh {
        vertices,
        triangles,
    }
}

fn specs() -> Vec<Spec> {
    use Format::*;
    use Part::*;
    let spec =
        |name: &str, what: &str, kind, split, length_m, grasp_radius_m, mass_kg, fm, fe| Spec {
            name: name.into(),
            what: what.into(),
            kind,
            split,
            length_m,
            grasp_radius_m,
            mass_kg,
            friction_membrane: fm,
            friction_environment: fe,
            ink_width_m: None,
            parts: Vec::new(),
            point_mass: None,
        };
    // (length, grasp radius, mass, friction against the membrane and the environment)
    let marker = |name, what, split, l, r, m, fm, fe, ink, parts| Spec {
        ink_width_m: Some(ink),
        parts,
        ..spec(name, what, "marker", split, l, r, m, fm, fe)
    };
    let pivot = |name, what, split, l, r, m, fm, fe, parts| Spec {
        parts,
        ..spec(name, what, "pivot", split, l, r, m, fm, fe)
    };
    let mut magnetic = marker(
        "magnetic_fine",
        "Fine-tipped whiteboard marker with a magnet in its end: 13 mm body, 15 mm needle tip of \
         1.2 mm, glossy barrel, heavy rear (hard to control, like the paper's \"magnetic\" marker)",
        "test",
        0.12,
        0.0065,
        0.016,
        0.45,
        0.18,
        0.0008,
        vec![
            Cyl {
                r: 0.0065,
                z0: -0.06,
                z1: 0.036,
            },
            Mesh {
                file: "magnetic_fine_collar.stl",
                mesh: frustum(0.0065, 0.0016, 0.035, 0.046),
                format: Stl,
            },
            Cyl {
                r: 0.0006,
                z0: 0.045,
                z1: 0.06,
            },
        ],
    );
    magnetic.point_mass = Some(PointMass {
        mass_kg: 0.005,
        z_m: -0.05,
    });
    vec![
        // Markers: train.
        marker(
            "expo_chisel",
            "Whiteboard marker with a chisel nib: 17 mm barrel, conical collar, 4 mm wide felt nib",
            "train",
            0.135,
            0.0085,
            0.017,
            0.70,
            0.25,
            0.004,
            vec![
                Cyl {
                    r: 0.0085,
                    z0: -0.0675,
                    z1: 0.046,
                },
                Mesh {
                    file: "expo_chisel_collar.obj",
                    mesh: frustum(0.0085, 0.004, 0.045, 0.058),
                    format: Obj,
                },
                Box {
                    sx: 0.004,
                    sy: 0.0018,
                    z0: 0.057,
                    z1: 0.0675,
                },
            ],
        ),
        marker(
            "sharpie_fine",
            "Slim permanent marker: 11 mm barrel, conical tip ending in a 1.2 mm bullet",
            "train",
            0.14,
            0.0055,
            0.011,
            0.55,
            0.20,
            0.0015,
            vec![
                Cyl {
                    r: 0.0055,
                    z0: -0.07,
                    z1: 0.056,
                },
                Mesh {
                    file: "sharpie_fine_tip.stl",
                    mesh: frustum(0.0045, 0.0012, 0.055, 0.069),
                    format: Stl,
                },
                Sphere {
                    r: 0.0012,
                    z: 0.0688,
                },
            ],
        ),
        marker(
            "jumbo_marker",
            "Thick marker with a rubber grip: 24 mm barrel, 10 mm round nib",
            "train",
            0.15,
            0.012,
            0.045,
            0.85,
            0.30,
            0.006,
            vec![
                Cyl {
                    r: 0.012,
                    z0: -0.075,
                    z1: 0.056,
                },
                Mesh {
                    file: "jumbo_marker_collar.obj",
                    mesh: frustum(0.012, 0.0055, 0.055, 0.071),
                    format: Obj,
                },
                Sphere { r: 0.005, z: 0.070 },
            ],
        ),
        marker(
            "hex_marker",
            "Marker with a hexagonal barrel (16 mm across corners, flats against the membranes) \
             and a 3 mm bullet nib",
            "train",
            0.14,
            0.008 * 0.866_025_403_784_438_6,
            0.014,
            0.60,
            0.22,
            0.0025,
            vec![
                Mesh {
                    file: "hex_marker_body.obj",
                    mesh: loft(&hexagon(0.008), -0.07, &hexagon(0.008), 0.056),
                    format: Obj,
                },
                Mesh {
                    file: "hex_marker_tip.obj",
                    mesh: frustum(0.0055, 0.0015, 0.055, 0.0675),
                    format: Obj,
                },
                Sphere {
                    r: 0.0015,
                    z: 0.0685,
                },
            ],
        ),
        marker(
            "bullet_marker",
            "Rubberised marker with a rounded end (a capsule-like barrel, 18 mm) and a 5 mm \
             bullet nib",
            "train",
            0.13,
            0.009,
            0.020,
            0.90,
            0.30,
            0.003,
            vec![
                Sphere {
                    r: 0.009,
                    z: -0.056,
                },
                Cyl {
                    r: 0.009,
                    z0: -0.056,
                    z1: 0.046,
                },
                Mesh {
                    file: "bullet_marker_tip.stl",
                    mesh: frustum(0.009, 0.0028, 0.045, 0.0605),
                    format: Stl,
                },
                Sphere {
                    r: 0.0025,
                    z: 0.0625,
                },
            ],
        ),
        // Markers: test.
        magnetic,
        marker(
            "square_marker",
            "Marker with a square 15 mm barrel and a 4 mm bullet nib",
            "test",
            0.155,
            0.0075,
            0.025,
            0.75,
            0.25,
            0.003,
            vec![
                Box {
                    sx: 0.015,
                    sy: 0.015,
                    z0: -0.0775,
                    z1: 0.056,
                },
                Mesh {
                    file: "square_marker_tip.obj",
                    mesh: frustum(0.0065, 0.002, 0.055, 0.0745),
                    format: Obj,
                },
                Sphere {
                    r: 0.002,
                    z: 0.0755,
                },
            ],
        ),
        marker(
            "tapered_marker",
            "Marker with a barrel tapering from 21 to 15 mm (a CAD export in millimetres) and a \
             4 mm bullet nib",
            "test",
            0.16,
            0.0088,
            0.030,
            0.65,
            0.25,
            0.0035,
            vec![
                Mesh {
                    file: "tapered_marker_body.stl",
                    mesh: mm(frustum(0.0105, 0.0075, -0.08, 0.061)),
                    format: StlMm,
                },
                Mesh {
                    file: "tapered_marker_tip.stl",
                    mesh: mm(frustum(0.0065, 0.002, 0.06, 0.0765)),
                    format: StlMm,
                },
                Sphere { r: 0.002, z: 0.078 },
            ],
        ),
        // Pivoting tools: train.
        pivot(
            "spatula_wood",
            "Wooden spatula: flat 10 x 22 mm handle, 55 mm wide 3 mm thick blade at the contact end",
            "train",
            0.20,
            0.005,
            0.040,
            0.80,
            0.50,
            vec![
                Box {
                    sx: 0.010,
                    sy: 0.022,
                    z0: -0.10,
                    z1: 0.031,
                },
                Box {
                    sx: 0.003,
                    sy: 0.055,
                    z0: 0.03,
                    z1: 0.10,
                },
            ],
        ),
        pivot(
            "spatula_metal",
            "Steel spatula: round 18 mm handle, thin 60 mm wide blade",
            "train",
            0.20,
            0.009,
            0.090,
            0.45,
            0.30,
            vec![
                Cyl {
                    r: 0.009,
                    z0: -0.10,
                    z1: 0.021,
                },
                Box {
                    sx: 0.0015,
                    sy: 0.06,
                    z0: 0.02,
                    z1: 0.10,
                },
            ],
        ),
        pivot(
            "brush",
            "Paint brush: 15 mm handle, flat ferrule, 24 mm wide bristle block at the contact end",
            "train",
            0.18,
            0.0075,
            0.030,
            0.75,
            0.90,
            vec![
                Cyl {
                    r: 0.0075,
                    z0: -0.09,
                    z1: 0.046,
                },
                Box {
                    sx: 0.009,
                    sy: 0.026,
                    z0: 0.045,
                    z1: 0.061,
                },
                Box {
                    sx: 0.011,
                    sy: 0.024,
                    z0: 0.06,
                    z1: 0.09,
                },
            ],
        ),
        pivot(
            "wrench",
            "Chrome flat wrench: 6 x 16 mm handle, 40 mm round head at the contact end",
            "train",
            0.17,
            0.003,
            0.120,
            0.40,
            0.35,
            vec![
                Box {
                    sx: 0.006,
                    sy: 0.016,
                    z0: -0.085,
                    z1: 0.046,
                },
                DiscX {
                    r: 0.02,
                    thickness: 0.008,
                    z: 0.065,
                },
            ],
        ),
        pivot(
            "rod_aluminium",
            "Aluminium rod, 12 mm diameter",
            "train",
            0.18,
            0.006,
            0.055,
            0.40,
            0.30,
            vec![Cyl {
                r: 0.006,
                z0: -0.09,
                z1: 0.09,
            }],
        ),
        // Pivoting tools: test.
        pivot(
            "rod_hex_wood",
            "Hexagonal wooden dowel, 18 mm across corners, flats against the membranes",
            "test",
            0.16,
            0.009 * 0.866_025_403_784_438_6,
            0.025,
            0.85,
            0.55,
            vec![Mesh {
                file: "rod_hex_wood.stl",
                mesh: loft(&hexagon(0.009), -0.08, &hexagon(0.009), 0.08),
                format: Stl,
            }],
        ),
        pivot(
            "spatula_silicone",
            "Silicone spatula: round-ended 20 mm handle, tapered 4 mm blade widening to 50 mm",
            "test",
            0.20,
            0.010,
            0.060,
            1.00,
            0.90,
            vec![
                Sphere { r: 0.01, z: -0.09 },
                Cyl {
                    r: 0.01,
                    z0: -0.09,
                    z1: 0.021,
                },
                Mesh {
                    file: "spatula_silicone_blade.stl",
                    mesh: loft(&rect(0.002, 0.0175), 0.02, &rect(0.002, 0.025), 0.10),
                    format: Stl,
                },
            ],
        ),
        pivot(
            "screwdriver",
            "Flat screwdriver: 25 mm handle with a rounded end, 6 mm shaft, wedge blade",
            "test",
            0.19,
            0.0125,
            0.070,
            0.70,
            0.40,
            vec![
                Sphere {
                    r: 0.0125,
                    z: -0.0825,
                },
                Cyl {
                    r: 0.0125,
                    z0: -0.0825,
                    z1: 0.021,
                },
                Cyl {
                    r: 0.003,
                    z0: 0.02,
                    z1: 0.086,
                },
                Mesh {
                    file: "screwdriver_tip.obj",
                    mesh: loft(&rect(0.0021, 0.0021), 0.085, &rect(0.0004, 0.0025), 0.095),
                    format: Obj,
                },
            ],
        ),
    ]
}

/// The seed of the shipped augmentation tools (`assets/urdf/augment/`).
const AUGMENT_SEED: u64 = 1;
/// How many augmentation tools ship.
const AUGMENT_TOOLS: usize = 32;

/// Procedural pivoting tools that widen the learned models' training data beyond the catalogue's
/// five train tools (docs/learning.md, "Procedural tools in the training data"): a handle, round
/// (3-14 mm radius) or flat (5-18 mm thick, up to 26 mm wide), and three times in four a head at the
/// working end (a blade, a ball or a coaxial disc), 150-230 mm long, 25-120 g of uniform density,
/// friction 0.4-1.0 against the membrane and 0.3-0.9 against surfaces. Built from URDF
/// primitives only, so every file follows docs/formats.md; drawn from `seed`, so the same seed
/// gives the same files. They are `split="train"` tools, kept out of the catalogue's directory:
/// `--tools augment` selects them, and no evaluation uses them.
fn augment_specs(seed: u64, count: usize) -> Vec<Spec> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|i| {
            // Dimensions rounded to 0.1 mm, as a hand-written table would be.
            let mm = |v: f64| (v * 1e4).round() / 1e4;
            let length_m = mm(rng.random_range(0.15..0.23));
            let head_m = if rng.random_bool(0.25) {
                0.0
            } else {
                mm(rng.random_range(0.0..0.4) * length_m)
            };
            let (z_lo, z_split, z_hi) = (-length_m / 2.0, length_m / 2.0 - head_m, length_m / 2.0);
            let mut parts = Vec::new();
            let (grasp_radius_m, section) = if rng.random_bool(0.5) {
                let r = mm(rng.random_range(0.003..0.014));
                parts.push(Part::Cyl {
                    r,
                    z0: z_lo,
                    z1: z_split,
                });
                (r, format!("round {:.0} mm", 2000.0 * r))
            } else {
                let t = mm(rng.random_range(0.005..0.018));
                let w = mm(rng.random_range(t..0.026));
                parts.push(Part::Box {
                    sx: t,
                    sy: w,
                    z0: z_lo,
                    z1: z_split,
                });
                (
                    t / 2.0,
                    format!("flat {:.0} x {:.0} mm", 1000.0 * t, 1000.0 * w),
                )
            };
            let head = if head_m <= 0.0 {
                "no head".to_string()
            } else {
                match rng.random_range(0..3) {
                    0 => {
                        let sx = mm(rng.random_range(0.002..0.006));
                        let sy = mm(rng.random_range(0.02..0.055));
                        parts.push(Part::Box {
                            sx,
                            sy,
                            z0: z_split,
                            z1: z_hi,
                        });
                        format!("a {:.0} x {:.0} mm blade", 1000.0 * sx, 1000.0 * sy)
                    }
                    1 => {
                        let r = mm(rng.random_range(0.006..0.02_f64).min(head_m / 2.0));
                        parts.push(Part::Sphere { r, z: z_hi - r });
                        format!("a {:.0} mm ball", 2000.0 * r)
                    }
                    _ => {
                        let r = mm(rng.random_range(0.008..0.022));
                        parts.push(Part::Cyl {
                            r,
                            z0: z_split,
                            z1: z_hi,
                        });
                        format!("a {:.0} mm disc", 2000.0 * r)
                    }
                }
            };
            let mass_kg: f64 = rng.random_range(0.025..0.12);
            let friction_membrane: f64 = rng.random_range(0.4..1.0);
            let friction_environment: f64 = rng.random_range(0.3..0.9);
            let cent = |v: f64| (v * 100.0).round() / 100.0;
            Spec {
                name: format!("augment_{i}"),
                what: format!(
                    "Procedural pivoting tool {i} of seed {seed}: {section} handle, {head}"
                ),
                kind: "pivot",
                split: "train",
                length_m,
                grasp_radius_m,
                mass_kg: (mass_kg * 1e3).round() / 1e3,
                friction_membrane: cent(friction_membrane),
                friction_environment: cent(friction_environment),
                ink_width_m: None,
                parts,
                point_mass: None,
            }
        })
        .collect()
}

/// `{}` formatting of a float, with `-0` written as `0`.
fn f(v: f64) -> String {
    if v == 0.0 { "0".into() } else { format!("{v}") }
}

/// Computed values: 7 significant digits, round-off below 1e-15 written as `0`.
fn g(v: f64) -> String {
    if v.abs() < 1e-15 {
        "0".into()
    } else {
        format!("{v:.6e}")
    }
}

impl Part {
    /// The URDF `<origin>` and `<geometry>` of this part.
    fn urdf(&self) -> (String, String) {
        match self {
            Part::Cyl { r, z0, z1 } => (
                format!("<origin xyz=\"0 0 {}\"/>", f((z0 + z1) / 2.0)),
                format!("<cylinder radius=\"{}\" length=\"{}\"/>", f(*r), f(z1 - z0)),
            ),
            Part::Box { sx, sy, z0, z1 } => (
                format!("<origin xyz=\"0 0 {}\"/>", f((z0 + z1) / 2.0)),
                format!("<box size=\"{} {} {}\"/>", f(*sx), f(*sy), f(z1 - z0)),
            ),
            Part::Sphere { r, z } => (
                format!("<origin xyz=\"0 0 {}\"/>", f(*z)),
                format!("<sphere radius=\"{}\"/>", f(*r)),
            ),
            Part::DiscX { r, thickness, z } => (
                format!("<origin xyz=\"0 0 {}\" rpy=\"0 {FRAC_PI_2} 0\"/>", f(*z)),
                format!(
                    "<cylinder radius=\"{}\" length=\"{}\"/>",
                    f(*r),
                    f(*thickness)
                ),
            ),
            Part::Mesh { file, format, .. } => {
                let scale = match format {
                    Format::StlMm => " scale=\"0.001 0.001 0.001\"",
                    _ => "",
                };
                (
                    "<origin xyz=\"0 0 0\"/>".into(),
                    format!("<mesh filename=\"package://membrane/meshes/{file}\"{scale}/>"),
                )
            }
        }
    }

    /// The part's mass properties at unit density, in the tool frame.
    fn mass_properties(&self) -> MassProperties {
        let along_z = UnitQuat::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2);
        let along_x = UnitQuat::from_axis_angle(&Vector3::z_axis(), -FRAC_PI_2);
        let at = |z: f64, rot: UnitQuat| Pose3::from_parts(Vector3::new(0.0, 0.0, z).into(), rot);
        let (pose, shape) = match self {
            Part::Cyl { r, z0, z1 } => (
                at((z0 + z1) / 2.0, along_z),
                SharedShape::cylinder((z1 - z0) / 2.0, *r),
            ),
            Part::Box { sx, sy, z0, z1 } => (
                at((z0 + z1) / 2.0, UnitQuat::identity()),
                SharedShape::cuboid(sx / 2.0, sy / 2.0, (z1 - z0) / 2.0),
            ),
            Part::Sphere { r, z } => (at(*z, UnitQuat::identity()), SharedShape::ball(*r)),
            Part::DiscX { r, thickness, z } => {
                (at(*z, along_x), SharedShape::cylinder(thickness / 2.0, *r))
            }
            Part::Mesh { mesh, format, .. } => {
                let m = match format {
                    Format::StlMm => mesh.clone().scaled(Vector3::repeat(0.001)),
                    _ => mesh.clone(),
                };
                return MassProperties::from_trimesh(1.0, &m.vertices, &m.triangles);
            }
        };
        shape.mass_properties(1.0).transform_by(&pose)
    }
}

/// Every generated file, relative to the assets directory, with its contents. The bubble's
/// rest shape follows the gripper URDF (`urdf/gripper.urdf` under `assets_dir()`).
pub fn generate() -> anyhow::Result<Vec<(PathBuf, Vec<u8>)>> {
    let mut files = Vec::new();
    let bubble = membrane_scene::GripperModel::load_default()?.bubble;
    let rest = bubble_rest(
        bubble.semi_axis_long_m,
        bubble.semi_axis_short_m,
        bubble.apex_height_m,
    );
    files.push((
        PathBuf::from("meshes/bubble_rest.stl"),
        rest.to_stl_binary("membrane: Soft Bubble rest shape (generate_assets)"),
    ));
    for spec in augment_specs(AUGMENT_SEED, AUGMENT_TOOLS) {
        files.push((
            PathBuf::from(format!("urdf/augment/{}.urdf", spec.name)),
            tool_urdf(&spec).into_bytes(),
        ));
    }
    for spec in specs() {
        files.push((
            PathBuf::from(format!("urdf/tools/{}.urdf", spec.name)),
            tool_urdf(&spec).into_bytes(),
        ));
        for part in &spec.parts {
            if let Part::Mesh { file, mesh, format } = part {
                let header = format!("membrane: {} (generate_assets)", spec.name);
                let bytes = match format {
                    Format::Obj => mesh.to_obj(&header).into_bytes(),
                    Format::Stl | Format::StlMm => mesh.to_stl_binary(&header),
                };
                files.push((PathBuf::from(format!("meshes/{file}")), bytes));
            }
        }
    }
    Ok(files)
}

fn tool_urdf(spec: &Spec) -> String {
    // Uniform density over the shapes, scaled so that shapes plus point mass weigh mass_kg.
    let unit: MassProperties = spec.parts.iter().map(Part::mass_properties).sum();
    let point = spec.point_mass.as_ref();
    let shapes_mass = spec.mass_kg - point.map_or(0.0, |p| p.mass_kg);
    let mut mp = unit;
    mp.set_mass(shapes_mass, true);
    if let Some(p) = point {
        mp += MassProperties::new(Point3::new(0.0, 0.0, p.z_m), p.mass_kg, Vector3::zeros());
    }
    let com = mp.local_com;
    let rot = mp.principal_inertia_local_frame.to_rotation_matrix();
    let inertia: Matrix3 =
        rot.matrix() * Matrix3::from_diagonal(&mp.principal_inertia()) * rot.matrix().transpose();

    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str(&format!(
        "<!--\n  {}.\n  Generated by crates/scene/examples/generate_assets.rs: edit the table there.\n  Tool frame: origin on the axis at mid-length, z towards the working \
         end, x along the grasp axis.\n-->\n",
        spec.what
    ));
    s.push_str(&format!(
        "<robot name=\"{}\" xmlns:membrane=\"{}\">\n",
        spec.name,
        membrane_scene::MEMBRANE_NS
    ));
    s.push_str(&format!(
        "  <membrane:tool kind=\"{}\" split=\"{}\" friction_membrane=\"{}\" \
         friction_environment=\"{}\"\n                 length=\"{}\" grasp_radius=\"{}\"/>\n",
        spec.kind,
        spec.split,
        f(spec.friction_membrane),
        f(spec.friction_environment),
        f(spec.length_m),
        f(spec.grasp_radius_m)
    ));
    if let Some(ink) = spec.ink_width_m {
        s.push_str(&format!(
            "  <membrane:marker tip=\"0 0 {}\" ink_width=\"{}\"/>\n",
            f(spec.length_m / 2.0),
            f(ink)
        ));
    }
    s.push_str(&format!("  <link name=\"{}\">\n", spec.name));
    s.push_str(&format!(
        "    <inertial>\n      <origin xyz=\"{} {} {}\"/>\n      <mass value=\"{}\"/>\n      \
         <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n    \
         </inertial>\n",
        g(com.x),
        g(com.y),
        g(com.z),
        f(spec.mass_kg),
        g(inertia[(0, 0)]),
        g(inertia[(0, 1)]),
        g(inertia[(0, 2)]),
        g(inertia[(1, 1)]),
        g(inertia[(1, 2)]),
        g(inertia[(2, 2)])
    ));
    for part in &spec.parts {
        let (origin, geometry) = part.urdf();
        for tag in ["visual", "collision"] {
            s.push_str(&format!(
                "    <{tag}>\n      {origin}\n      <geometry>{geometry}</geometry>\n    </{tag}>\n"
            ));
        }
    }
    s.push_str("  </link>\n</robot>\n");
    s
}

/// Writes the generated files under `dir`.
pub fn write_all(dir: &Path) -> anyhow::Result<usize> {
    let files = generate()?;
    for (rel, bytes) in &files {
        let path = dir.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::write(path, bytes)?;
    }
    Ok(files.len())
}

#[allow(dead_code)]
fn run() -> anyhow::Result<()> {
    let dir = std::env::args_os()
        .nth(1)
        .map_or_else(membrane_scene::assets_dir, PathBuf::from);
    let n = anyhow::Context::with_context(write_all(&dir), || {
        format!("writing the assets under {}", dir.display())
    })?;
    outln!("wrote {n} files under {}", dir.display());
    Ok(())
}

#[allow(dead_code)]
fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
