//! Zenoh key expressions of ROS 2 topics, in rmw_zenoh's layout or zenoh-bridge-ros2dds's.
//!
//! - rmw_zenoh (its design document, "Topic and Service name mapping to Zenoh key
//!   expressions"): `<domain_id>/<topic without its leading slash>/<DDS type name>/<type hash>`,
//!   e.g. `0/pico_flexx_left/image_depth/sensor_msgs::msg::dds_::Image_/RIHS01_d31d…`. The DDS
//!   type name is `pkg::msg::dds_::Type_`, the hash is the type's RIHS01 hash
//!   ([`crate::type_hash`]).
//! - zenoh-bridge-ros2dds: the topic name without its leading slash (`pico_flexx_left/image_depth`),
//!   no domain (the bridge holds one DDS domain), no type in the key.
//!
//! Topic names are checked before they become keys: ROS 2 name characters only
//! (`[A-Za-z0-9_/]`), absolute, no empty level, so a name can never turn into a Zenoh wildcard.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which key-expression layout topics use on the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KeyMode {
    /// rmw_zenoh (`RMW_IMPLEMENTATION=rmw_zenoh_cpp`): domain, topic, type and hash in the key,
    /// liveliness tokens, attachments.
    #[default]
    RmwZenoh,
    /// zenoh-bridge-ros2dds in front of a DDS system: the topic name only.
    #[serde(rename = "ros2dds")]
    Ros2Dds,
}

impl std::str::FromStr for KeyMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "rmw_zenoh" | "rmw-zenoh" => Ok(Self::RmwZenoh),
            "ros2dds" | "zenoh-bridge-ros2dds" | "zenoh_bridge_ros2dds" => Ok(Self::Ros2Dds),
            other => Err(Error::Config {
                source_name: "key mode".to_owned(),
                field: "key_mode".to_owned(),
                reason: format!("{other:?} is not rmw_zenoh or ros2dds"),
            }),
        }
    }
}

/// Checks a fully qualified topic name (`/pico_flexx_left/image_depth`).
pub fn validate_topic(topic: &str) -> Result<()> {
    let bad = |reason: &str| Error::TopicName {
        topic: topic.to_owned(),
        reason: reason.to_owned(),
    };
    let rest = topic
        .strip_prefix('/')
        .ok_or_else(|| bad("must start with '/'"))?;
    if rest.is_empty() {
        return Err(bad("is empty"));
    }
    if rest.split('/').any(str::is_empty) {
        return Err(bad("has an empty level ('//' or a trailing '/')"));
    }
    if let Some(c) = rest
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '/'))
    {
        return Err(bad(&format!(
            "has the character {c:?} (allowed: A-Z a-z 0-9 _ /)"
        )));
    }
    if rest
        .split('/')
        .any(|level| level.starts_with(|c: char| c.is_ascii_digit()))
    {
        return Err(bad("has a level starting with a digit"));
    }
    Ok(())
}

/// The DDS type name of a ROS 2 type: `sensor_msgs/msg/Image` is `sensor_msgs::msg::dds_::Image_`.
pub fn dds_type_name(ros_type: &str) -> Result<String> {
    let parts: Vec<&str> = ros_type.split('/').collect();
    match parts.as_slice() {
        [pkg, kind, name] if !pkg.is_empty() && !kind.is_empty() && !name.is_empty() => {
            Ok(format!("{pkg}::{kind}::dds_::{name}_"))
        }
        _ => Err(Error::TypeDescription {
            type_name: ros_type.to_owned(),
            reason: "is not pkg/msg/Type".to_owned(),
        }),
    }
}

/// Inverse of [`dds_type_name`]; `None` for names not in that form.
pub fn ros_type_name(dds_type: &str) -> Option<String> {
    let parts: Vec<&str> = dds_type.split("::").collect();
    match parts.as_slice() {
        [pkg, kind, "dds_", name] => {
            let name = name.strip_suffix('_')?;
            (!pkg.is_empty() && !kind.is_empty() && !name.is_empty())
                .then(|| format!("{pkg}/{kind}/{name}"))
        }
        _ => None,
    }
}

/// The key expression a publisher of `topic` with type `ros_type` (hash `type_hash`) puts on.
pub fn topic_key(
    mode: KeyMode,
    domain: u32,
    topic: &str,
    ros_type: &str,
    type_hash: &str,
) -> Result<String> {
    validate_topic(topic)?;
    let name = topic.trim_start_matches('/');
    Ok(match mode {
        KeyMode::RmwZenoh => format!("{domain}/{name}/{}/{type_hash}", dds_type_name(ros_type)?),
        KeyMode::Ros2Dds => name.to_owned(),
    })
}

/// The key expression a subscriber of `topic` declares: every type on the topic, so that a
/// publisher of another type (or another hash) is seen and counted instead of silently missed.
pub fn topic_subscription_key(mode: KeyMode, domain: u32, topic: &str) -> Result<String> {
    validate_topic(topic)?;
    let name = topic.trim_start_matches('/');
    Ok(match mode {
        KeyMode::RmwZenoh => format!("{domain}/{name}/*/*"),
        KeyMode::Ros2Dds => name.to_owned(),
    })
}

/// A data key expression of rmw_zenoh's layout, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicKey {
    /// ROS domain id.
    pub domain: u32,
    /// Fully qualified topic name, with its leading slash.
    pub topic: String,
    /// ROS 2 type name (`pkg/msg/Type`).
    pub ros_type: String,
    /// Type hash (`RIHS01_...`, or what the publisher sent).
    pub type_hash: String,
}

/// Parses `<domain>/<topic>/<DDS type>/<hash>`; `None` for keys of another layout.
pub fn parse_topic_key(key: &str) -> Option<TopicKey> {
    let (domain, rest) = key.split_once('/')?;
    let domain: u32 = domain.parse().ok()?;
    let (rest, hash) = rest.rsplit_once('/')?;
    let (topic, dds) = rest.rsplit_once('/')?;
    if topic.is_empty() || hash.is_empty() {
        return None;
    }
    Some(TopicKey {
        domain,
        topic: format!("/{topic}"),
        ros_type: ros_type_name(dds)?,
        type_hash: hash.to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMAGE_HASH: &str =
        "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";

    #[test]
    fn rmw_zenoh_keys_have_domain_topic_type_and_hash() {
        let key = topic_key(
            KeyMode::RmwZenoh,
            3,
            "/pico_flexx_left/image_depth",
            "sensor_msgs/msg/Image",
            IMAGE_HASH,
        )
        .unwrap();
        assert_eq!(
            key,
            format!("3/pico_flexx_left/image_depth/sensor_msgs::msg::dds_::Image_/{IMAGE_HASH}")
        );
        let parsed = parse_topic_key(&key).unwrap();
        assert_eq!(parsed.domain, 3);
        assert_eq!(parsed.topic, "/pico_flexx_left/image_depth");
        assert_eq!(parsed.ros_type, "sensor_msgs/msg/Image");
        assert_eq!(parsed.type_hash, IMAGE_HASH);
        assert_eq!(
            topic_subscription_key(KeyMode::RmwZenoh, 3, "/tf").unwrap(),
            "3/tf/*/*"
        );
    }

    #[test]
    fn bridge_keys_are_the_topic_name() {
        assert_eq!(
            topic_key(
                KeyMode::Ros2Dds,
                7,
                "/netft_data",
                "geometry_msgs/msg/WrenchStamped",
                "x"
            )
            .unwrap(),
            "netft_data"
        );
        assert_eq!("ros2dds".parse::<KeyMode>().unwrap(), KeyMode::Ros2Dds);
        assert!("dds".parse::<KeyMode>().is_err());
    }

    #[test]
    fn topic_names_cannot_become_wildcards() {
        for bad in [
            "tf", "/", "/a//b", "/a/", "/a/*", "/a/**", "/a$b", "/a/1b", "/a b", "/ä",
        ] {
            assert!(validate_topic(bad).is_err(), "{bad}");
        }
        validate_topic("/cartesian_compliance_controller/target_frame").unwrap();
    }

    #[test]
    fn dds_type_names_round_trip() {
        assert_eq!(
            dds_type_name("tf2_msgs/msg/TFMessage").unwrap(),
            "tf2_msgs::msg::dds_::TFMessage_"
        );
        assert_eq!(
            ros_type_name("tf2_msgs::msg::dds_::TFMessage_").unwrap(),
            "tf2_msgs/msg/TFMessage"
        );
        assert!(dds_type_name("Image").is_err());
        assert!(ros_type_name("sensor_msgs::Image").is_none());
        assert!(parse_topic_key("x/a/b/c").is_none());
        assert!(parse_topic_key("0/sensor_msgs::msg::dds_::Image_/h").is_none());
    }
}
