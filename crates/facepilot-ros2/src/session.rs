//! A Zenoh session for ROS 2: where it connects or listens, what guards it off loopback, and a
//! ROS 2 node on it whose publishers stamp every sample as rmw_zenoh does and whose entities
//! declare the liveliness tokens that ROS 2's graph tools read.
//!
//! Every call here blocks (Zenoh's `wait`): run it on a thread of its own, not inside an
//! async task.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::marker::PhantomData;
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

use crate::keys::{Entity, KeyStyle, NodeName, Qos, attachment};
use crate::msg::{RosMessage, encode};

/// What can go wrong on the ROS 2 side.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// The options do not make a session.
    #[error("{0}")]
    Config(String),
    /// Zenoh refused (opening the session, declaring an entity, publishing).
    #[error("zenoh: {what}: {source}")]
    Zenoh {
        /// What we were doing.
        what: String,
        /// What Zenoh said.
        source: zenoh::Error,
    },
}

fn zenoh_err(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> Ros2Error {
    let what = what.into();
    move |source| Ros2Error::Zenoh { what, source }
}

/// The session's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// A peer (what ROS 2 nodes are under rmw_zenoh).
    #[default]
    Peer,
    /// A client of a router.
    Client,
    /// A router (what `rmw_zenohd` and `zenohd` are): others connect to it and find each other.
    Router,
}

/// How to join the Zenoh network.
#[derive(Debug, Clone, Default)]
pub struct ZenohOptions {
    /// The session's role.
    pub mode: Mode,
    /// Endpoints to connect to (`tcp/HOST:7447`, `tls/HOST:7447`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// A Zenoh configuration file (JSON5) underneath: TLS certificates
    /// (`transport/link/tls/…`), user and password (`transport/auth/usrpwd/…`), access control.
    pub config_file: Option<PathBuf>,
    /// Allow plain TCP or no authentication off loopback.
    pub insecure: bool,
    /// Endpoints to connect to when neither `connect` nor the configuration file name any.
    pub fallback_connect: Vec<String>,
    /// Endpoints to listen on when neither `listen` nor the configuration file name any.
    pub fallback_listen: Vec<String>,
}

/// Every endpoint a configuration value names, whatever its shape (a list, a list per mode,
/// `{locators: […]}` entries): its strings holding a `/`.
fn endpoints_in(v: &serde_json::Value, out: &mut Vec<String>) {
    match v {
        serde_json::Value::String(s) if s.contains('/') => out.push(s.clone()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| endpoints_in(x, out)),
        serde_json::Value::Object(o) => o.values().for_each(|x| endpoints_in(x, out)),
        _ => {}
    }
}

/// Whether an endpoint (`proto/host:port[#…]`) stays on this machine.
fn on_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let address = address.split(['#', '?']).next().unwrap_or(address);
    let host = match address.rsplit_once(':') {
        Some((h, _)) => h.trim_start_matches('[').trim_end_matches(']'),
        None => address,
    };
    host == "localhost" || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

impl ZenohOptions {
    /// The Zenoh configuration, refusing an unguarded endpoint off loopback (as our own link
    /// refuses to bind one without a token).
    pub fn config(&self) -> Result<zenoh::Config, Ros2Error> {
        let bad = |e: zenoh::Error| Ros2Error::Config(format!("zenoh configuration: {e}"));
        let mut c = match &self.config_file {
            Some(p) => zenoh::Config::from_file(p)
                .map_err(|e| Ros2Error::Config(format!("reading the zenoh configuration {}: {e}", p.display())))?,
            None => zenoh::Config::default(),
        };
        let mode = match self.mode {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        };
        c.insert_json5("mode", &format!("{mode:?}")).map_err(bad)?;
        // As rmw_zenoh: no multicast scouting; peers meet through the endpoints given.
        c.insert_json5("scouting/multicast/enabled", "false").map_err(bad)?;
        // JSON for zenoh's `insert_json5`.
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        // A configuration file's own endpoints stand (we add ours only where it names none),
        // and are checked like ours.
        let from_file = |c: &zenoh::Config, key: &str| -> Result<Option<Vec<String>>, Ros2Error> {
            let default = zenoh::Config::default().get_json(key).unwrap_or_default();
            let set = c.get_json(key).unwrap_or_default();
            if set == default {
                return Ok(None);
            }
            let v: serde_json::Value =
                serde_json::from_str(&set).map_err(|e| Ros2Error::Config(format!("zenoh configuration {key}: {e}")))?;
            let mut found = Vec::new();
            endpoints_in(&v, &mut found);
            Ok(Some(found))
        };
        let (file_listen, file_connect) = (from_file(&c, "listen/endpoints")?, from_file(&c, "connect/endpoints")?);
        let choose = |ours: &[String], file: &Option<Vec<String>>, fallback: &[String]| match (ours.is_empty(), file) {
            (false, _) => (Some(ours.to_vec()), ours.to_vec()),
            (true, Some(f)) => (None, f.clone()),
            (true, None) => (Some(fallback.to_vec()), fallback.to_vec()),
        };
        let (set_connect, connect) = choose(&self.connect, &file_connect, &self.fallback_connect);
        // Zenoh's own defaults listen on every interface (a router on 7447, a peer on a
        // random port): with nothing given we listen on loopback only (a peer, for peers on
        // this machine) or not at all.
        let loopback = if self.mode == Mode::Peer { vec!["tcp/127.0.0.1:0".to_string()] } else { vec![] };
        let fallback_listen = if self.fallback_listen.is_empty() { loopback } else { self.fallback_listen.clone() };
        let (set_listen, listen) = choose(&self.listen, &file_listen, &fallback_listen);
        if let Some(l) = set_connect.filter(|l| !l.is_empty()) {
            c.insert_json5("connect/endpoints", &list(&l)).map_err(bad)?;
        }
        if let Some(l) = set_listen {
            c.insert_json5("listen/endpoints", &list(&l)).map_err(bad)?;
        }
        if !self.insecure {
            // A user (to connect with) or a dictionary of users (to accept).
            let set = |key: &str| c.get_json(key).is_ok_and(|v| !v.is_empty() && v != "null");
            let has_user = set("transport/auth/usrpwd/user") || set("transport/auth/usrpwd/dictionary_file");
            for e in connect.iter().chain(&listen) {
                if on_loopback(e) {
                    continue;
                }
                if !e.starts_with("tls/") {
                    return Err(Ros2Error::Config(format!(
                        "{e} is off this machine and not TLS: use tls/HOST:PORT with certificates and a user \
                         and password in --zenoh-config (see docs/ros2.md), or --zenoh-insecure on a network you trust"
                    )));
                }
                if !has_user {
                    return Err(Ros2Error::Config(format!(
                        "{e} is off this machine with no user and password: set transport/auth/usrpwd in \
                         --zenoh-config (see docs/ros2.md), or --zenoh-insecure on a network you trust"
                    )));
                }
            }
        }
        Ok(c)
    }

    /// Opens the session.
    pub fn open(&self) -> Result<zenoh::Session, Ros2Error> {
        let c = self.config()?;
        zenoh::open(c).wait().map_err(zenoh_err("opening the session"))
    }
}

/// Entity numbers within a process, as rmw_zenoh counts them per context.
static NEXT_ENTITY: AtomicU64 = AtomicU64::new(0);

/// A ROS 2 node on a Zenoh session.
pub struct Node {
    session: zenoh::Session,
    keys: KeyStyle,
    name: NodeName,
    _token: Option<LivelinessToken>,
}

impl Node {
    /// Declares node `name` in `namespace` (canonical, `/` or `/r0`).
    pub fn new(session: zenoh::Session, keys: KeyStyle, namespace: &str, name: &str) -> Result<Self, Ros2Error> {
        let domain = match keys {
            KeyStyle::Rmw { domain } => domain,
            KeyStyle::Bridge => 0,
        };
        let name = NodeName {
            domain,
            zid: session.zid().to_string(),
            id: NEXT_ENTITY.fetch_add(1, Ordering::Relaxed),
            namespace: namespace.to_string(),
            name: name.to_string(),
        };
        let token = if keys.is_rmw() {
            Some(session.liveliness().declare_token(name.token()).wait().map_err(zenoh_err("declaring the node"))?)
        } else {
            None
        };
        Ok(Self { session, keys, name, _token: token })
    }

    /// The session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The key layout.
    pub fn keys(&self) -> KeyStyle {
        self.keys
    }

    /// A publisher of `M` on `topic` (fully qualified). `urgent` ones (halts) are express and
    /// block rather than drop under congestion.
    pub fn publisher<M: RosMessage>(&self, topic: &str, qos: Qos, urgent: bool) -> Result<RosPublisher<M>, Ros2Error> {
        let key = self.keys.topic::<M>(topic);
        let (congestion, priority) = if urgent {
            (CongestionControl::Block, Priority::InteractiveHigh)
        } else {
            (CongestionControl::Drop, Priority::Data)
        };
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .priority(priority)
            .express(urgent)
            .wait()
            .map_err(zenoh_err(format!("declaring a publisher on {key}")))?;
        let id = NEXT_ENTITY.fetch_add(1, Ordering::Relaxed);
        let token = self.entity_token::<M>(Entity::Publisher, id, topic, qos)?;
        let gid = gid(&self.name.zid, id);
        Ok(RosPublisher { publisher, key, seq: 0, gid, rmw: self.keys.is_rmw(), _token: token, _m: PhantomData })
    }

    /// Calls `on_sample` for every sample on `key` (a key expression), on Zenoh's threads: keep
    /// the subscriber while subscribed.
    pub fn subscribe(
        &self,
        key: String,
        on_sample: impl Fn(zenoh::sample::Sample) + Send + Sync + 'static,
    ) -> Result<zenoh::pubsub::Subscriber<()>, Ros2Error> {
        let what = format!("subscribing to {key}");
        self.session.declare_subscriber(key).callback(on_sample).wait().map_err(zenoh_err(what))
    }

    /// The liveliness token of a subscriber of `M` on `topic` (`None` with bridge keys): keep
    /// it while subscribed, so that `ros2 topic info` counts us.
    pub fn subscriber_token<M: RosMessage>(&self, topic: &str, qos: Qos) -> Result<Option<LivelinessToken>, Ros2Error> {
        let id = NEXT_ENTITY.fetch_add(1, Ordering::Relaxed);
        self.entity_token::<M>(Entity::Subscriber, id, topic, qos)
    }

    fn entity_token<M: RosMessage>(
        &self,
        entity: Entity,
        id: u64,
        topic: &str,
        qos: Qos,
    ) -> Result<Option<LivelinessToken>, Ros2Error> {
        if !self.keys.is_rmw() {
            return Ok(None);
        }
        let key = self.name.entity_token::<M>(entity, id, topic, qos);
        let token = self.session.liveliness().declare_token(key.clone()).wait();
        token.map(Some).map_err(zenoh_err(format!("declaring {key}")))
    }
}

/// A publisher's global id: any 16 bytes that stay the same for it (rmw_zenoh hashes its
/// token; receivers only compare them).
fn gid(zid: &str, entity: u64) -> [u8; 16] {
    let mut out = [0u8; 16];
    for (half, salt) in out.chunks_mut(8).zip([0x5a5a_u64, 0xa5a5]) {
        let mut h = DefaultHasher::new();
        (zid, entity, salt).hash(&mut h);
        half.copy_from_slice(&h.finish().to_le_bytes());
    }
    out
}

/// Publishes `M` on one topic.
pub struct RosPublisher<M> {
    publisher: Publisher<'static>,
    key: String,
    seq: i64,
    gid: [u8; 16],
    rmw: bool,
    _token: Option<LivelinessToken>,
    _m: PhantomData<M>,
}

impl<M: RosMessage> RosPublisher<M> {
    /// Publishes one message; returns its sequence number (0 with bridge keys, which carry
    /// none).
    pub fn put(&mut self, m: &M) -> Result<i64, Ros2Error> {
        let payload = encode(m);
        let put = self.publisher.put(payload);
        let put = if self.rmw {
            self.seq += 1;
            let now_ns = facepilot_protocol::now_us() as i64 * 1000;
            put.attachment(attachment(self.seq, now_ns, &self.gid))
        } else {
            put
        };
        put.wait().map_err(zenoh_err(format!("publishing on {}", self.key)))?;
        Ok(if self.rmw { self.seq } else { 0 })
    }

    /// Its global id (in every sample's attachment).
    pub fn gid(&self) -> [u8; 16] {
        self.gid
    }

    /// Its key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether anyone subscribes to it now.
    pub fn matched(&self) -> bool {
        self.publisher.matching_status().wait().is_ok_and(|m| m.matching())
    }

    /// Waits up to `timeout` for a subscriber; whether one came.
    pub fn wait_matched(&self, timeout: std::time::Duration) -> bool {
        let until = std::time::Instant::now() + timeout;
        while !self.matched() {
            if std::time::Instant::now() >= until {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        true
    }
}
