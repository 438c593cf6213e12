//! Triangle meshes: reading and writing Wavefront OBJ and STL (binary and ASCII).
//!
//! Only geometry is read: OBJ through `tobj` (every object, polygons fanned into triangles,
//! materials ignored) and STL through `stl_io` (binary or ASCII, vertices welded). On top of
//! the readers this module checks what the simulator and the observation model rely on: finite
//! vertices, at least one triangle, and for collision meshes ([`Mesh::check_closed_outward`]) a
//! closed surface wound outward. Vertices are in the file's units; the URDF `scale` attribute
//! converts them.
//!
//! The mesh is generic over its coordinate scalar: `f64` (the default: the scene, the simulator,
//! the observation model) or `f32` (the learned models' point clouds, `membrane-dynamics`'s
//! procedural and ModelNet40 shapes). [`SurfaceSampler`] is the one area-weighted sampler of a
//! triangle surface in the workspace: independent points ([`SurfaceSampler::sample`], for the
//! tools' surface points and PointNet's clouds) or points at about a spacing
//! ([`SurfaceSampler::sample_at_spacing`], for the observation model's searchable clouds).

use std::path::Path;

use membrane_core::math::{Point3, Vector3};
use nalgebra::{RealField, Scalar};
use rand::Rng;
use rand::distr::{Distribution, StandardUniform};

use crate::{Error, Result};

/// An indexed triangle mesh, with coordinates of type `T` (`f64` unless named).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh<T: Scalar = f64> {
    /// Vertex positions.
    pub vertices: Vec<nalgebra::Point3<T>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl<T: Scalar> Mesh<T> {
    /// Appends another mesh (its indices shifted past this one's vertices).
    pub fn merge(&mut self, other: &Mesh<T>) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }
}

impl<T> Mesh<T>
where
    T: RealField + Copy + Into<f64>,
    StandardUniform: Distribution<T>,
{
    /// The area-weighted sampler of this mesh's surface; an error if a triangle indexes past
    /// the vertices or the surface has no (finite) area.
    pub fn sampler(&self) -> Result<SurfaceSampler<'_, T>> {
        SurfaceSampler::new(&self.vertices, &self.triangles)
    }
}

/// Area-weighted sampling on the surface of a triangle mesh (vertices and index triples),
/// seeded by the caller's random number generator. Each triangle's area is computed once, in
/// the mesh's scalar, and accumulated in `f64`.
#[derive(Debug, Clone)]
pub struct SurfaceSampler<'a, T: Scalar> {
    vertices: &'a [nalgebra::Point3<T>],
    triangles: &'a [[u32; 3]],
    /// Area of each triangle.
    areas: Vec<f64>,
    /// Running sum of `areas`.
    cumulative: Vec<f64>,
}

impl<'a, T> SurfaceSampler<'a, T>
where
    T: RealField + Copy + Into<f64>,
    StandardUniform: Distribution<T>,
{
    /// A sampler of the surface of `triangles` over `vertices`; an error if a triangle indexes
    /// past the vertices or the surface has no (finite) area.
    pub fn new(vertices: &'a [nalgebra::Point3<T>], triangles: &'a [[u32; 3]]) -> Result<Self> {
        if let Some(t) = triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= vertices.len()))
        {
            return Err(Error::InvalidParameter {
                field: "mesh".into(),
                reason: format!("triangle {t:?} indexes past {} vertices", vertices.len()),
            });
        }
        let half = T::from_subset(&0.5);
        let mut areas = Vec::with_capacity(triangles.len());
        let mut cumulative = Vec::with_capacity(triangles.len());
        let mut total = 0.0f64;
        for t in triangles {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let area: f64 = (half * (b - a).cross(&(c - a)).norm()).into();
            total += area;
            areas.push(area);
            cumulative.push(total);
        }
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::InvalidParameter {
                field: "mesh".into(),
                reason: format!("the surface has no finite area (total {total:e})"),
            });
        }
        Ok(Self {
            vertices,
            triangles,
            areas,
            cumulative,
        })
    }

    /// Total surface area, in the mesh's units squared.
    pub fn area(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// One point uniform by area: a triangle drawn by area, then uniform barycentric
    /// coordinates on it (three draws from `rng`).
    pub fn sample_one<R: Rng + ?Sized>(&self, rng: &mut R) -> nalgebra::Point3<T> {
        let u = rng.random::<f64>() * self.area();
        let i = self
            .cumulative
            .partition_point(|&c| c <= u)
            .min(self.triangles.len() - 1);
        self.point_on(i, rng)
    }

    /// `n` independent points uniform by area.
    pub fn sample<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<nalgebra::Point3<T>> {
        (0..n).map(|_| self.sample_one(rng)).collect()
    }

    /// The vertices, then on each triangle `area / spacing^2` points (the fractional part of
    /// the count drawn at random): a cloud about `spacing` apart that covers every triangle,
    /// however small.
    pub fn sample_at_spacing<R: Rng + ?Sized>(
        &self,
        spacing: f64,
        rng: &mut R,
    ) -> Vec<nalgebra::Point3<T>> {
        let spacing2 = spacing * spacing;
        let mut out = self.vertices.to_vec();
        for (i, area) in self.areas.iter().enumerate() {
            let expected = area / spacing2;
            let mut n = expected.floor() as usize;
            if rng.random::<f64>() < expected - expected.floor() {
                n += 1;
            }
            for _ in 0..n {
                out.push(self.point_on(i, rng));
            }
        }
        out
    }

    /// A uniform point on triangle `i`.
    fn point_on<R: Rng + ?Sized>(&self, i: usize, rng: &mut R) -> nalgebra::Point3<T> {
        let [a, b, c] = self.triangles[i].map(|j| self.vertices[j as usize]);
        let (mut s, mut r) = (rng.random::<T>(), rng.random::<T>());
        if s + r > T::one() {
            s = T::one() - s;
            r = T::one() - r;
        }
        a + (b - a) * s + (c - a) * r
    }
}

fn load_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Load {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

impl Mesh {
    /// Reads an `.obj` or `.stl` file (by extension, case-insensitive).
    pub fn read(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let bytes = std::fs::read(path).map_err(|e| load_err(path, format!("cannot read: {e}")))?;
        let mesh = match ext.as_deref() {
            Some("obj") => Self::parse_obj(path, &bytes)?,
            Some("stl") => Self::parse_stl(path, &bytes)?,
            _ => {
                return Err(load_err(
                    path,
                    "unsupported mesh format; supported: .obj, .stl",
                ));
            }
        };
        if mesh.triangles.is_empty() {
            return Err(load_err(path, "mesh has no triangles"));
        }
        Ok(mesh)
    }

    /// OBJ through `tobj`: every object and group, polygons fanned into triangles.
    fn parse_obj(path: &Path, bytes: &[u8]) -> Result<Self> {
        let options = tobj::LoadOptions {
            triangulate: true,
            ..tobj::LoadOptions::default()
        };
        // Geometry only: material libraries are not read.
        let no_materials = |_: &Path| Err(tobj::LoadError::OpenFileFailed);
        let (models, _) =
            tobj::load_obj_buf(&mut std::io::Cursor::new(bytes), &options, no_materials)
                .map_err(|e| load_err(path, format!("bad obj: {e}")))?;
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for model in &models {
            let mesh = &model.mesh;
            let offset = u32::try_from(vertices.len())
                .map_err(|_| load_err(path, "more than 2^32 vertices"))?;
            for p in mesh.positions.chunks_exact(3) {
                vertices.push(Point3::new(p[0], p[1], p[2]));
            }
            let n = mesh.positions.len() / 3;
            for t in mesh.indices.chunks_exact(3) {
                if t.iter().any(|&i| i as usize >= n) {
                    return Err(load_err(
                        path,
                        format!("object {:?}: face index out of range", model.name),
                    ));
                }
                triangles.push([offset + t[0], offset + t[1], offset + t[2]]);
            }
        }
        Self::checked(path, vertices, triangles)
    }

    /// STL (binary or ASCII) through `stl_io`, vertices welded by their exact coordinates.
    fn parse_stl(path: &Path, bytes: &[u8]) -> Result<Self> {
        // A binary STL's size is fixed by its triangle count; ASCII files start with "solid".
        let binary_size_ok = bytes.len() >= 84 && {
            let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
            n.checked_mul(50).and_then(|b| b.checked_add(84)) == Some(bytes.len())
        };
        if !binary_size_ok && !bytes.starts_with(b"solid") {
            return Err(load_err(
                path,
                "not an stl file (binary size does not match its triangle count, no ascii header)",
            ));
        }
        let mesh = stl_io::read_stl(&mut std::io::Cursor::new(bytes))
            .map_err(|e| load_err(path, format!("not a readable stl file: {e}")))?;
        let vertices = mesh
            .vertices
            .iter()
            .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
            .collect();
        let triangles = mesh
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect();
        Self::checked(path, vertices, triangles)
    }

    /// The parsed mesh, if its vertices are finite.
    fn checked(path: &Path, vertices: Vec<Point3>, triangles: Vec<[u32; 3]>) -> Result<Self> {
        if let Some(i) = vertices
            .iter()
            .position(|v| !v.coords.iter().all(|c| c.is_finite()))
        {
            return Err(load_err(
                path,
                format!("vertex {} is not finite: {}", i + 1, vertices[i]),
            ));
        }
        Ok(Self {
            vertices,
            triangles,
        })
    }

    /// Checks that the mesh is closed and wound outward: with vertices welded by their exact
    /// coordinates every edge is shared by exactly two triangles that run along it in opposite
    /// directions, and the enclosed (signed) volume is positive. The error says what is wrong.
    pub fn check_closed_outward(&self) -> std::result::Result<(), String> {
        use std::collections::HashMap;
        let mut welded: HashMap<[u64; 3], u32> = HashMap::new();
        let ids: Vec<u32> = self
            .vertices
            .iter()
            .map(|v| {
                let key = [v.x, v.y, v.z].map(|c| (c + 0.0).to_bits());
                let next = welded.len() as u32;
                *welded.entry(key).or_insert(next)
            })
            .collect();
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| ids[i as usize]);
            for e in [(a, b), (b, c), (c, a)] {
                *edges.entry(e).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            if n != 1 || edges.get(&(b, a)) != Some(&1) {
                let reason = if n > 1 {
                    "is run along the same way by two triangles (inconsistent winding)"
                } else {
                    "has no neighbour on its other side (the mesh is open)"
                };
                return Err(format!("an edge {reason}"));
            }
        }
        let volume = self.signed_volume();
        if volume.is_nan() || volume <= 0.0 {
            return Err(format!(
                "the triangles face inward (counter-clockwise seen from outside is outward); the \
                 signed volume is {volume:e}"
            ));
        }
        Ok(())
    }

    /// Multiplies every vertex coordinate by `scale` (per axis).
    pub fn scaled(mut self, scale: Vector3) -> Self {
        for v in &mut self.vertices {
            v.coords.component_mul_assign(&scale);
        }
        self
    }

    /// Total surface area, m^2 (in the mesh's units squared).
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| self.triangle_normal(t).norm() * 0.5)
            .sum()
    }

    /// Signed enclosed volume (divergence theorem): positive for a closed mesh with outward
    /// winding, in the mesh's units cubed.
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    fn triangle_normal(&self, t: &[u32; 3]) -> Vector3 {
        let [a, b, c] = t.map(|i| self.vertices[i as usize]);
        (b - a).cross(&(c - a))
    }

    /// The mesh as Wavefront OBJ text (vertices with 9 significant digits).
    pub fn to_obj(&self, comment: &str) -> String {
        let mut s = String::new();
        for line in comment.lines() {
            s.push_str("# ");
            s.push_str(line);
            s.push('\n');
        }
        for v in &self.vertices {
            s.push_str(&format!("v {:.9} {:.9} {:.9}\n", v.x, v.y, v.z));
        }
        for t in &self.triangles {
            s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
        }
        s
    }

    /// The mesh as binary STL through `stl_io` (`f32` coordinates, facet normals from the
    /// winding), with `header` (up to 80 bytes) as the file's free-text header.
    pub fn to_stl_binary(&self, header: &str) -> Vec<u8> {
        let f = |v: Vector3| stl_io::Vector::new([v.x as f32, v.y as f32, v.z as f32]);
        let triangles: Vec<stl_io::Triangle> = self
            .triangles
            .iter()
            .map(|t| {
                let n = self.triangle_normal(t);
                let n = if n.norm() > 0.0 { n.normalize() } else { n };
                stl_io::Triangle {
                    normal: f(n),
                    vertices: t.map(|i| f(self.vertices[i as usize].coords)),
                }
            })
            .collect();
        let mut out = Vec::new();
        stl_io::write_stl(&mut out, triangles.iter()).expect("writing STL into memory cannot fail");
        // stl_io leaves the 80-byte header zeroed: put the text in.
        for (o, b) in out.iter_mut().zip(header.bytes().take(80)) {
            *o = b;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Mesh {
        Mesh {
            vertices: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    #[test]
    fn obj_and_stl_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let m = tetra();
        let obj = dir.path().join("t.obj");
        std::fs::write(&obj, m.to_obj("tetra")).unwrap();
        // The same triangles, corner by corner (the reader may number the vertices anew).
        let corners = |m: &Mesh| -> Vec<[Point3; 3]> {
            m.triangles
                .iter()
                .map(|t| t.map(|i| m.vertices[i as usize]))
                .collect()
        };
        assert_eq!(corners(&Mesh::read(&obj).unwrap()), corners(&m));
        let stl = dir.path().join("t.STL");
        std::fs::write(&stl, m.to_stl_binary("tetra")).unwrap();
        let back = Mesh::read(&stl).unwrap();
        assert_eq!(corners(&back), corners(&m));
        assert_eq!(back.vertices.len(), 4, "welded");
        assert!((back.area() - m.area()).abs() < 1e-6);
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
                     vertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        let stl = dir.path().join("a.stl");
        std::fs::write(&stl, ascii).unwrap();
        assert!((Mesh::read(&stl).unwrap().area() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn closed_outward_meshes_pass_and_others_say_why() {
        assert_eq!(tetra().check_closed_outward(), Ok(()));
        let mut open = tetra();
        open.triangles.pop();
        assert!(open.check_closed_outward().unwrap_err().contains("open"));
        let mut flipped = tetra();
        flipped.triangles[0].swap(1, 2);
        assert!(
            flipped
                .check_closed_outward()
                .unwrap_err()
                .contains("winding")
        );
        let mut inward = tetra();
        inward.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        assert!(
            inward
                .check_closed_outward()
                .unwrap_err()
                .contains("inward")
        );
        // Split vertices at the same place (as in an STL soup) are welded.
        let mut soup = tetra();
        soup.vertices = soup
            .triangles
            .iter()
            .flat_map(|t| t.map(|i| soup.vertices[i as usize]))
            .collect();
        soup.triangles = (0..4).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
        assert_eq!(soup.check_closed_outward(), Ok(()));
    }

    #[test]
    fn bad_meshes_name_the_file_and_the_fault() {
        let dir = tempfile::tempdir().unwrap();
        let obj = dir.path().join("bad.obj");
        std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nf 1 2 7\n").unwrap();
        let e = Mesh::read(&obj).unwrap_err().to_string();
        assert!(e.contains("bad.obj") && e.contains("out of bounds"), "{e}");
        std::fs::write(&obj, "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n").unwrap();
        let e = Mesh::read(&obj).unwrap_err().to_string();
        assert!(
            e.contains("bad.obj") && e.contains("vertex 2 is not finite"),
            "{e}"
        );
        let stl = dir.path().join("bad.stl");
        std::fs::write(&stl, [1u8; 90]).unwrap();
        let e = Mesh::read(&stl).unwrap_err().to_string();
        assert!(e.contains("bad.stl") && e.contains("not an stl"), "{e}");
        // A truncated binary file with a header that matches no size.
        let mut short = tetra().to_stl_binary("t");
        short.truncate(short.len() - 10);
        std::fs::write(&stl, &short).unwrap();
        assert!(Mesh::read(&stl).is_err());
        let ply = dir.path().join("x.ply");
        std::fs::write(&ply, "ply").unwrap();
        assert!(
            Mesh::read(&ply)
                .unwrap_err()
                .to_string()
                .contains("supported")
        );
    }

    /// Two triangles in the z = 0 plane: one of area 0.5 at x in [0, 1], one of area 1.5 at
    /// x in [2, 5].
    fn two_triangles() -> Mesh {
        Mesh {
            vertices: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(2.0, 0.0, 0.0),
                Point3::new(5.0, 0.0, 0.0),
                Point3::new(2.0, 1.0, 0.0),
            ],
            triangles: vec![[0, 1, 2], [3, 4, 5]],
        }
    }

    #[test]
    fn sampler_is_uniform_by_area_and_on_the_triangles() {
        use rand::SeedableRng;
        let m = two_triangles();
        let sampler = m.sampler().unwrap();
        assert!((sampler.area() - 2.0).abs() < 1e-12);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let points = sampler.sample(20_000, &mut rng);
        let mut on_big = 0;
        for p in &points {
            assert_eq!(p.z, 0.0);
            // Inside one of the triangles (x + y <= 1, or (x - 2) / 3 + y <= 1 right of x = 2).
            if p.x >= 2.0 {
                on_big += 1;
                assert!((p.x - 2.0) / 3.0 + p.y <= 1.0 + 1e-12 && p.y >= 0.0, "{p}");
            } else {
                assert!(p.x + p.y <= 1.0 + 1e-12 && p.x >= 0.0 && p.y >= 0.0, "{p}");
            }
        }
        // Three quarters of the area: binomial standard deviation about 0.003.
        let share = on_big as f64 / points.len() as f64;
        assert!((share - 0.75).abs() < 0.015, "{share}");
        // Uniform on the big triangle: its centroid is (3, 1/3).
        let big: Vec<_> = points.iter().filter(|p| p.x >= 2.0).collect();
        let mean_x = big.iter().map(|p| p.x).sum::<f64>() / big.len() as f64;
        let mean_y = big.iter().map(|p| p.y).sum::<f64>() / big.len() as f64;
        assert!((mean_x - 3.0).abs() < 0.03 && (mean_y - 1.0 / 3.0).abs() < 0.01);
        // Same seed, same points.
        let mut again = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        assert_eq!(sampler.sample(20_000, &mut again), points);
    }

    #[test]
    fn spacing_sampler_keeps_the_vertices_and_the_density() {
        use rand::SeedableRng;
        let m = two_triangles();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let spacing = 0.05;
        let points = m.sampler().unwrap().sample_at_spacing(spacing, &mut rng);
        assert_eq!(&points[..6], &m.vertices[..]);
        // 2.0 / 0.05^2 = 800 expected samples, each triangle's count within one of its share.
        let small = points[6..].iter().filter(|p| p.x < 2.0).count();
        let big = points.len() - 6 - small;
        assert!(
            (199..=201).contains(&small) && (599..=601).contains(&big),
            "{small} {big}"
        );
    }

    #[test]
    fn sampler_rejects_bad_indices_and_empty_surfaces() {
        let mut m = two_triangles();
        m.triangles.push([0, 1, 9]);
        let e = m.sampler().unwrap_err().to_string();
        assert!(e.contains("indexes past 6 vertices"), "{e}");
        let flat = Mesh {
            vertices: vec![Point3::origin(); 3],
            triangles: vec![[0, 1, 2]],
        };
        assert!(
            flat.sampler()
                .unwrap_err()
                .to_string()
                .contains("no finite area")
        );
        let f32_mesh = Mesh::<f32> {
            vertices: vec![nalgebra::Point3::new(0.0, 0.0, 0.0); 2],
            triangles: vec![[0, 1, 1]],
        };
        assert!(f32_mesh.sampler().is_err());
    }
}
