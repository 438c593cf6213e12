//! The Zenoh session options that every command talking to a live ROS 2 backend shares
//! (`membrane ros2 ...`, `membrane run --backend ros2`, `cargo xtask collect --backend ros2`):
//! one flag set, one way to open the node.

use anyhow::Result;
use clap::Args;
use membrane_ros2::keyexpr::KeyMode;
use membrane_ros2::session::{self, SessionOptions};
use membrane_ros2::{Node, Ros2Config};
use std::path::PathBuf;
use std::sync::Arc;

/// The backend an episode (`membrane run`) or a data collection (`cargo xtask collect`) runs
/// on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulated Soft Bubble world.
    Sim,
    /// A live robot over ROS 2 (`membrane ros2 ...`), or `membrane ros2 sim-bridge`.
    Ros2,
}

/// Session options shared by every `membrane ros2` command and `membrane run --backend ros2` and
/// `cargo xtask collect --backend ros2`.
#[derive(Debug, Clone, Default, Args)]
pub struct ConnectArgs {
    /// The backend's TOML configuration (topics, deadlines, limits).
    #[arg(long)]
    pub ros2_config: Option<PathBuf>,
    /// Zenoh endpoint to connect to (repeatable; default tcp/localhost:7447).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// A Zenoh JSON5 config file, applied first.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// ROS domain id (default: ROS_DOMAIN_ID, else the config's, else 0).
    #[arg(long)]
    pub domain: Option<u32>,
    /// Key-expression layout: rmw_zenoh or ros2dds (zenoh-bridge-ros2dds).
    #[arg(long)]
    pub key_mode: Option<KeyMode>,
}

/// A node opened from the options, with the resolved config.
pub struct Connected {
    /// The configuration.
    pub config: Ros2Config,
    /// The node.
    pub node: Arc<Node>,
}

impl ConnectArgs {
    /// The TOML configuration with the command line applied.
    pub fn config(&self) -> Result<Ros2Config> {
        let mut config = match &self.ros2_config {
            Some(path) => Ros2Config::from_file(path)?,
            None => Ros2Config::default(),
        };
        let env = std::env::var(session::ROS_DOMAIN_ID).ok();
        config.domain = Some(session::domain_id(
            self.domain,
            env.as_deref(),
            config.domain,
        )?);
        if let Some(mode) = self.key_mode {
            config.key_mode = mode;
        }
        Ok(config)
    }

    /// Opens the session and creates our node named `name`.
    pub fn open(&self, name: &str) -> Result<Connected> {
        let mut config = self.config()?;
        config.node_name = name.to_owned();
        let options = SessionOptions {
            mode: None,
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            zenoh_config: self.zenoh_config.clone(),
        };
        let base = self.ros2_config.as_ref().and_then(|p| p.parent());
        let resolved = session::resolve(&config.zenoh, base, &options);
        let zenoh = resolved.open()?;
        // Printed once the session is open (listening, or connected to its endpoint): a
        // process that waits for this line can connect to it.
        eprintln!(
            "zenoh: {} session, connect {:?}, listen {:?}, domain {}, {:?} keys",
            resolved.mode,
            resolved.connect,
            resolved.listen,
            config.domain.unwrap_or(0),
            config.key_mode
        );
        let node = Node::new(
            zenoh,
            config.domain.unwrap_or(0),
            config.key_mode,
            &config.namespace,
            &config.node_name,
        )?;
        Ok(Connected { config, node })
    }
}
