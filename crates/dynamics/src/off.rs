//! The OFF mesh format and the ModelNet40 directory layout
//! (`ROOT/<class>/{train,test}/<class>_NNNN.off`).
//!
//! OFF: an `OFF` header line (ModelNet's files sometimes run the counts into it, `OFF490 518 0`),
//! then `vertices faces edges`, the vertex lines `x y z`, the face lines `n i0 .. i(n-1)`
//! (polygons are fanned into triangles). `#` starts a comment; blank lines are skipped.

use std::path::Path;

use crate::shapes::{Mesh, ShapeSet};
use crate::{Error, Result};

/// Parses OFF text; `path` names the source in errors.
pub fn parse_off(text: &str, path: &str) -> Result<Mesh> {
    let err = |line: usize, reason: String| Error::Off {
        path: path.to_string(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let (line_no, header) = lines
        .next()
        .ok_or_else(|| err(1, "empty file, expected an OFF header".into()))?;
    let rest = header
        .strip_prefix("OFF")
        .ok_or_else(|| err(line_no, format!("expected `OFF`, found {header:?}")))?
        .trim();
    let (counts_line, counts) = if rest.is_empty() {
        lines
            .next()
            .ok_or_else(|| err(line_no + 1, "missing the vertex/face count line".into()))?
    } else {
        (line_no, rest)
    };
    let nums: Vec<&str> = counts.split_whitespace().collect();
    if nums.len() < 2 {
        return Err(err(
            counts_line,
            format!("expected `vertices faces edges`, found {counts:?}"),
        ));
    }
    let parse_count = |s: &str| {
        s.parse::<usize>().map_err(|_| {
            err(
                counts_line,
                format!("count {s:?} is not a non-negative integer"),
            )
        })
    };
    let (nv, nf) = (parse_count(nums[0])?, parse_count(nums[1])?);
    // Bound the reservation by the text size so a lying header cannot exhaust memory.
    let mut mesh = Mesh {
        vertices: Vec::with_capacity(nv.min(text.len() / 6 + 1)),
        triangles: Vec::with_capacity(nf.min(text.len() / 6 + 1)),
    };
    for k in 0..nv {
        let (line, l) = lines
            .next()
            .ok_or_else(|| err(counts_line, format!("file ends after {k} of {nv} vertices")))?;
        let v: Vec<f32> = l
            .split_whitespace()
            .take(3)
            .map(|s| s.parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                err(
                    line,
                    format!("vertex {k}: expected three numbers, found {l:?}"),
                )
            })?;
        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
            return Err(err(
                line,
                format!("vertex {k}: expected three finite numbers, found {l:?}"),
            ));
        }
        mesh.vertices.push(nalgebra::Point3::new(v[0], v[1], v[2]));
    }
    for k in 0..nf {
        let (line, l) = lines
            .next()
            .ok_or_else(|| err(counts_line, format!("file ends after {k} of {nf} faces")))?;
        let idx: Vec<usize> = l
            .split_whitespace()
            .map(|s| s.parse::<usize>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| err(line, format!("face {k}: expected integers, found {l:?}")))?;
        let (&n, rest) = idx
            .split_first()
            .ok_or_else(|| err(line, format!("face {k}: empty line")))?;
        if n < 3 || rest.len() < n {
            return Err(err(
                line,
                format!("face {k}: needs at least 3 of {n} vertex indices"),
            ));
        }
        if let Some(&bad) = rest[..n].iter().find(|&&i| i >= nv) {
            return Err(err(
                line,
                format!("face {k}: vertex index {bad} past {nv} vertices"),
            ));
        }
        for j in 1..n - 1 {
            mesh.triangles
                .push([rest[0] as u32, rest[j] as u32, rest[j + 1] as u32]);
        }
    }
    Ok(mesh)
}

/// Reads and parses one OFF file.
pub fn read_off(path: &Path) -> Result<Mesh> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_off(&text, &path.display().to_string())
}

/// Which ModelNet split to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelNetSplit {
    /// `train/` folders.
    Train,
    /// `test/` folders.
    Test,
}

/// Loads ModelNet (any class count) from its OFF layout: classes are the sorted sub-folders of
/// `root`, at most `max_per_class` files per class (sorted by name), each sampled into
/// `points` points (seeded), centred and scaled to a radius drawn in 0.05-0.15 m so that the
/// clouds sit at the scale of the tools (see [`crate::pointnet`]).
pub fn load_modelnet(
    root: &Path,
    split: ModelNetSplit,
    max_per_class: usize,
    points: usize,
    seed: u64,
) -> Result<ShapeSet> {
    use rand::{Rng, SeedableRng};
    let io = |path: &Path, source| Error::Io {
        path: path.display().to_string(),
        source,
    };
    let mut classes: Vec<String> = std::fs::read_dir(root)
        .map_err(|e| io(root, e))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    classes.sort();
    if classes.is_empty() {
        return Err(Error::Dataset {
            reason: format!(
                "{}: no class folders (expected ROOT/<class>/train/*.off)",
                root.display()
            ),
        });
    }
    let sub = match split {
        ModelNetSplit::Train => "train",
        ModelNetSplit::Test => "test",
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut set = ShapeSet {
        classes: classes.clone(),
        ..ShapeSet::default()
    };
    for (label, class) in classes.iter().enumerate() {
        let dir = root.join(class).join(sub);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .map_err(|e| io(&dir, e))?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("off")))
            .collect();
        files.sort();
        for file in files.into_iter().take(max_per_class) {
            let mesh = read_off(&file)?;
            let mut cloud =
                crate::shapes::sample_surface(&mesh, points, rng.random()).map_err(|e| {
                    Error::Dataset {
                        reason: format!("{}: {e}", file.display()),
                    }
                })?;
            let radius = rng.random_range(0.05f32..0.15);
            normalise_radius(&mut cloud, radius);
            set.clouds.push(cloud);
            set.labels.push(label as u32);
        }
    }
    Ok(set)
}

/// Centres a cloud at its centroid and scales it so its farthest point lies at `radius`.
pub fn normalise_radius(cloud: &mut [[f32; 3]], radius: f32) {
    let n = cloud.len().max(1) as f32;
    let c: [f32; 3] = std::array::from_fn(|k| cloud.iter().map(|p| p[k]).sum::<f32>() / n);
    let mut far = 0.0f32;
    for p in cloud.iter_mut() {
        for k in 0..3 {
            p[k] -= c[k];
        }
        far = far.max((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt());
    }
    if far > 0.0 {
        for p in cloud.iter_mut() {
            for v in p.iter_mut() {
                *v *= radius / far;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CUBE: &str = "OFF\n# a unit cube\n8 6 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n\
        4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 2 3 7 6\n4 1 2 6 5\n4 0 4 7 3\n";

    #[test]
    fn parses_a_cube_and_the_merged_header() {
        let m = parse_off(CUBE, "cube.off").unwrap();
        assert_eq!(m.vertices.len(), 8);
        assert_eq!(m.triangles.len(), 12);
        let merged = CUBE.replacen("OFF\n# a unit cube\n8 6 0", "OFF8 6 0", 1);
        assert_eq!(parse_off(&merged, "m.off").unwrap(), m);
    }

    #[test]
    fn errors_name_file_and_line() {
        let bad = CUBE.replace("1 1 0\n", "1 x 0\n");
        let e = parse_off(&bad, "bad.off").unwrap_err().to_string();
        assert!(e.contains("bad.off") && e.contains("line 6"), "{e}");
        let idx = CUBE.replace("4 0 3 2 1", "4 0 3 2 9");
        let e = parse_off(&idx, "idx.off").unwrap_err().to_string();
        assert!(e.contains("line 12") && e.contains("index 9"), "{e}");
        let short: String = CUBE.lines().take(8).collect::<Vec<_>>().join("\n");
        let e = parse_off(&short, "short.off").unwrap_err().to_string();
        assert!(e.contains("short.off") && e.contains("vertices"), "{e}");
        assert!(
            parse_off("PLY\n", "p.off")
                .unwrap_err()
                .to_string()
                .contains("line 1")
        );
    }
}
