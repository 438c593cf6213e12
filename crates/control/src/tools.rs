//! Tool selection as the command line spells it: `train`, `test`, catalogue names, or the
//! paths of tool URDF files (any file following the URDF extension of `docs/formats.md`); and
//! drawing paths as it spells them (a built-in name or an SVG file, [`resolve_path`]).

use crate::{Context, Error, bail};
use membrane_scene::{Catalogue, Split, ToolKind, ToolModel};
use std::path::Path;

/// Loads a tool URDF file with the catalogue's point sampling (the number of model points and
/// the name-derived seed), so a file copied out of the catalogue gives the same tool.
pub fn load_tool_file(file: &Path) -> crate::Result<ToolModel> {
    Catalogue::load_file(file).with_context(|| format!("loading tool URDF {}", file.display()))
}

/// Resolves a comma-separated tool list for tools of `kind`: `train` and `test` (that split of
/// the catalogue), `augment` (the procedural training tools, [`Catalogue::load_augment`]),
/// catalogue names and URDF paths (ending in `.urdf`). A tool of another kind, a tool listed
/// twice, or an empty selection is an error.
pub fn resolve_tools(spec: &str, kind: ToolKind) -> crate::Result<Vec<ToolModel>> {
    let needs_catalogue = spec
        .split(',')
        .map(str::trim)
        .any(|s| !s.ends_with(".urdf") && s != "augment");
    let catalogue = if needs_catalogue {
        Some(Catalogue::load_default().context("loading the tool catalogue")?)
    } else {
        None
    };
    let mut tools: Vec<ToolModel> = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let mut add = |t: ToolModel| -> crate::Result<()> {
            if t.kind != kind {
                bail!(
                    "tool {} is a {:?} tool; this task needs {:?} tools",
                    t.name,
                    t.kind,
                    kind
                );
            }
            if tools.iter().any(|o| o.name == t.name) {
                bail!("tool {} is listed twice", t.name);
            }
            tools.push(t);
            Ok(())
        };
        match (item, &catalogue) {
            ("train" | "test", Some(c)) => {
                let split = if item == "train" {
                    Split::Train
                } else {
                    Split::Test
                };
                for t in c.by_split(kind, split) {
                    add(t.clone())?;
                }
            }
            ("augment", _) => {
                let augment =
                    Catalogue::load_augment().context("loading the augmentation tools")?;
                for t in augment.tools().iter().filter(|t| t.kind == kind) {
                    add(t.clone())?;
                }
            }
            (path, _) if path.ends_with(".urdf") => add(load_tool_file(Path::new(path))?)?,
            (name, Some(c)) => {
                let t = c
                    .tool(name)
                    .map_err(|e| Error::Invalid(format!("--tools: {e}")))?;
                add(t.clone())?;
            }
            (name, None) => bail!("--tools: unknown tool {name:?}"),
        }
    }
    if tools.is_empty() {
        bail!("--tools {spec:?} selects no {kind:?} tool");
    }
    Ok(tools)
}

/// Resolves a drawing path as the command line spells it: a built-in name
/// (`membrane_tasks::path::BUILTIN_NAMES`; `line` is the task's evaluation line) or an SVG file
/// (a name ending in `.svg`), placed with its bounding box centred on `origin` (`"X,Y"`, board
/// metres; default the board's centre) and scaled so that its longer side is `size_m` metres,
/// or in the SVG's own units as millimetres without a size. A built-in takes no placement.
pub fn resolve_path(
    spec: &str,
    origin: Option<&str>,
    size_m: Option<f64>,
) -> crate::Result<membrane_tasks::path::DrawingPath> {
    use membrane_tasks::path::{DrawingPath, Placement};
    let spec = spec.trim();
    if !spec.to_ascii_lowercase().ends_with(".svg") {
        if origin.is_some() || size_m.is_some() {
            bail!(
                "--path-origin and --path-size place an SVG file, not the built-in path {spec:?}"
            );
        }
        let task = membrane_tasks::drawing::DrawingTask::load_default()?;
        return Ok(task.builtin_path(spec)?);
    }
    let origin_board_m = match origin {
        None => [0.0, 0.0],
        Some(text) => {
            let v: Vec<f64> = text
                .split(',')
                .map(|p| p.trim().parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|e| Error::Invalid(format!("--path-origin {text:?}: {e}")))?;
            match v.as_slice() {
                [x, y] if x.is_finite() && y.is_finite() => [*x, *y],
                _ => bail!("--path-origin {text:?}: give two finite numbers X,Y in metres"),
            }
        }
    };
    let placement = match size_m {
        Some(size_m) if size_m.is_finite() && size_m > 0.0 => Placement::Fit {
            origin_board_m,
            size_m,
        },
        Some(size_m) => bail!("--path-size {size_m}: must be a positive length in metres"),
        None => Placement::Millimetres { origin_board_m },
    };
    Ok(DrawingPath::from_svg_file(Path::new(spec), placement)?)
}
