//! rmw_zenoh's liveliness tokens: how a node, its publishers and its subscriptions announce
//! themselves, so that `ros2 node list` and `ros2 topic list` on an rmw_zenoh system show them.
//!
//! rmw_zenoh's design document ("Graph Cache", "Nodes", "Publishers", "Subscriptions",
//! "Namespaces") describes a token per entity whose key expression encodes the entity:
//!
//! ```text
//! @ros2_lv/<domain>/<session id>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node name>
//!     [/<topic>/<DDS type name>/<type hash>/<QoS>]
//! ```
//!
//! with `kind` `NN` (node), `MP` (publisher) or `MS` (subscription), every `/` inside a name
//! replaced by `%` (an empty namespace or enclave `/` becomes `%`), and the QoS in rmw_zenoh's
//! compact form where values equal to its defaults are left empty (see [`Qos::keyexpr`]).

use crate::error::{Error, Result};
use crate::keyexpr::{dds_type_name, ros_type_name};
use sha2::{Digest, Sha256};

/// The admin space prefix of every token.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// Kind of a graph entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
    /// A service server (`SS`), only parsed.
    Service,
    /// A service client (`SC`), only parsed.
    Client,
}

impl EntityKind {
    /// The token's two letters.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
            Self::Service => "SS",
            Self::Client => "SC",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "NN" => Self::Node,
            "MP" => Self::Publisher,
            "MS" => Self::Subscription,
            "SS" => Self::Service,
            "SC" => Self::Client,
            _ => return None,
        })
    }
}

/// Reliability policy (values of `rmw_qos_reliability_policy_e`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Reliability {
    /// Retried until delivered (rmw_zenoh's default).
    #[default]
    Reliable,
    /// May drop samples (sensor data).
    BestEffort,
}

/// Durability policy (values of `rmw_qos_durability_policy_e`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// Only to subscriptions alive at publication (rmw_zenoh's default).
    #[default]
    Volatile,
    /// Late joiners get the last samples.
    TransientLocal,
}

/// The QoS an entity announces (history is always keep-last).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Keep-last depth.
    pub depth: u32,
}

impl Default for Qos {
    /// rclcpp's default: reliable, volatile, keep last 10.
    fn default() -> Self {
        Self {
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            depth: 10,
        }
    }
}

/// rmw_zenoh's default depth, left out of the token.
const DEFAULT_DEPTH: u32 = 42;

impl Qos {
    /// rclcpp's sensor-data profile: best effort, keep last 5.
    pub fn sensor_data() -> Self {
        Self {
            reliability: Reliability::BestEffort,
            durability: Durability::Volatile,
            depth: 5,
        }
    }

    /// rmw_zenoh's compact form: `reliability:durability:history,depth:deadline_s,deadline_ns:
    /// lifespan_s,lifespan_ns:liveliness,lease_s,lease_ns`, each value empty when it is
    /// rmw_zenoh's default (reliable, volatile, keep last 42, infinite durations, automatic
    /// liveliness). Reliable, volatile, depth 10 is `::,10:,:,:,,`.
    pub fn keyexpr(&self) -> String {
        let reliability = match self.reliability {
            Reliability::Reliable => String::new(),
            Reliability::BestEffort => "2".to_owned(),
        };
        let durability = match self.durability {
            Durability::Volatile => String::new(),
            Durability::TransientLocal => "1".to_owned(),
        };
        let depth = if self.depth == DEFAULT_DEPTH {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("{reliability}:{durability}:,{depth}:,:,:,,")
    }

    /// Parses the compact form back (reliability, durability and depth; the other fields must
    /// be defaults or any value, they are not kept).
    pub fn parse(s: &str) -> Option<Self> {
        let parts: Vec<&str> = s.split(':').collect();
        if parts.len() != 6 {
            return None;
        }
        let reliability = match parts[0] {
            "" | "1" => Reliability::Reliable,
            "2" => Reliability::BestEffort,
            _ => return None,
        };
        let durability = match parts[1] {
            "" | "2" => Durability::Volatile,
            "1" => Durability::TransientLocal,
            _ => return None,
        };
        let (_history, depth) = parts[2].split_once(',')?;
        let depth = if depth.is_empty() {
            DEFAULT_DEPTH
        } else {
            depth.parse().ok()?
        };
        Some(Self {
            reliability,
            durability,
            depth,
        })
    }
}

/// `/` to `%`; the empty name becomes `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".to_owned()
    } else {
        name.replace('/', "%")
    }
}

/// `%` to `/`.
pub fn demangle(name: &str) -> String {
    name.replace('%', "/")
}

/// The topic part of a publisher's or subscription's token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Fully qualified topic name.
    pub name: String,
    /// ROS 2 type name.
    pub ros_type: String,
    /// RIHS01 type hash.
    pub type_hash: String,
    /// QoS.
    pub qos: Qos,
}

/// One graph entity as its liveliness token describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entity {
    /// ROS domain id.
    pub domain: u32,
    /// Zenoh session id (hex).
    pub session_id: String,
    /// Node id within the session.
    pub node_id: u64,
    /// Entity id within the session (the node id for a node).
    pub entity_id: u64,
    /// Kind.
    pub kind: EntityKind,
    /// Security enclave (`/`).
    pub enclave: String,
    /// Node namespace (`/` for none).
    pub namespace: String,
    /// Node name.
    pub node_name: String,
    /// Topic, type, hash and QoS, for publishers and subscriptions.
    pub topic: Option<TopicInfo>,
}

impl Entity {
    /// The token's key expression.
    pub fn keyexpr(&self) -> Result<String> {
        let mut key = format!(
            "{ADMIN_SPACE}/{}/{}/{}/{}/{}/{}/{}/{}",
            self.domain,
            self.session_id,
            self.node_id,
            self.entity_id,
            self.kind.as_str(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.node_name),
        );
        if let Some(t) = &self.topic {
            key.push_str(&format!(
                "/{}/{}/{}/{}",
                mangle(&t.name),
                dds_type_name(&t.ros_type)?,
                mangle(&t.type_hash),
                t.qos.keyexpr()
            ));
        }
        Ok(key)
    }

    /// A GID for the entity: the first 16 bytes of the SHA-256 of its token (rmw_zenoh hashes
    /// the same text with XXH3-128; a GID only has to be unique and stable).
    pub fn gid(&self) -> Result<[u8; 16]> {
        let digest = Sha256::digest(self.keyexpr()?.as_bytes());
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&digest[..16]);
        Ok(gid)
    }

    /// Parses a token's key expression.
    pub fn parse(key: &str) -> Result<Self> {
        let bad = |reason: &str| Error::Liveliness {
            token: key.to_owned(),
            reason: reason.to_owned(),
        };
        let parts: Vec<&str> = key.split('/').collect();
        if parts.len() < 9 {
            return Err(bad("fewer than 9 parts"));
        }
        if parts[0] != ADMIN_SPACE {
            return Err(bad("not in the @ros2_lv admin space"));
        }
        if parts.iter().any(|p| p.is_empty()) {
            return Err(bad("empty part"));
        }
        let num = |s: &str, what: &str| {
            s.parse::<u64>()
                .map_err(|_| bad(&format!("{what} {s:?} is not a number")))
        };
        let kind = EntityKind::parse(parts[5]).ok_or_else(|| bad("unknown entity kind"))?;
        let topic = match (kind, parts.len()) {
            (EntityKind::Node, 9) => None,
            (EntityKind::Node, _) => return Err(bad("a node token has 9 parts")),
            // Later rmw_zenoh versions may append parts; the first 13 are this layout.
            (_, n) if n >= 13 => Some(TopicInfo {
                name: demangle(parts[9]),
                ros_type: ros_type_name(parts[10])
                    .ok_or_else(|| bad("type is not pkg::msg::dds_::Type_"))?,
                type_hash: demangle(parts[11]),
                qos: Qos::parse(parts[12]).ok_or_else(|| bad("bad QoS"))?,
            }),
            _ => return Err(bad("an endpoint token has at least 13 parts")),
        };
        Ok(Self {
            domain: u32::try_from(num(parts[1], "domain")?).map_err(|_| bad("domain too large"))?,
            session_id: parts[2].to_owned(),
            node_id: num(parts[3], "node id")?,
            entity_id: num(parts[4], "entity id")?,
            kind,
            enclave: demangle(parts[6]),
            namespace: demangle(parts[7]),
            node_name: demangle(parts[8]),
            topic,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_compact_form_matches_rmw_zenoh() {
        assert_eq!(Qos::default().keyexpr(), "::,10:,:,:,,");
        assert_eq!(Qos::sensor_data().keyexpr(), "2::,5:,:,:,,");
        let latched = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::TransientLocal,
            depth: 1,
        };
        assert_eq!(latched.keyexpr(), ":1:,1:,:,:,,");
        for q in [Qos::default(), Qos::sensor_data(), latched] {
            assert_eq!(Qos::parse(&q.keyexpr()), Some(q));
        }
        assert_eq!(Qos::parse("::,:,:,:,,").unwrap().depth, 42);
        assert!(Qos::parse("x::,:,:,:,,").is_none());
    }

    #[test]
    fn tokens_have_rmw_zenohs_layout() {
        let node = Entity {
            domain: 0,
            session_id: "1b98790c445491809533e78cc3304fd5".into(),
            node_id: 0,
            entity_id: 0,
            kind: EntityKind::Node,
            enclave: "/".into(),
            namespace: "/".into(),
            node_name: "membrane".into(),
            topic: None,
        };
        assert_eq!(
            node.keyexpr().unwrap(),
            "@ros2_lv/0/1b98790c445491809533e78cc3304fd5/0/0/NN/%/%/membrane"
        );
        let publisher = Entity {
            entity_id: 10,
            kind: EntityKind::Publisher,
            topic: Some(TopicInfo {
                name: "/lyrg/image_raw".into(),
                ros_type: "sensor_msgs/msg/Image".into(),
                type_hash:
                    "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47".into(),
                qos: Qos::default(),
            }),
            ..node.clone()
        };
        let key = publisher.keyexpr().unwrap();
        assert_eq!(
            key,
            "@ros2_lv/0/1b98790c445491809533e78cc3304fd5/0/10/MP/%/%/membrane/%lyrg%image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47/::,10:,:,:,,"
        );
        assert_eq!(Entity::parse(&key).unwrap(), publisher);
        assert_eq!(Entity::parse(&node.keyexpr().unwrap()).unwrap(), node);
        assert_ne!(publisher.gid().unwrap(), node.gid().unwrap());
    }

    #[test]
    fn foreign_tokens_parse_or_fail_cleanly() {
        // A token as a Jazzy static_transform_publisher announces it.
        let key = "@ros2_lv/87/35014fbe89d585c32f08f47d73e62323/0/11/MP/%/%/static_transform_publisher_QjRTOJWJVsBx8onc/%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/:1:,1:,:,:,,";
        let e = Entity::parse(key).unwrap();
        assert_eq!(e.domain, 87);
        let t = e.topic.unwrap();
        assert_eq!(t.name, "/tf_static");
        assert_eq!(t.ros_type, "tf2_msgs/msg/TFMessage");
        assert_eq!(t.qos.durability, Durability::TransientLocal);
        for bad in [
            "@ros2_lv/0/z/0/0/NN/%/%",
            "@other/0/z/0/0/NN/%/%/n",
            "@ros2_lv/x/z/0/0/NN/%/%/n",
            "@ros2_lv/0/z/0/0/XX/%/%/n",
            "@ros2_lv/0/z/0/1/MP/%/%/n/%t/bad/h/::,:,:,:,,",
            "@ros2_lv/0/z/0/1/MP/%/%/n/%t",
        ] {
            assert!(Entity::parse(bad).is_err(), "{bad}");
        }
    }
}
