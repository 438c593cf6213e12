//! Reading URDF files: the standard model (through `urdf-rs`), the membrane extension elements
//! (through `roxmltree`, which keeps line numbers for errors), `package://` resolution and the
//! forward kinematics of a joint tree.
//!
//! The extension lives in the XML namespace [`MEMBRANE_NS`], conventionally bound to the prefix
//! `membrane` (`<robot xmlns:membrane="...">`). Standard URDF tools ignore elements they do not
//! know, so an extended file still loads in `check_urdf`, `yourdfpy`, RViz or Gazebo. The elements
//! and their attributes are documented in `docs/formats.md` ("URDF extension").

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use membrane_core::math::{Point3, Pose3, UnitQuat, Vector3};

use crate::{Error, Result};

/// The XML namespace of the membrane URDF extension.
pub const MEMBRANE_NS: &str = "https://example.invalid/membrane/urdf/1";

/// The extension elements this crate knows, with their attributes.
const KNOWN_ELEMENTS: &[(&str, &[&str])] = &[
    (
        "tool",
        &[
            "kind",
            "split",
            "link",
            "friction_membrane",
            "friction_environment",
            "length",
            "grasp_radius",
        ],
    ),
    ("marker", &["tip", "ink_width"]),
    ("gripper", &["finger_joint", "apex_gap_per_width"]),
    (
        "bubble",
        &["semi_axis_long", "semi_axis_short", "apex_height"],
    ),
    ("surface", &["link", "friction"]),
];

/// The directory of the shipped assets (`assets/` at the workspace root).
///
/// The environment variable `MEMBRANE_ASSETS` overrides it; otherwise it is found from this
/// crate's `CARGO_MANIFEST_DIR` at build time (`crates/scene/../../assets`).
pub fn assets_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("MEMBRANE_ASSETS") {
        return PathBuf::from(dir);
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

/// Resolves a mesh `filename` of a URDF file to a path.
///
/// `package://PKG/REL` resolves to `assets/REL` (any package name: the shipped URDFs use
/// `package://membrane/...`, which `yourdfpy` also finds by searching the URDF's parent
/// directories); `file://ABS` to `ABS`; a relative path to the URDF's directory.
pub fn resolve_uri(filename: &str, urdf_path: &Path, assets: &Path) -> PathBuf {
    if let Some(rest) = filename.strip_prefix("package://") {
        let rel = rest.split_once('/').map_or("", |(_, rel)| rel);
        assets.join(rel)
    } else if let Some(abs) = filename.strip_prefix("file://") {
        PathBuf::from(abs)
    } else {
        let p = Path::new(filename);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            urdf_path.parent().unwrap_or(Path::new(".")).join(p)
        }
    }
}

/// Converts a URDF origin (xyz, roll-pitch-yaw about fixed x, y, z) to a pose.
pub fn pose_from_urdf(origin: &urdf_rs::Pose) -> Pose3 {
    let [x, y, z] = origin.xyz.0;
    let [r, p, yaw] = origin.rpy.0;
    Pose3::from_parts(
        Vector3::new(x, y, z).into(),
        UnitQuat::from_euler_angles(r, p, yaw),
    )
}

/// A URDF file read into memory, parsed both as XML (for the extension and line numbers) and as a
/// URDF model.
pub(crate) struct Source<'a> {
    pub path: &'a Path,
    pub doc: roxmltree::Document<'a>,
    pub robot: urdf_rs::Robot,
}

/// Reads a file to a string, with an error naming the file.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::Load {
        path: path.display().to_string(),
        reason: format!("cannot read: {e}"),
    })
}

impl<'a> Source<'a> {
    /// Parses `text` (the contents of `path`).
    pub fn parse(path: &'a Path, text: &'a str) -> Result<Self> {
        let doc = roxmltree::Document::parse(text).map_err(|e| Error::Load {
            path: path.display().to_string(),
            reason: format!("malformed xml: {e}"),
        })?;
        let root = doc.root_element();
        if root.tag_name().name() != "robot" || root.tag_name().namespace().is_some() {
            return Err(Error::Element {
                path: path.display().to_string(),
                element: root.tag_name().name().to_string(),
                line: doc.text_pos_at(root.range().start).row,
                reason: "the root element must be <robot>".into(),
            });
        }
        let robot = urdf_rs::read_from_string(text).map_err(|e| Error::Load {
            path: path.display().to_string(),
            reason: format!("invalid urdf: {e}"),
        })?;
        let src = Self { path, doc, robot };
        src.check_extension()?;
        Ok(src)
    }

    fn line(&self, node: roxmltree::Node<'_, '_>) -> u32 {
        self.doc.text_pos_at(node.range().start).row
    }

    /// An error about a node.
    pub fn node_error(&self, node: roxmltree::Node<'_, '_>, reason: impl Into<String>) -> Error {
        let name = node.tag_name().name();
        let element = if node.tag_name().namespace() == Some(MEMBRANE_NS) {
            format!("membrane:{name}")
        } else if let Some(n) = node.attribute("name") {
            format!("{name} name=\"{n}\"")
        } else if let Some(f) = node.attribute("filename") {
            format!("{name} filename=\"{f}\"")
        } else {
            name.to_string()
        };
        Error::Element {
            path: self.path.display().to_string(),
            element,
            line: self.line(node),
            reason: reason.into(),
        }
    }

    /// An error about the first element with this tag and (optionally) `name` attribute, or
    /// about the file where there is none.
    pub fn error_at(&self, tag: &str, name: Option<&str>, reason: impl Into<String>) -> Error {
        let node = self.doc.descendants().find(|n| {
            n.is_element()
                && n.tag_name().name() == tag
                && name.is_none_or(|want| {
                    n.attribute("name") == Some(want) || n.attribute("filename") == Some(want)
                })
        });
        match node {
            Some(node) => self.node_error(node, reason),
            None => Error::Element {
                path: self.path.display().to_string(),
                element: match name {
                    Some(n) => format!("{tag} name=\"{n}\""),
                    None => tag.to_string(),
                },
                line: 0,
                reason: reason.into(),
            },
        }
    }

    /// Every element of the membrane namespace must be known, with known attributes: a typo
    /// would otherwise be silently ignored.
    fn check_extension(&self) -> Result<()> {
        for node in self.doc.descendants().filter(|n| n.is_element()) {
            let tag = node.tag_name();
            let attrs_ns = node
                .attributes()
                .any(|a| a.namespace() == Some(MEMBRANE_NS));
            if tag.namespace() != Some(MEMBRANE_NS) {
                if attrs_ns {
                    return Err(self.node_error(
                        node,
                        "membrane attributes are not supported on standard elements; use a \
                         membrane element",
                    ));
                }
                continue;
            }
            let known_names = || {
                KNOWN_ELEMENTS
                    .iter()
                    .map(|(n, _)| format!("membrane:{n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let Some((_, attrs)) = KNOWN_ELEMENTS.iter().find(|(n, _)| *n == tag.name()) else {
                return Err(self.node_error(
                    node,
                    format!(
                        "unknown extension element; known elements: {}",
                        known_names()
                    ),
                ));
            };
            if node.parent_element() != Some(self.doc.root_element()) {
                return Err(self.node_error(node, "extension elements must be children of <robot>"));
            }
            for a in node.attributes() {
                if !attrs.contains(&a.name()) || a.namespace().is_some() {
                    return Err(self.node_error(
                        node,
                        format!(
                            "unknown attribute {:?}; known attributes: {}",
                            a.name(),
                            attrs.join(", ")
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// All extension elements with this local name.
    pub fn ext_all(&self, name: &str) -> Vec<Ext<'_, 'a>> {
        self.doc
            .root_element()
            .children()
            .filter(|n| n.is_element() && n.tag_name().namespace() == Some(MEMBRANE_NS))
            .filter(|n| n.tag_name().name() == name)
            .map(|node| Ext { src: self, node })
            .collect()
    }

    /// The one extension element with this local name, if present.
    pub fn ext_opt(&self, name: &str) -> Result<Option<Ext<'_, 'a>>> {
        let mut all = self.ext_all(name);
        match all.len() {
            0 => Ok(None),
            1 => Ok(all.pop()),
            _ => Err(self.node_error(all[1].node, "duplicate element; only one is allowed")),
        }
    }

    /// The one extension element with this local name.
    pub fn ext_one(&self, name: &str) -> Result<Ext<'_, 'a>> {
        self.ext_opt(name)?.ok_or_else(|| Error::Element {
            path: self.path.display().to_string(),
            element: format!("membrane:{name}"),
            line: self.line(self.doc.root_element()),
            reason: format!(
                "missing element (a child of <robot> in the namespace {MEMBRANE_NS}, \
                 declared with xmlns:membrane)"
            ),
        })
    }

    /// The link with this name.
    pub fn link(&self, name: &str) -> Result<&urdf_rs::Link> {
        self.robot
            .links
            .iter()
            .find(|l| l.name == name)
            .ok_or_else(|| {
                let known: Vec<_> = self.robot.links.iter().map(|l| l.name.as_str()).collect();
                self.error_at(
                    "robot",
                    None,
                    format!("no link {name:?}; links: {}", known.join(", ")),
                )
            })
    }

    /// The joint with this name.
    pub fn joint(&self, name: &str) -> Result<&urdf_rs::Joint> {
        self.robot
            .joints
            .iter()
            .find(|j| j.name == name)
            .ok_or_else(|| {
                let known: Vec<_> = self.robot.joints.iter().map(|j| j.name.as_str()).collect();
                self.error_at(
                    "robot",
                    None,
                    format!("no joint {name:?}; joints: {}", known.join(", ")),
                )
            })
    }

    /// Poses of every link in the root link's frame, for joint positions `q` (by joint name;
    /// mimic joints follow their leader).
    pub fn link_poses(&self, q: &dyn Fn(&str) -> f64) -> Result<HashMap<String, Pose3>> {
        let robot = &self.robot;
        let children: std::collections::HashSet<&str> =
            robot.joints.iter().map(|j| j.child.link.as_str()).collect();
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !children.contains(n))
            .collect();
        if roots.len() != 1 {
            return Err(self.error_at(
                "robot",
                None,
                format!("expected one root link, found {roots:?}"),
            ));
        }
        let mut poses = HashMap::new();
        poses.insert(roots[0].to_string(), Pose3::identity());
        let joint_q = |j: &urdf_rs::Joint| match &j.mimic {
            Some(m) => m.multiplier.unwrap_or(1.0) * q(&m.joint) + m.offset.unwrap_or(0.0),
            None => q(&j.name),
        };
        // Joint trees are small: repeat passes until every reachable child is placed.
        let mut placed = true;
        while placed {
            placed = false;
            for j in &robot.joints {
                if poses.contains_key(&j.child.link) {
                    continue;
                }
                let Some(parent) = poses.get(&j.parent.link) else {
                    continue;
                };
                let axis = Vector3::from(j.axis.xyz.0);
                let motion = match j.joint_type {
                    urdf_rs::JointType::Fixed => Pose3::identity(),
                    urdf_rs::JointType::Prismatic => {
                        Pose3::from_parts((axis * joint_q(j)).into(), UnitQuat::identity())
                    }
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                        let unit = nalgebra::Unit::try_new(axis, 1e-12).ok_or_else(|| {
                            self.error_at("joint", Some(&j.name), "zero joint axis")
                        })?;
                        Pose3::from_parts(
                            Point3::origin().into(),
                            UnitQuat::from_axis_angle(&unit, joint_q(j)),
                        )
                    }
                    _ => {
                        return Err(self.error_at(
                            "joint",
                            Some(&j.name),
                            "unsupported joint type; supported: fixed, prismatic, revolute, \
                             continuous",
                        ));
                    }
                };
                let pose = parent * pose_from_urdf(&j.origin) * motion;
                poses.insert(j.child.link.clone(), pose);
                placed = true;
            }
        }
        if poses.len() != robot.links.len() {
            return Err(self.error_at(
                "robot",
                None,
                "some links are not connected to the root link",
            ));
        }
        Ok(poses)
    }
}

/// One membrane extension element of a [`Source`].
pub(crate) struct Ext<'s, 'a> {
    src: &'s Source<'a>,
    pub node: roxmltree::Node<'s, 'a>,
}

impl Ext<'_, '_> {
    /// An error about this element.
    pub fn error(&self, reason: impl Into<String>) -> Error {
        self.src.node_error(self.node, reason)
    }

    /// A required string attribute.
    pub fn str(&self, name: &str) -> Result<&str> {
        self.node
            .attribute(name)
            .ok_or_else(|| self.error(format!("missing attribute {name:?}")))
    }

    /// An optional finite `f64` attribute.
    pub fn f64_opt(&self, name: &str) -> Result<Option<f64>> {
        let Some(text) = self.node.attribute(name) else {
            return Ok(None);
        };
        match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(self.error(format!("attribute {name}={text:?} is not a finite number"))),
        }
    }

    /// A required finite `f64` attribute.
    pub fn f64(&self, name: &str) -> Result<f64> {
        self.f64_opt(name)?
            .ok_or_else(|| self.error(format!("missing attribute {name:?}")))
    }

    /// A required `f64` attribute within `[lo, hi]` (`lo` excluded where `open_lo`).
    pub fn f64_in(&self, name: &str, lo: f64, hi: f64, open_lo: bool) -> Result<f64> {
        let v = self.f64(name)?;
        let ok = if open_lo { v > lo } else { v >= lo } && v <= hi;
        if ok {
            Ok(v)
        } else {
            let lb = if open_lo { "(" } else { "[" };
            Err(self.error(format!(
                "attribute {name}={v} is out of range {lb}{lo}, {hi}]"
            )))
        }
    }

    /// A required attribute of three finite numbers.
    pub fn vec3(&self, name: &str) -> Result<Vector3> {
        let text = self.str(name)?;
        let vals: Vec<f64> = text
            .split_whitespace()
            .map(str::parse::<f64>)
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| self.error(format!("attribute {name}={text:?} is not three numbers")))?;
        match vals.as_slice() {
            [x, y, z] if vals.iter().all(|v| v.is_finite()) => Ok(Vector3::new(*x, *y, *z)),
            _ => Err(self.error(format!("attribute {name}={text:?} is not three numbers"))),
        }
    }

    /// A required attribute that must be one of `choices`.
    pub fn choice<'c>(&self, name: &str, choices: &[&'c str]) -> Result<&'c str> {
        let v = self.str(name)?;
        choices.iter().copied().find(|c| *c == v).ok_or_else(|| {
            self.error(format!(
                "attribute {name}={v:?} is not one of: {}",
                choices.join(", ")
            ))
        })
    }
}
