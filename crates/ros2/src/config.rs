//! The backend's TOML configuration (`--ros2-config FILE.toml`): topics, deadlines, motion
//! limits. Every field has a default; unknown keys are errors naming the file and the key.
//!
//! Default topics are those of `pico_flexx_driver` (one driver per camera, base names
//! `pico_flexx_left` and `pico_flexx_right`: `image_depth`, `camera_info`), `netft_utils`
//! (`/netft_data`), `/tf` with `world -> grasp_frame`, `/joint_states`, a Cartesian
//! compliance controller's target (`/cartesian_compliance_controller/target_frame`) and a
//! ros2_control gripper trajectory controller (`/gripper_controller/joint_trajectory`).

use crate::error::{Error, Result};
use crate::keyexpr::{KeyMode, validate_topic};
use membrane_core::RobotLimits;
use membrane_core::math::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    /// Our node's name in the ROS graph.
    pub node_name: String,
    /// Our node's namespace (`/` for none).
    pub namespace: String,
    /// ROS domain id; `ROS_DOMAIN_ID` and `--domain` override it.
    pub domain: Option<u32>,
    /// Key-expression layout: `rmw_zenoh` or `ros2dds` (zenoh-bridge-ros2dds).
    pub key_mode: KeyMode,
    /// The Zenoh session.
    pub zenoh: ZenohConfig,
    /// Left bubble camera.
    pub left: CameraTopics,
    /// Right bubble camera.
    pub right: CameraTopics,
    /// Wrist force/torque sensor.
    pub wrench: WrenchTopic,
    /// Where the measured grasp pose comes from.
    pub pose: PoseSource,
    /// The gripper's measured and commanded width.
    pub gripper: GripperConfig,
    /// The commanded grasp pose.
    pub command: CommandConfig,
    /// Staleness deadlines per stream.
    pub deadlines: Deadlines,
    /// Limits every command is clamped to.
    pub limits: LimitsConfig,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            node_name: "membrane".to_owned(),
            namespace: "/".to_owned(),
            domain: None,
            key_mode: KeyMode::RmwZenoh,
            zenoh: ZenohConfig::default(),
            left: CameraTopics::pico_flexx("pico_flexx_left"),
            right: CameraTopics::pico_flexx("pico_flexx_right"),
            wrench: WrenchTopic::default(),
            pose: PoseSource::default(),
            gripper: GripperConfig::default(),
            command: CommandConfig::default(),
            deadlines: Deadlines::default(),
            limits: LimitsConfig::default(),
        }
    }
}

/// The Zenoh session, before command-line overrides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohConfig {
    /// `client` (rmw_zenoh's default: through the router) or `peer`.
    pub mode: String,
    /// Endpoints to connect to (Zenoh syntax, `tcp/host:port`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// A Zenoh JSON5 config file, applied first (relative paths are against this file).
    pub config_file: Option<String>,
    /// How long a `client` session keeps retrying its connect endpoints before giving up, ms
    /// (Zenoh's `connect/timeout_ms` for clients, whose own default, 0, is a single attempt:
    /// a router that starts a moment late, or a loaded machine, would fail the command). Not
    /// applied when a Zenoh config file is given: the file's settings stand.
    pub connect_timeout_ms: u64,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            mode: "client".to_owned(),
            connect: vec!["tcp/localhost:7447".to_owned()],
            listen: Vec::new(),
            config_file: None,
            connect_timeout_ms: 10_000,
        }
    }
}

/// One camera's topics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraTopics {
    /// Depth images (`sensor_msgs/msg/Image`, `32FC1` m or `16UC1` mm).
    pub depth: String,
    /// Camera models (`sensor_msgs/msg/CameraInfo`).
    pub camera_info: String,
}

impl CameraTopics {
    /// `pico_flexx_driver`'s topics under a base name.
    pub fn pico_flexx(base: &str) -> Self {
        Self {
            depth: format!("/{base}/image_depth"),
            camera_info: format!("/{base}/camera_info"),
        }
    }
}

/// The wrench topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WrenchTopic {
    /// `geometry_msgs/msg/WrenchStamped`.
    pub topic: String,
}

impl Default for WrenchTopic {
    fn default() -> Self {
        Self {
            topic: "/netft_data".to_owned(),
        }
    }
}

/// Where the measured grasp pose comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseSource {
    /// `tf` (a `tf2_msgs/msg/TFMessage` topic) or `pose_stamped`.
    pub source: PoseKind,
    /// The topic (`/tf`, or a `geometry_msgs/msg/PoseStamped` topic).
    pub topic: String,
    /// Parent frame of the transform (the world frame).
    pub parent_frame: String,
    /// Child frame of the transform (the grasp frame).
    pub child_frame: String,
}

impl Default for PoseSource {
    fn default() -> Self {
        Self {
            source: PoseKind::Tf,
            topic: "/tf".to_owned(),
            parent_frame: "world".to_owned(),
            child_frame: "grasp_frame".to_owned(),
        }
    }
}

/// Kind of pose source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseKind {
    /// `tf2_msgs/msg/TFMessage`, the `parent_frame -> child_frame` transform.
    Tf,
    /// `geometry_msgs/msg/PoseStamped` of the grasp frame in `parent_frame`.
    PoseStamped,
}

/// The gripper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GripperConfig {
    /// `sensor_msgs/msg/JointState` topic.
    pub joint_states: String,
    /// The finger joint whose position gives the width.
    pub joint: String,
    /// Width = `width_offset_m + width_per_position * position`.
    pub width_per_position: f64,
    /// See `width_per_position`.
    pub width_offset_m: f64,
    /// `trajectory_msgs/msg/JointTrajectory` topic of the gripper controller.
    pub trajectory: String,
    /// Time given to reach a commanded width, seconds.
    pub motion_s: f64,
}

impl Default for GripperConfig {
    fn default() -> Self {
        Self {
            joint_states: "/joint_states".to_owned(),
            joint: "gripper_finger_joint".to_owned(),
            width_per_position: 1.0,
            width_offset_m: 0.0,
            trajectory: "/gripper_controller/joint_trajectory".to_owned(),
            motion_s: 0.5,
        }
    }
}

/// The commanded grasp pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandConfig {
    /// `geometry_msgs/msg/PoseStamped` target of the Cartesian controller.
    pub target_pose: String,
    /// `frame_id` of the target (the world frame).
    pub frame_id: String,
    /// How long `execute` and `move_to` wait for the measured pose to reach the target, s.
    pub settle_timeout_s: f64,
    /// Position tolerance of "reached", m.
    pub settle_tolerance_m: f64,
    /// Orientation tolerance of "reached", rad.
    pub settle_tolerance_rad: f64,
    /// Width tolerance of "reached", m.
    pub settle_tolerance_width_m: f64,
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self {
            target_pose: "/cartesian_compliance_controller/target_frame".to_owned(),
            frame_id: "world".to_owned(),
            settle_timeout_s: 2.0,
            settle_tolerance_m: 1e-3,
            settle_tolerance_rad: 1e-2,
            settle_tolerance_width_m: 1e-3,
        }
    }
}

/// Staleness deadlines: a stream with no sample for longer is stale (the robot holds); a
/// stream stale for `down_after_s` is down (the episode ends).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Deadlines {
    /// Depth images (PicoFlexx at 45 Hz: 22 ms period), ms.
    pub depth_ms: u64,
    /// Camera models (`pico_flexx_driver` sends one per frame), ms.
    pub camera_info_ms: u64,
    /// Wrenches (500 Hz and more), ms.
    pub wrench_ms: u64,
    /// Grasp pose, ms.
    pub pose_ms: u64,
    /// Gripper joint state, ms.
    pub gripper_ms: u64,
    /// Stale this long, a stream is down, s.
    pub down_after_s: f64,
}

impl Default for Deadlines {
    fn default() -> Self {
        Self {
            depth_ms: 200,
            camera_info_ms: 2000,
            wrench_ms: 50,
            pose_ms: 200,
            gripper_ms: 500,
            down_after_s: 2.0,
        }
    }
}

/// Motion limits applied to every command after the task's action bounds: a workspace box in
/// the world frame, a per-step motion limit and a width range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitsConfig {
    /// Lower corner of the workspace box (world frame), m.
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the workspace box (world frame), m.
    pub workspace_max_m: [f64; 3],
    /// Largest translation of one command, m.
    pub max_step_m: f64,
    /// Largest rotation of one command, rad.
    pub max_step_rad: f64,
    /// Smallest commanded width, m.
    pub width_min_m: f64,
    /// Largest commanded width, m.
    pub width_max_m: f64,
    /// Largest wrist force (the norm after the sensor's bias), N: a command that would press
    /// harder stops where the force reaches it. Default
    /// [`membrane_core::DEFAULT_MAX_WRIST_FORCE_N`].
    pub max_wrist_force_n: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            workspace_min_m: [-1.0, -1.0, 0.0],
            workspace_max_m: [1.0, 1.0, 1.5],
            max_step_m: 0.02,
            max_step_rad: 0.2,
            width_min_m: 0.0,
            width_max_m: 0.1,
            max_wrist_force_n: membrane_core::DEFAULT_MAX_WRIST_FORCE_N,
        }
    }
}

impl LimitsConfig {
    /// The same limits as the core's [`RobotLimits`], which every [`membrane_core::Robot`]
    /// enforces; an error names the first invalid field.
    pub fn robot_limits(&self) -> Result<RobotLimits> {
        Ok(RobotLimits::new(
            Vector3::from(self.workspace_min_m),
            Vector3::from(self.workspace_max_m),
            self.max_step_m,
            self.max_step_rad,
            [self.width_min_m, self.width_max_m],
        )?
        .with_max_wrist_force_n(self.max_wrist_force_n)?)
    }
}

impl Ros2Config {
    /// Reads and validates a TOML file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            context: format!("reading {}", path.display()),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `source_name` names it in errors.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self> {
        let config: Self = toml::from_str(text).map_err(|e| Error::Config {
            source_name: source_name.to_owned(),
            field: e
                .span()
                .map(|s| format!("bytes {}..{}", s.start, s.end))
                .unwrap_or_else(|| "file".to_owned()),
            reason: e.message().to_owned(),
        })?;
        config.validate(source_name)?;
        Ok(config)
    }

    /// Checks names, deadlines and limits.
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let err = |field: &str, reason: String| Error::Config {
            source_name: source_name.to_owned(),
            field: field.to_owned(),
            reason,
        };
        let topics = [
            ("left.depth", &self.left.depth),
            ("left.camera_info", &self.left.camera_info),
            ("right.depth", &self.right.depth),
            ("right.camera_info", &self.right.camera_info),
            ("wrench.topic", &self.wrench.topic),
            ("pose.topic", &self.pose.topic),
            ("gripper.joint_states", &self.gripper.joint_states),
            ("gripper.trajectory", &self.gripper.trajectory),
            ("command.target_pose", &self.command.target_pose),
        ];
        for (field, topic) in topics {
            validate_topic(topic).map_err(|e| err(field, e.to_string()))?;
        }
        if self.node_name.is_empty()
            || !self
                .node_name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(err(
                "node_name",
                format!("{:?} is not a ROS node name", self.node_name),
            ));
        }
        if self.namespace != "/" {
            validate_topic(&self.namespace).map_err(|e| err("namespace", e.to_string()))?;
        }
        if !matches!(self.zenoh.mode.as_str(), "client" | "peer") {
            return Err(err(
                "zenoh.mode",
                format!("{:?} is not client or peer", self.zenoh.mode),
            ));
        }
        let d = &self.deadlines;
        for (field, ms) in [
            ("deadlines.depth_ms", d.depth_ms),
            ("deadlines.camera_info_ms", d.camera_info_ms),
            ("deadlines.wrench_ms", d.wrench_ms),
            ("deadlines.pose_ms", d.pose_ms),
            ("deadlines.gripper_ms", d.gripper_ms),
        ] {
            if ms == 0 {
                return Err(err(field, "must be positive".to_owned()));
            }
        }
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(field, format!("{v} must be finite and positive")))
            }
        };
        positive("deadlines.down_after_s", d.down_after_s)?;
        positive("command.settle_timeout_s", self.command.settle_timeout_s)?;
        positive(
            "command.settle_tolerance_m",
            self.command.settle_tolerance_m,
        )?;
        positive(
            "command.settle_tolerance_rad",
            self.command.settle_tolerance_rad,
        )?;
        positive(
            "command.settle_tolerance_width_m",
            self.command.settle_tolerance_width_m,
        )?;
        positive("gripper.motion_s", self.gripper.motion_s)?;
        let g = &self.gripper;
        if !(g.width_per_position.is_finite()
            && g.width_per_position != 0.0
            && g.width_offset_m.is_finite())
        {
            return Err(err(
                "gripper.width_per_position",
                "the width mapping must be finite and invertible".to_owned(),
            ));
        }
        let l = &self.limits;
        positive("limits.max_step_m", l.max_step_m)?;
        positive("limits.max_step_rad", l.max_step_rad)?;
        for i in 0..3 {
            let (lo, hi) = (l.workspace_min_m[i], l.workspace_max_m[i]);
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(err(
                    "limits.workspace_min_m",
                    format!("axis {i}: [{lo}, {hi}] is not a finite interval"),
                ));
            }
        }
        if !(l.width_min_m.is_finite()
            && l.width_max_m.is_finite()
            && 0.0 <= l.width_min_m
            && l.width_min_m <= l.width_max_m)
        {
            return Err(err(
                "limits.width_min_m",
                format!(
                    "[{}, {}] is not a width range",
                    l.width_min_m, l.width_max_m
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_partial_files_keep_them() {
        Ros2Config::default().validate("default").unwrap();
        let c = Ros2Config::from_toml(
            "domain = 7\nkey_mode = \"ros2dds\"\n[wrench]\ntopic = \"/ft/wrench\"\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(c.domain, Some(7));
        assert_eq!(c.key_mode, KeyMode::Ros2Dds);
        assert_eq!(c.wrench.topic, "/ft/wrench");
        assert_eq!(c.left.depth, "/pico_flexx_left/image_depth");
        // The serialised defaults read back unchanged.
        let text = toml::to_string(&Ros2Config::default()).unwrap();
        assert_eq!(
            Ros2Config::from_toml(&text, "x").unwrap(),
            Ros2Config::default()
        );
    }

    #[test]
    fn bad_files_name_the_file_and_field() {
        let e = Ros2Config::from_toml("[wrench]\ntopci = \"/x\"\n", "robot.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("robot.toml") && msg.contains("topci"), "{msg}");
        let e = Ros2Config::from_toml("[wrench]\ntopic = \"x\"\n", "robot.toml").unwrap_err();
        assert!(e.to_string().contains("wrench.topic"), "{e}");
        let e = Ros2Config::from_toml("[limits]\nmax_step_m = -1.0\n", "r.toml").unwrap_err();
        assert!(e.to_string().contains("limits.max_step_m"), "{e}");
        let e = Ros2Config::from_toml("[limits]\nworkspace_min_m = [0.0, 0.0, 2.0]\n", "r.toml")
            .unwrap_err();
        assert!(e.to_string().contains("workspace"), "{e}");
        let e = Ros2Config::from_toml("[deadlines]\nwrench_ms = 0\n", "r.toml").unwrap_err();
        assert!(e.to_string().contains("wrench_ms"), "{e}");
    }
}
