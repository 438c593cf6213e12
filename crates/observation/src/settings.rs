//! Per-tool observation parameters from a TOML file (`assets/config/observation.toml`).
//!
//! ```toml
//! [default.imprint]            # every tool: fields of `ObservationConfig`, all optional
//! min_deformation_m = 0.003
//!
//! [tools.spatula_wood.imprint] # one tool: only what differs from [default]
//! top_fraction = 0.2
//! ```
//!
//! A tool's table is merged key by key over `[default]`, which is merged over
//! [`ObservationConfig::default`]; the result is validated. Unknown keys are errors that name
//! the file and the key, so a typo does not silently leave a default in place.

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::ObservationConfig;
use crate::error::{Error, Result};

/// Observation parameters for every tool: a default and per-tool overrides.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationSettings {
    origin: String,
    default: ObservationConfig,
    tools: BTreeMap<String, ObservationConfig>,
}

fn config_error(origin: &str, reason: impl Into<String>) -> Error {
    Error::Config {
        origin: origin.to_owned(),
        reason: reason.into(),
    }
}

/// Merges `over` into `base`, key by key, recursing into tables.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// Deserialises and validates a merged table; `what` names it in errors.
fn parse_config(origin: &str, what: &str, table: toml::Table) -> Result<ObservationConfig> {
    let config: ObservationConfig = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| config_error(origin, format!("{what}: {}", e.message())))?;
    config
        .validate()
        .map_err(|e| config_error(origin, format!("{what}: {e}")))?;
    Ok(config)
}

impl ObservationSettings {
    /// Parses settings from TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let mut root: toml::Table =
            toml::from_str(text).map_err(|e| config_error(origin, e.to_string()))?;
        let table = |root: &mut toml::Table, key: &str| -> Result<toml::Table> {
            match root.remove(key) {
                None => Ok(toml::Table::new()),
                Some(toml::Value::Table(t)) => Ok(t),
                Some(other) => Err(config_error(
                    origin,
                    format!("`{key}` must be a table, found {}", other.type_str()),
                )),
            }
        };
        let default_table = table(&mut root, "default")?;
        let tools_table = table(&mut root, "tools")?;
        if let Some(key) = root.keys().next() {
            return Err(config_error(
                origin,
                format!("unknown key `{key}` (expected `default` and `tools`)"),
            ));
        }
        let default = parse_config(origin, "[default]", default_table.clone())?;
        let mut tools = BTreeMap::new();
        for (name, value) in tools_table {
            let toml::Value::Table(over) = value else {
                return Err(config_error(
                    origin,
                    format!("`tools.{name}` must be a table"),
                ));
            };
            let mut merged = default_table.clone();
            merge(&mut merged, &over);
            let config = parse_config(origin, &format!("[tools.{name}]"), merged)?;
            tools.insert(name, config);
        }
        Ok(Self {
            origin: origin.to_owned(),
            default,
            tools,
        })
    }

    /// Loads a settings file.
    pub fn load(path: &Path) -> Result<Self> {
        let origin = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| config_error(&origin, e.to_string()))?;
        Self::from_toml_str(&text, &origin)
    }

    /// The shipped settings: `config/observation.toml` under [`membrane_scene::assets_dir`]
    /// (`MEMBRANE_ASSETS` or the repository's `assets/`).
    pub fn load_default() -> Result<Self> {
        Self::load(&membrane_scene::assets_dir().join("config/observation.toml"))
    }

    /// Where the settings came from.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// The parameters of tools without their own table.
    pub fn default_config(&self) -> &ObservationConfig {
        &self.default
    }

    /// The parameters of the tool `name`: its table merged over `[default]`, or `[default]`.
    pub fn config_for(&self, name: &str) -> ObservationConfig {
        self.tools.get(name).copied().unwrap_or(self.default)
    }

    /// The tools that have their own table.
    pub fn tool_names(&self) -> impl Iterator<Item = &str> {
        self.tools.keys().map(String::as_str)
    }

    /// Fails when a tool table names none of `known` (a misspelt tool would otherwise run
    /// with the defaults).
    pub fn check_tools<'a>(&self, known: impl IntoIterator<Item = &'a str> + Clone) -> Result<()> {
        for name in self.tools.keys() {
            if !known.clone().into_iter().any(|k| k == name) {
                let list: Vec<&str> = known.into_iter().collect();
                return Err(config_error(
                    &self.origin,
                    format!(
                        "[tools.{name}] names no tool of the catalogue (known: {})",
                        list.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tool_tables_merge_over_the_default() {
        let s = ObservationSettings::from_toml_str(
            "[default.imprint]\nmin_deformation_m = 0.004\n\
             [tools.spatula.imprint]\ntop_fraction = 0.2\n\
             [tools.spatula.contact]\nforce_threshold_n = 2.0\n",
            "test.toml",
        )
        .unwrap();
        let d = s.config_for("unknown_tool");
        assert_eq!(d.imprint.min_deformation_m, 0.004);
        assert_eq!(d.imprint.top_fraction, 0.5);
        let t = s.config_for("spatula");
        assert_eq!(
            t.imprint.min_deformation_m, 0.004,
            "the default still applies"
        );
        assert_eq!(t.imprint.top_fraction, 0.2);
        assert_eq!(t.contact.force_threshold_n, 2.0);
        assert_eq!(t.icp, ObservationConfig::default().icp);
        assert_eq!(s.tool_names().collect::<Vec<_>>(), ["spatula"]);
        assert!(s.check_tools(["spatula", "brush"]).is_ok());
        let e = s.check_tools(["brush"]).unwrap_err().to_string();
        assert!(
            e.contains("test.toml") && e.contains("[tools.spatula]"),
            "{e}"
        );
    }

    #[test]
    fn bad_files_name_the_file_and_key() {
        let cases = [
            (
                "[default.imprint]\nmin_deformation = 0.004\n",
                "min_deformation",
            ),
            ("[tools.brush.icp]\niterations = 0\n", "[tools.brush]"),
            (
                "[tools.brush.imprint]\ntop_fraction = 1.5\n",
                "top_fraction",
            ),
            ("[defaults]\n", "defaults"),
            ("tools = 3\n", "tools"),
            ("[default\n", "test.toml"),
        ];
        for (text, needle) in cases {
            let e = ObservationSettings::from_toml_str(text, "test.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("test.toml") && e.contains(needle),
                "{text:?}: {e}"
            );
        }
    }

    #[test]
    fn shipped_file_parses_and_holds_the_defaults() {
        let s = ObservationSettings::load_default().unwrap();
        assert_eq!(s.default_config(), &ObservationConfig::default());
        let catalogue = membrane_scene::Catalogue::load_default().unwrap();
        s.check_tools(catalogue.tools().iter().map(|t| t.name.as_str()))
            .unwrap();
    }
}
