//! Where a topic lives on Zenoh, in either of the two layouts ROS 2 robots use:
//! - rmw_zenoh (ROS 2's own Zenoh middleware, as of Jazzy, `rmw_zenoh_cpp` 0.2.4 and later):
//!   data on `<domain>/<topic>/<type>/<hash>`, every sample with a 33-byte attachment
//!   (sequence number, source time, publisher GID), and liveliness tokens under `@ros2_lv`
//!   that make nodes and topics show in `ros2 node list` / `ros2 topic list`;
//! - zenoh-bridge-ros2dds (robots on DDS): data on the plain topic name, no attachment.
//!
//! Both carry the CDR payload with its header ([`crate::msg::encode`]).

use crate::msg::RosMessage;

/// The key layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyStyle {
    /// rmw_zenoh's, in a ROS domain (`ROS_DOMAIN_ID`, 0 by default).
    Rmw {
        /// The ROS domain id.
        domain: u32,
    },
    /// zenoh-bridge-ros2dds's plain keys (its default `namespace: "/"`).
    Bridge,
}

impl KeyStyle {
    /// The data key of `topic` (fully qualified, `/r0/cmd_vel`) carrying `M`.
    pub fn topic<M: RosMessage>(self, topic: &str) -> String {
        match self {
            KeyStyle::Rmw { domain } => format!("{domain}/{}/{}/{}", strip(topic), dds_type(M::NAME), M::TYPE_HASH),
            KeyStyle::Bridge => strip(topic).to_string(),
        }
    }

    /// A key matching `topic` with any type (rmw: the type and hash are the last two chunks).
    pub fn topic_any_type(self, topic: &str) -> String {
        match self {
            KeyStyle::Rmw { domain } => format!("{domain}/{}/*/*", strip(topic)),
            KeyStyle::Bridge => strip(topic).to_string(),
        }
    }

    /// Whether samples carry rmw_zenoh's attachment and entities declare liveliness tokens.
    pub fn is_rmw(self) -> bool {
        matches!(self, KeyStyle::Rmw { .. })
    }
}

/// `/r0/cmd_vel` → `r0/cmd_vel` (one leading and one trailing slash dropped, as rmw_zenoh does).
fn strip(topic: &str) -> &str {
    let t = topic.strip_prefix('/').unwrap_or(topic);
    t.strip_suffix('/').unwrap_or(t)
}

/// `geometry_msgs/msg/Twist` → `geometry_msgs::msg::dds_::Twist_` (the DDS-mangled type name).
pub fn dds_type(name: &str) -> String {
    match name.rsplit_once('/') {
        Some((ns, ty)) => format!("{}::dds_::{ty}_", ns.replace('/', "::")),
        None => format!("dds_::{name}_"),
    }
}

/// A name in a liveliness token: each `/` becomes `%`.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The QoS field of a publisher's or subscriber's token, as rmw_zenoh writes it: a field left
/// empty where it equals rmw_zenoh's default (reliable, volatile, keep-last, depth 42,
/// infinite deadline, lifespan and lease, automatic liveliness).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliable (else best effort).
    pub reliable: bool,
    /// Keep-last depth.
    pub depth: usize,
}

impl Qos {
    /// Reliable, volatile, keep-last `depth`.
    pub fn reliable(depth: usize) -> Self {
        Self { reliable: true, depth }
    }

    fn token(self) -> String {
        let rel = if self.reliable { "" } else { "2" };
        let depth = if self.depth == 42 { String::new() } else { self.depth.to_string() };
        format!("{rel}::,{depth}:,:,:,,")
    }
}

/// A node, as rmw_zenoh names it in liveliness tokens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeName {
    /// The ROS domain.
    pub domain: u32,
    /// The Zenoh session's id (lowercase hex).
    pub zid: String,
    /// The node's entity number.
    pub id: u64,
    /// `/` or `/r0`.
    pub namespace: String,
    /// `facepilot_control`.
    pub name: String,
}

/// A publisher (`MP`) or a subscriber (`MS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entity {
    /// A publisher.
    Publisher,
    /// A subscriber.
    Subscriber,
}

impl NodeName {
    fn prefix(&self, entity_id: u64, kind: &str) -> String {
        // The default enclave, `/`.
        format!(
            "@ros2_lv/{}/{}/{}/{entity_id}/{kind}/%/{}/{}",
            self.domain,
            self.zid,
            self.id,
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's own token.
    pub fn token(&self) -> String {
        self.prefix(self.id, "NN")
    }

    /// The token of an entity `entity_id` of this node on `topic` carrying `M`.
    pub fn entity_token<M: RosMessage>(&self, entity: Entity, entity_id: u64, topic: &str, qos: Qos) -> String {
        let kind = match entity {
            Entity::Publisher => "MP",
            Entity::Subscriber => "MS",
        };
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity_id, kind),
            mangle(topic),
            dds_type(M::NAME),
            M::TYPE_HASH,
            qos.token()
        )
    }
}

/// rmw_zenoh's per-sample attachment (Jazzy from 0.2.4): the publisher's sequence number and
/// the source time (ns since the Unix epoch), both i64 little-endian, then the 16-byte GID with
/// its length as one LEB128 byte (Zenoh's serializer, which rmw_zenoh uses). A subscriber
/// drops a sample without it.
pub fn attachment(seq: i64, source_time_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    let mut a = Vec::with_capacity(33);
    a.extend_from_slice(&seq.to_le_bytes());
    a.extend_from_slice(&source_time_ns.to_le_bytes());
    a.push(16);
    a.extend_from_slice(gid);
    a
}

/// A fully qualified topic name from a namespace and a name relative to it
/// (`/r0` + `cmd_vel` → `/r0/cmd_vel`; a name starting with `/` is absolute).
pub fn qualify(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        return name.to_string();
    }
    if namespace == "/" || namespace.is_empty() { format!("/{name}") } else { format!("{namespace}/{name}") }
}

/// Checks a namespace as ROS 2 would (`/`, or `/a/b`: letters, digits and `_`, no empty or
/// digit-led part), and returns it in canonical form (`r0` → `/r0`).
pub fn namespace(ns: &str) -> Result<String, String> {
    let ns = if ns.starts_with('/') { ns.to_string() } else { format!("/{ns}") };
    if ns == "/" {
        return Ok(ns);
    }
    let ns = ns.strip_suffix('/').unwrap_or(&ns).to_string();
    for part in ns[1..].split('/') {
        let ok = !part.is_empty()
            && !part.starts_with(|c: char| c.is_ascii_digit())
            && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ok {
            return Err(format!(
                "namespace {ns:?}: each part must be letters, digits and _, not start with a digit (e.g. /r0)"
            ));
        }
    }
    Ok(ns)
}
