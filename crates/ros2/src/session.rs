//! Opening the Zenoh session: rmw_zenoh's defaults, a Zenoh JSON5 config file and command-line
//! endpoints, and the ROS domain id.
//!
//! rmw_zenoh's design document ("Brief overview", "Router", "Contexts") makes every ROS 2
//! context one Zenoh session that reaches the system through a Zenoh router on
//! `tcp/localhost:7447` (`ros2 run rmw_zenoh_cpp rmw_zenohd`), with multicast scouting off. We
//! do the same by default, as a client of that router. Precedence, lowest first: the defaults,
//! the TOML's `[zenoh]` table, its `config_file` or `--zenoh-config FILE` (Zenoh's own JSON5
//! format), then `--connect` / `--listen` (Zenoh's endpoint syntax, `tcp/host:port`).
//!
//! A client retries its connect endpoints for `[zenoh] connect_timeout_ms` (10 s by default,
//! every 0.1 s at first) before `open` fails, where Zenoh's client default is one attempt.

use crate::config::ZenohConfig;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Environment variable of the ROS domain id.
pub const ROS_DOMAIN_ID: &str = "ROS_DOMAIN_ID";

/// How to open the session: the TOML's `[zenoh]` table plus command-line overrides.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionOptions {
    /// `client` or `peer`; `None` keeps the file's (or `client`).
    pub mode: Option<String>,
    /// Endpoints to connect to; non-empty replaces the file's.
    pub connect: Vec<String>,
    /// Endpoints to listen on; non-empty replaces the file's (and, without `--connect`,
    /// makes the session a peer that connects nowhere).
    pub listen: Vec<String>,
    /// A Zenoh JSON5 config file; replaces the TOML's `config_file`.
    pub zenoh_config: Option<PathBuf>,
}

impl SessionOptions {
    /// A peer listening on `endpoint` and connecting to `connect` (tests on loopback).
    pub fn peer(listen: &[String], connect: &[String]) -> Self {
        Self {
            mode: Some("peer".to_owned()),
            connect: connect.to_vec(),
            listen: listen.to_vec(),
            zenoh_config: None,
        }
    }
}

/// The resolved session settings (also what `membrane ros2` prints).
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedSession {
    /// `client` or `peer`.
    pub mode: String,
    /// Endpoints connected to.
    pub connect: Vec<String>,
    /// Endpoints listened on.
    pub listen: Vec<String>,
    /// The Zenoh config file applied first, if any.
    pub config_file: Option<PathBuf>,
    /// How long a client retries its connect endpoints, ms (see
    /// [`ZenohConfig::connect_timeout_ms`]; ignored with a config file).
    pub connect_timeout_ms: u64,
}

/// First wait between two connect attempts of a client, ms (then doubled up to
/// [`CONNECT_RETRY_MAX_MS`]). Zenoh's own default is a second.
pub const CONNECT_RETRY_INIT_MS: u64 = 100;

/// Longest wait between two connect attempts of a client, ms.
pub const CONNECT_RETRY_MAX_MS: u64 = 1_000;

/// Applies the precedence rules; `base_dir` resolves a relative `config_file` of the TOML.
pub fn resolve(
    file: &ZenohConfig,
    base_dir: Option<&Path>,
    options: &SessionOptions,
) -> ResolvedSession {
    let config_file = options.zenoh_config.clone().or_else(|| {
        file.config_file.as_ref().map(|f| {
            let p = PathBuf::from(f);
            match base_dir {
                Some(dir) if p.is_relative() => dir.join(p),
                _ => p,
            }
        })
    });
    let mut mode = options.mode.clone().unwrap_or_else(|| file.mode.clone());
    let mut connect = if options.connect.is_empty() {
        file.connect.clone()
    } else {
        options.connect.clone()
    };
    let listen = if options.listen.is_empty() {
        file.listen.clone()
    } else {
        options.listen.clone()
    };
    if !options.listen.is_empty() && options.connect.is_empty() {
        // Listening only: a peer that others connect to.
        connect.clear();
        if options.mode.is_none() {
            mode = "peer".to_owned();
        }
    }
    ResolvedSession {
        mode,
        connect,
        listen,
        config_file,
        connect_timeout_ms: file.connect_timeout_ms,
    }
}

fn json5_list(items: &[String]) -> String {
    let quoted: Vec<String> = items
        .iter()
        .map(|s| serde_json::Value::String(s.clone()).to_string())
        .collect();
    format!("[{}]", quoted.join(","))
}

impl ResolvedSession {
    /// The Zenoh config.
    pub fn zenoh_config(&self) -> Result<zenoh::Config> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| Error::zenoh(format!("reading config {}", path.display()), e))?,
            None => {
                let mut c = zenoh::Config::default();
                // rmw_zenoh's session default: no multicast scouting, the router finds peers.
                insert(&mut c, "scouting/multicast/enabled", "false")?;
                c
            }
        };
        if !matches!(self.mode.as_str(), "client" | "peer") {
            return Err(Error::Config {
                source_name: "zenoh session".to_owned(),
                field: "mode".to_owned(),
                reason: format!("{:?} is not client or peer", self.mode),
            });
        }
        insert(&mut config, "mode", &format!("{:?}", self.mode))?;
        if !self.connect.is_empty() || self.config_file.is_none() {
            insert(&mut config, "connect/endpoints", &json5_list(&self.connect))?;
        }
        if !self.listen.is_empty() || self.config_file.is_none() {
            insert(&mut config, "listen/endpoints", &json5_list(&self.listen))?;
        }
        if self.config_file.is_none() {
            // A client's default is one connect attempt: retry instead, so that a router that
            // starts late (or a listener slow to come up on a loaded machine) is still reached.
            // Routers and peers keep Zenoh's defaults (retry in the background forever).
            insert(
                &mut config,
                "connect/timeout_ms",
                &format!(
                    "{{ router: -1, peer: -1, client: {} }}",
                    self.connect_timeout_ms.min(i64::MAX as u64)
                ),
            )?;
            insert(
                &mut config,
                "connect/retry",
                &format!(
                    "{{ period_init_ms: {CONNECT_RETRY_INIT_MS}, period_max_ms: {CONNECT_RETRY_MAX_MS}, period_increase_factor: 2 }}"
                ),
            )?;
        }
        Ok(config)
    }

    /// Opens the session.
    pub fn open(&self) -> Result<zenoh::Session> {
        use zenoh::Wait;
        zenoh::open(self.zenoh_config()?).wait().map_err(|e| {
            Error::zenoh(
                format!(
                    "opening a {} session (connect {:?}, listen {:?})",
                    self.mode, self.connect, self.listen
                ),
                e,
            )
        })
    }
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<()> {
    config
        .insert_json5(key, value)
        .map_err(|e| Error::zenoh(format!("setting {key} = {value}"), e))
}

/// The ROS domain id: `--domain`, else `ROS_DOMAIN_ID`, else the TOML's, else 0.
pub fn domain_id(flag: Option<u32>, env: Option<&str>, file: Option<u32>) -> Result<u32> {
    if let Some(d) = flag {
        return Ok(d);
    }
    if let Some(text) = env.map(str::trim).filter(|t| !t.is_empty()) {
        return text.parse().map_err(|_| Error::Config {
            source_name: ROS_DOMAIN_ID.to_owned(),
            field: ROS_DOMAIN_ID.to_owned(),
            reason: format!("{text:?} is not a domain id"),
        });
    }
    Ok(file.unwrap_or(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_rmw_zenohs_client() {
        let r = resolve(&ZenohConfig::default(), None, &SessionOptions::default());
        assert_eq!(r.mode, "client");
        assert_eq!(r.connect, ["tcp/localhost:7447"]);
        assert!(r.listen.is_empty());
        r.zenoh_config().unwrap();
    }

    #[test]
    fn flags_override_the_file() {
        let file = ZenohConfig {
            config_file: Some("z.json5".into()),
            ..ZenohConfig::default()
        };
        let r = resolve(
            &file,
            Some(Path::new("/etc/membrane")),
            &SessionOptions {
                listen: vec!["tcp/127.0.0.1:7500".into()],
                ..SessionOptions::default()
            },
        );
        assert_eq!(r.mode, "peer");
        assert!(r.connect.is_empty());
        assert_eq!(r.config_file, Some(PathBuf::from("/etc/membrane/z.json5")));
        let r = resolve(
            &ZenohConfig::default(),
            None,
            &SessionOptions {
                connect: vec!["tcp/10.0.0.2:7447".into()],
                ..SessionOptions::default()
            },
        );
        assert_eq!(r.connect, ["tcp/10.0.0.2:7447"]);
        assert_eq!(r.mode, "client");
        let bad = ResolvedSession {
            mode: "router".into(),
            ..r
        };
        assert!(bad.zenoh_config().is_err());
    }

    #[test]
    fn a_zenoh_config_file_is_read_and_bad_ones_are_errors() {
        // No tempfile dev-dependency: it changes the features zenoh's dependencies build with.
        let dir =
            std::env::temp_dir().join(format!("membrane-ros2-session-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.json5");
        std::fs::write(
            &good,
            "{ mode: \"peer\", scouting: { multicast: { enabled: false } } }",
        )
        .unwrap();
        let r = resolve(
            &ZenohConfig::default(),
            None,
            &SessionOptions {
                zenoh_config: Some(good),
                ..SessionOptions::default()
            },
        );
        r.zenoh_config().unwrap();
        let bad = dir.join("bad.json5");
        std::fs::write(&bad, "{ mode: ").unwrap();
        let r = ResolvedSession {
            config_file: Some(bad.clone()),
            ..r
        };
        let e = r.zenoh_config().unwrap_err().to_string();
        assert!(e.contains("bad.json5"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn domain_precedence() {
        assert_eq!(domain_id(Some(3), Some("5"), Some(7)).unwrap(), 3);
        assert_eq!(domain_id(None, Some("5"), Some(7)).unwrap(), 5);
        assert_eq!(domain_id(None, Some(""), Some(7)).unwrap(), 7);
        assert_eq!(domain_id(None, None, None).unwrap(), 0);
        assert!(domain_id(None, Some("x"), None).is_err());
    }
}
