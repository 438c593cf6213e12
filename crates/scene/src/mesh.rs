//! Triangle meshes: reading and writing Wavefront OBJ and STL (binary and ASCII).
//!
//! Only geometry is read: OBJ `v` and `f` records (polygons are fanned into triangles, `v/vt/vn`
//! indices and negative indices accepted, everything else ignored) and STL facets. Vertices are
//! in the file's units; the URDF `scale` attribute converts them.

use std::path::Path;

use membrane_core::math::{Point3, Vector3};

use crate::{Error, Result};

/// An indexed triangle mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<Point3>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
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

    fn parse_obj(path: &Path, bytes: &[u8]) -> Result<Self> {
        let text = std::str::from_utf8(bytes).map_err(|_| load_err(path, "obj is not utf-8"))?;
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let lineno = i + 1;
            let mut it = line.split_whitespace();
            match it.next() {
                Some("v") => {
                    let c: Vec<f64> = it
                        .take(3)
                        .map(str::parse::<f64>)
                        .collect::<std::result::Result<_, _>>()
                        .map_err(|_| load_err(path, format!("line {lineno}: bad vertex")))?;
                    if c.len() != 3 || c.iter().any(|v| !v.is_finite()) {
                        return Err(load_err(path, format!("line {lineno}: bad vertex")));
                    }
                    vertices.push(Point3::new(c[0], c[1], c[2]));
                }
                Some("f") => {
                    let mut idx = Vec::new();
                    for tok in it {
                        let first = tok.split('/').next().unwrap_or("");
                        let k: i64 = first.parse().map_err(|_| {
                            load_err(path, format!("line {lineno}: bad face index {tok:?}"))
                        })?;
                        let n = vertices.len() as i64;
                        let k0 = if k < 0 { n + k } else { k - 1 };
                        if k == 0 || k0 < 0 || k0 >= n {
                            return Err(load_err(
                                path,
                                format!("line {lineno}: face index {k} out of range 1..={n}"),
                            ));
                        }
                        idx.push(k0 as u32);
                    }
                    if idx.len() < 3 {
                        return Err(load_err(
                            path,
                            format!("line {lineno}: face with fewer than 3 vertices"),
                        ));
                    }
                    for w in 1..idx.len() - 1 {
                        triangles.push([idx[0], idx[w], idx[w + 1]]);
                    }
                }
                _ => {}
            }
        }
        Ok(Self {
            vertices,
            triangles,
        })
    }

    fn parse_stl(path: &Path, bytes: &[u8]) -> Result<Self> {
        // A binary STL's size is fixed by its triangle count; ASCII files start with "solid"
        // but so do some binary ones, hence the size test first.
        if bytes.len() >= 84 {
            let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
            if n.checked_mul(50).and_then(|b| b.checked_add(84)) == Some(bytes.len()) {
                return Ok(Self::parse_stl_binary(bytes, n));
            }
        }
        if bytes.starts_with(b"solid") {
            return Self::parse_stl_ascii(path, bytes);
        }
        Err(load_err(
            path,
            "not an stl file (binary size does not match its triangle count, no ascii header)",
        ))
    }

    fn parse_stl_binary(bytes: &[u8], n: usize) -> Self {
        let f = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let mut vertices = Vec::with_capacity(3 * n);
        let mut triangles = Vec::with_capacity(n);
        for t in 0..n {
            let base = 84 + 50 * t + 12;
            for k in 0..3 {
                let o = base + 12 * k;
                vertices.push(Point3::new(
                    f64::from(f(o)),
                    f64::from(f(o + 4)),
                    f64::from(f(o + 8)),
                ));
            }
            let i = (3 * t) as u32;
            triangles.push([i, i + 1, i + 2]);
        }
        Self {
            vertices,
            triangles,
        }
    }

    fn parse_stl_ascii(path: &Path, bytes: &[u8]) -> Result<Self> {
        let text = std::str::from_utf8(bytes).map_err(|_| load_err(path, "stl is not utf-8"))?;
        let mut vertices = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let mut it = line.split_whitespace();
            if it.next() == Some("vertex") {
                let c: Vec<f64> = it
                    .take(3)
                    .map(str::parse::<f64>)
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| load_err(path, format!("line {}: bad vertex", i + 1)))?;
                if c.len() != 3 || c.iter().any(|v| !v.is_finite()) {
                    return Err(load_err(path, format!("line {}: bad vertex", i + 1)));
                }
                vertices.push(Point3::new(c[0], c[1], c[2]));
            }
        }
        if vertices.len() % 3 != 0 {
            return Err(load_err(path, "vertex count is not a multiple of 3"));
        }
        let triangles = (0..vertices.len() as u32 / 3)
            .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
            .collect();
        Ok(Self {
            vertices,
            triangles,
        })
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

    /// The mesh as binary STL (`f32` coordinates, facet normals from the winding).
    pub fn to_stl_binary(&self, header: &str) -> Vec<u8> {
        let mut out = vec![0u8; 80];
        for (o, b) in out.iter_mut().zip(header.bytes()) {
            *o = b;
        }
        out.extend_from_slice(&(self.triangles.len() as u32).to_le_bytes());
        for t in &self.triangles {
            let n = self.triangle_normal(t);
            let n = if n.norm() > 0.0 { n.normalize() } else { n };
            for c in [n.x, n.y, n.z] {
                out.extend_from_slice(&(c as f32).to_le_bytes());
            }
            for &i in t {
                let v = self.vertices[i as usize];
                for c in [v.x, v.y, v.z] {
                    out.extend_from_slice(&(c as f32).to_le_bytes());
                }
            }
            out.extend_from_slice(&0u16.to_le_bytes());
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
        assert_eq!(Mesh::read(&obj).unwrap(), m);
        let stl = dir.path().join("t.STL");
        std::fs::write(&stl, m.to_stl_binary("tetra")).unwrap();
        let back = Mesh::read(&stl).unwrap();
        assert_eq!(back.triangles.len(), 4);
        assert!((back.area() - m.area()).abs() < 1e-6);
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
                     vertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        let stl = dir.path().join("a.stl");
        std::fs::write(&stl, ascii).unwrap();
        assert!((Mesh::read(&stl).unwrap().area() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_meshes_name_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let obj = dir.path().join("bad.obj");
        std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nf 1 2 7\n").unwrap();
        let e = Mesh::read(&obj).unwrap_err().to_string();
        assert!(e.contains("bad.obj") && e.contains("line 3"), "{e}");
        let stl = dir.path().join("bad.stl");
        std::fs::write(&stl, [1u8; 90]).unwrap();
        let e = Mesh::read(&stl).unwrap_err().to_string();
        assert!(e.contains("bad.stl") && e.contains("not an stl"), "{e}");
        let ply = dir.path().join("x.ply");
        std::fs::write(&ply, "ply").unwrap();
        assert!(
            Mesh::read(&ply)
                .unwrap_err()
                .to_string()
                .contains("supported")
        );
    }
}
