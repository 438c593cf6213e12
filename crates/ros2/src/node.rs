//! A ROS 2 node on a Zenoh session: publishers and subscriptions with rmw_zenoh's key
//! expressions, attachments and liveliness tokens.
//!
//! Follows rmw_zenoh's design document: "Nodes" (a node creates no Zenoh entity but a `NN`
//! token), "Publishers" (a Zenoh publisher per ROS publisher plus an `MP` token; every sample
//! carries the attachment of [`crate::attachment`]), "Subscriptions" (a Zenoh subscriber plus
//! an `MS` token), "Serialization/Deserialization" (CDR payloads with the encapsulation header,
//! the same bytes DDS sends, so a bridge passes them through). In zenoh-bridge-ros2dds key mode
//! no token and no attachment is declared: the bridge announces the DDS entities itself.

use crate::attachment::Attachment;
use crate::error::{Error, Result};
use crate::keyexpr::{self, KeyMode};
use crate::liveliness::{Entity, EntityKind, Qos, TopicInfo};
use crate::type_hash::type_hash;
use membrane_sensors::record::cdr::Endian;
use membrane_sensors::record::ros2::Message;
use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};
use zenoh::Wait;

/// Nanoseconds since the Unix epoch (0 before it).
pub fn unix_time_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A node: a Zenoh session, a name in the ROS graph and its liveliness token.
pub struct Node {
    session: zenoh::Session,
    domain: u32,
    mode: KeyMode,
    namespace: String,
    name: String,
    session_id: String,
    next_entity: AtomicU64,
    _token: Option<zenoh::liveliness::LivelinessToken>,
}

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Node")
            .field("name", &self.name)
            .field("namespace", &self.namespace)
            .field("domain", &self.domain)
            .field("mode", &self.mode)
            .field("session_id", &self.session_id)
            .finish()
    }
}

/// Node id of our (only) node in its session.
const NODE_ID: u64 = 0;

impl Node {
    /// Creates the node on an open session and declares its `NN` token (rmw_zenoh mode).
    pub fn new(
        session: zenoh::Session,
        domain: u32,
        mode: KeyMode,
        namespace: &str,
        name: &str,
    ) -> Result<Arc<Self>> {
        let session_id = session.zid().to_string();
        let mut node = Self {
            session,
            domain,
            mode,
            namespace: namespace.to_owned(),
            name: name.to_owned(),
            session_id,
            next_entity: AtomicU64::new(NODE_ID + 1),
            _token: None,
        };
        if mode == KeyMode::RmwZenoh {
            let entity = node.entity(NODE_ID, EntityKind::Node, None);
            node._token = Some(node.declare_token(&entity)?);
        }
        Ok(Arc::new(node))
    }

    /// The session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The ROS domain id.
    pub fn domain(&self) -> u32 {
        self.domain
    }

    /// The key-expression layout.
    pub fn key_mode(&self) -> KeyMode {
        self.mode
    }

    /// The node's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn entity(&self, entity_id: u64, kind: EntityKind, topic: Option<TopicInfo>) -> Entity {
        Entity {
            domain: self.domain,
            session_id: self.session_id.clone(),
            node_id: NODE_ID,
            entity_id,
            kind,
            enclave: "/".to_owned(),
            namespace: self.namespace.clone(),
            node_name: self.name.clone(),
            topic,
        }
    }

    fn declare_token(&self, entity: &Entity) -> Result<zenoh::liveliness::LivelinessToken> {
        let key = entity.keyexpr()?;
        self.session
            .liveliness()
            .declare_token(key.clone())
            .wait()
            .map_err(|e| Error::zenoh(format!("declaring liveliness token {key}"), e))
    }

    fn endpoint(
        &self,
        kind: EntityKind,
        topic: &str,
        ros_type: &str,
        qos: Qos,
    ) -> Result<(Entity, Option<zenoh::liveliness::LivelinessToken>)> {
        keyexpr::validate_topic(topic)?;
        let id = self.next_entity.fetch_add(1, Ordering::Relaxed);
        let entity = self.entity(
            id,
            kind,
            Some(TopicInfo {
                name: topic.to_owned(),
                ros_type: ros_type.to_owned(),
                type_hash: type_hash(ros_type)?,
                qos,
            }),
        );
        let token = match self.mode {
            KeyMode::RmwZenoh => Some(self.declare_token(&entity)?),
            KeyMode::Ros2Dds => None,
        };
        Ok((entity, token))
    }

    /// Declares a publisher of `M` on `topic`.
    pub fn publisher<M: Message>(&self, topic: &str, qos: Qos) -> Result<Publisher<M>> {
        let (entity, token) = self.endpoint(EntityKind::Publisher, topic, M::TYPE_NAME, qos)?;
        let key = keyexpr::topic_key(
            self.mode,
            self.domain,
            topic,
            M::TYPE_NAME,
            &type_hash(M::TYPE_NAME)?,
        )?;
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(match qos.reliability {
                crate::liveliness::Reliability::Reliable => zenoh::qos::CongestionControl::Block,
                crate::liveliness::Reliability::BestEffort => zenoh::qos::CongestionControl::Drop,
            })
            .wait()
            .map_err(|e| Error::zenoh(format!("declaring publisher {key}"), e))?;
        Ok(Publisher {
            publisher,
            key,
            topic: topic.to_owned(),
            gid: entity.gid()?,
            attach: self.mode == KeyMode::RmwZenoh,
            sequence: AtomicI64::new(0),
            _token: token,
            _type: PhantomData,
        })
    }

    /// Subscribes to `topic`, calling `handler` on Zenoh's thread with each sample, decoded
    /// or with what was wrong with it.
    pub fn subscribe<M, F>(&self, topic: &str, qos: Qos, handler: F) -> Result<Subscription>
    where
        M: Message + Send + 'static,
        F: Fn(Received<M>) + Send + Sync + 'static,
    {
        let (_, token) = self.endpoint(EntityKind::Subscription, topic, M::TYPE_NAME, qos)?;
        let key = keyexpr::topic_subscription_key(self.mode, self.domain, topic)?;
        let expected_hash = type_hash(M::TYPE_NAME)?;
        let mode = self.mode;
        let topic_name = topic.to_owned();
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample: zenoh::sample::Sample| {
                let received_at = Instant::now();
                let key = sample.key_expr().as_str().to_owned();
                let attachment = sample
                    .attachment()
                    .map(|a| Attachment::decode(&a.to_bytes()));
                let fault = |kind: FaultKind| {
                    Received::Fault(SampleFault {
                        key: key.clone(),
                        kind,
                    })
                };
                if mode == KeyMode::RmwZenoh {
                    match keyexpr::parse_topic_key(&key) {
                        Some(k) if k.ros_type == M::TYPE_NAME && k.type_hash == expected_hash => {}
                        Some(k) => {
                            handler(fault(FaultKind::WrongType {
                                ros_type: k.ros_type,
                                type_hash: k.type_hash,
                            }));
                            return;
                        }
                        None => {
                            handler(fault(FaultKind::WrongType {
                                ros_type: "?".to_owned(),
                                type_hash: "?".to_owned(),
                            }));
                            return;
                        }
                    }
                }
                let attachment = match attachment {
                    None => None,
                    Some(Ok(a)) => Some(a),
                    Some(Err(e)) => {
                        handler(fault(FaultKind::BadAttachment(e.to_string())));
                        return;
                    }
                };
                let payload = sample.payload().to_bytes();
                match M::decode_cdr(&payload) {
                    Ok(msg) => handler(Received::Message(
                        msg,
                        SampleInfo {
                            topic: topic_name.clone(),
                            key,
                            attachment,
                            received_at,
                            received_unix_ns: unix_time_ns(),
                        },
                    )),
                    Err(e) => handler(fault(FaultKind::Malformed(e.to_string()))),
                }
            })
            .wait()
            .map_err(|e| Error::zenoh(format!("declaring subscriber {key}"), e))?;
        Ok(Subscription {
            _subscriber: subscriber,
            _token: token,
        })
    }
}

/// A publisher of one message type on one topic.
pub struct Publisher<M> {
    publisher: zenoh::pubsub::Publisher<'static>,
    key: String,
    topic: String,
    gid: [u8; 16],
    attach: bool,
    sequence: AtomicI64,
    _token: Option<zenoh::liveliness::LivelinessToken>,
    _type: PhantomData<fn(&M)>,
}

impl<M> std::fmt::Debug for Publisher<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher").field("key", &self.key).finish()
    }
}

impl<M: Message> Publisher<M> {
    /// The key expression samples are put on.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Publishes a message (little-endian CDR, and in rmw_zenoh mode the attachment).
    pub fn publish(&self, msg: &M) -> Result<()> {
        self.publish_cdr(msg.encode_cdr(Endian::Little))
    }

    /// Publishes an already encoded CDR payload.
    pub fn publish_cdr(&self, payload: Vec<u8>) -> Result<()> {
        let mut put = self.publisher.put(payload);
        if self.attach {
            let sequence_number = self.sequence.fetch_add(1, Ordering::Relaxed) + 1;
            let attachment = Attachment {
                sequence_number,
                source_timestamp_ns: i64::try_from(unix_time_ns()).unwrap_or(i64::MAX),
                source_gid: self.gid,
            };
            put = put.attachment(attachment.encode().to_vec());
        }
        put.wait()
            .map_err(|e| Error::zenoh(format!("publishing on {}", self.key), e))
    }
}

/// A live subscription; dropping it undeclares the subscriber and its token.
pub struct Subscription {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _token: Option<zenoh::liveliness::LivelinessToken>,
}

impl std::fmt::Debug for Subscription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscription").finish()
    }
}

/// Where and when a sample came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleInfo {
    /// The topic subscribed to.
    pub topic: String,
    /// The sample's key expression.
    pub key: String,
    /// rmw_zenoh's attachment, when the publisher sent one.
    pub attachment: Option<Attachment>,
    /// Arrival on this host (monotonic clock).
    pub received_at: Instant,
    /// Arrival on this host, ns since the Unix epoch.
    pub received_unix_ns: u64,
}

/// What a subscription hands its handler.
#[derive(Debug)]
pub enum Received<M> {
    /// A decoded message.
    Message(M, SampleInfo),
    /// A sample that could not be used.
    Fault(SampleFault),
}

/// A sample that could not be used, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleFault {
    /// Its key expression.
    pub key: String,
    /// What was wrong.
    pub kind: FaultKind,
}

/// Why a sample was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultKind {
    /// The key names another type or another hash.
    WrongType {
        /// The type in the key.
        ros_type: String,
        /// The hash in the key.
        type_hash: String,
    },
    /// The payload is not a valid CDR encoding of the type.
    Malformed(String),
    /// The attachment is not rmw_zenoh's layout.
    BadAttachment(String),
}
