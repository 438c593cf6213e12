//! The tool catalogue: every tool URDF of a directory, by name, kind and split.

use std::path::Path;

use crate::tool::DEFAULT_POINTS;
use crate::{Error, Result, Split, ToolKind, ToolModel};

/// The tools of a directory of URDF files, sorted by name.
#[derive(Debug, Clone)]
pub struct Catalogue {
    tools: Vec<ToolModel>,
}

/// A stable per-tool seed: the catalogue seed mixed with the tool's name (FNV-1a), so adding a
/// tool does not change the other tools' point clouds.
pub fn tool_seed(seed: u64, name: &str) -> u64 {
    let mut h = membrane_core::hash::Fnv1a64::new();
    h.write(name.as_bytes());
    h.finish() ^ seed
}

impl Catalogue {
    /// Loads one tool URDF file as [`Catalogue::load_default`] samples its tools
    /// ([`DEFAULT_POINTS`] points, seeded by [`tool_seed`]`(0, name)`), so a file copied out of
    /// the catalogue gives the same tool. Mesh paths resolve against [`crate::assets_dir`].
    pub fn load_file(path: &Path) -> Result<ToolModel> {
        let name = ToolModel::from_urdf(path, 0, 0)?.name;
        ToolModel::from_urdf(path, DEFAULT_POINTS, tool_seed(0, &name))
    }

    /// Loads every `*.urdf` in `dir` (not recursive), `n_points` surface points per tool, seeded
    /// by [`tool_seed`]`(seed, name)`. Mesh paths resolve against `assets`.
    pub fn load(dir: &Path, assets: &Path, n_points: usize, seed: u64) -> Result<Self> {
        let entries = std::fs::read_dir(dir).map_err(|e| Error::Load {
            path: dir.display().to_string(),
            reason: format!("cannot list tool directory: {e}"),
        })?;
        let mut files = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| Error::Load {
                path: dir.display().to_string(),
                reason: format!("cannot list tool directory: {e}"),
            })?;
            let p = entry.path();
            if p.extension().is_some_and(|e| e == "urdf") {
                files.push(p);
            }
        }
        files.sort();
        let mut tools: Vec<ToolModel> = Vec::with_capacity(files.len());
        for file in &files {
            // The seed depends on the name, known only after parsing: load with a placeholder
            // cloud size, then sample.
            let mut tool = ToolModel::from_urdf_with_assets(file, assets, 0, 0)?;
            tool.points_tool = tool
                .sample_surface_points(n_points, tool_seed(seed, &tool.name))
                .map_err(|e| Error::Load {
                    path: file.display().to_string(),
                    reason: e.to_string(),
                })?;
            if let Some(other) = tools.iter().find(|t| t.name == tool.name) {
                return Err(Error::Load {
                    path: file.display().to_string(),
                    reason: format!(
                        "duplicate tool name {:?} (also a {:?} tool in the same directory)",
                        tool.name, other.kind
                    ),
                });
            }
            tools.push(tool);
        }
        if tools.is_empty() {
            return Err(Error::Load {
                path: dir.display().to_string(),
                reason: "no tool URDF (*.urdf) in the directory".into(),
            });
        }
        tools.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(Self { tools })
    }

    /// The shipped tools: `assets/urdf/tools/`, [`DEFAULT_POINTS`] points each, seed 0.
    pub fn load_default() -> Result<Self> {
        let assets = crate::assets_dir();
        Self::load(&assets.join("urdf/tools"), &assets, DEFAULT_POINTS, 0)
    }

    /// Loads the procedural augmentation tools (`assets/urdf/augment/*.urdf`, written by
    /// `examples/generate_assets.rs`): pivoting tools that only widen the learned models'
    /// training data, kept out of the catalogue so that no split or evaluation includes them.
    pub fn load_augment() -> Result<Self> {
        let assets = crate::assets_dir();
        Self::load(&assets.join("urdf/augment"), &assets, DEFAULT_POINTS, 0)
    }

    /// The tool with this name; the error lists the known names.
    pub fn tool(&self, name: &str) -> Result<&ToolModel> {
        self.tools
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| Error::UnknownTool {
                name: name.to_string(),
                known: self.names().join(", "),
            })
    }

    /// All tools, sorted by name.
    pub fn tools(&self) -> &[ToolModel] {
        &self.tools
    }

    /// The names of all tools, sorted.
    pub fn names(&self) -> Vec<&str> {
        self.tools.iter().map(|t| t.name.as_str()).collect()
    }

    /// The tools of one kind, sorted by name.
    pub fn by_kind(&self, kind: ToolKind) -> impl Iterator<Item = &ToolModel> {
        self.tools.iter().filter(move |t| t.kind == kind)
    }

    /// The tools of one kind and split, sorted by name.
    pub fn by_split(&self, kind: ToolKind, split: Split) -> impl Iterator<Item = &ToolModel> {
        self.by_kind(kind).filter(move |t| t.split == split)
    }
}
