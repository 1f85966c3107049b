//! The UDP side of a robot's port: one socket, peers by source address, each message a
//! datagram (or fragments of one, reassembled), replies fragmented to fit.
//!
//! A source address is spoofed as easily as written, so nothing but a short `error` goes to an
//! address before its `hello` is welcomed, and only welcomed addresses are remembered (up to
//! `max_udp_peers`, each forgotten after `idle_timeout` of silence). An address whose `hello`
//! fails the token is ignored for a while that doubles with each failure.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::net::UdpSocket;
use tokio::sync::{mpsc, watch};

use super::{CommandWorker, Peer, Shared, handle, stopped, submit_command};
use crate::error::error_message;
use crate::fragment::{Fragmenter, Reassembler};
use crate::frame::{MAX_DATAGRAM, parse_datagram};
use crate::message::Message;

/// The first wait after a failed token; it doubles with each failure, up to [`MAX_BAN`].
const FIRST_BAN: Duration = Duration::from_secs(1);
/// The longest wait.
const MAX_BAN: Duration = Duration::from_secs(60);
/// Addresses whose failures are remembered, at most.
const MAX_BANNED: usize = 4096;

/// A welcomed UDP peer, by source address.
struct UdpPeer {
    peer: Peer,
    fragmenter: Fragmenter,
    last_seen: Instant,
    worker: CommandWorker,
}

/// Failed tokens from one IP address.
struct Failures {
    count: u32,
    until: Instant,
}

pub(super) async fn udp_loop(shared: Arc<Shared>, robot: usize, socket: UdpSocket, mut stop: watch::Receiver<bool>) {
    let mut peers: HashMap<SocketAddr, UdpPeer> = HashMap::new();
    let mut banned: HashMap<IpAddr, Failures> = HashMap::new();
    let mut reassembler = Reassembler::new(Duration::from_secs(1));
    let mut buf = vec![0u8; 64 * 1024];
    // Command replies from every peer's worker, with the address they go to.
    let (acks_tx, mut acks) = mpsc::unbounded_channel::<(SocketAddr, Message)>();
    let mut tick = tokio::time::interval(shared.config.state_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let idle = shared.config.idle_timeout;
    loop {
        tokio::select! {
            _ = stopped(&mut stop) => break,
            _ = tick.tick() => {
                // Forget silent peers; push state to subscribers.
                let now = Instant::now();
                peers.retain(|_, p| {
                    let keep = now.duration_since(p.last_seen) < idle;
                    if !keep && let Some(name) = &p.peer.client {
                        shared.release_name(robot, name);
                    }
                    keep
                });
                banned.retain(|_, f| f.until > now || now.duration_since(f.until) < MAX_BAN);
                let state = shared.state(robot);
                for (addr, p) in peers.iter_mut().filter(|(_, p)| p.peer.subscribed) {
                    for d in p.fragmenter.datagrams(&Message::State(state.clone())) {
                        let _ = socket.send_to(&d, *addr).await;
                    }
                }
            }
            Some((to, ack)) = acks.recv() => {
                if let Some(p) = peers.get_mut(&to) {
                    for d in p.fragmenter.datagrams(&ack) {
                        let _ = socket.send_to(&d, to).await;
                    }
                }
            }
            r = socket.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                let now = Instant::now();
                if banned.get(&from.ip()).is_some_and(|f| f.until > now) {
                    continue; // a failed token, recently: not a word
                }
                let msg = match parse_datagram(&buf[..n]) {
                    // Fragments only come from a welcomed peer (a hello fits one datagram).
                    Ok(Message::Fragment(f)) if peers.contains_key(&from) => match reassembler.push(from, f, now) {
                        Ok(Some(m)) => Ok(m),
                        Ok(None) => continue,
                        Err(e) => Err(e),
                    },
                    other => other,
                };
                let replies = if let Some(entry) = peers.get_mut(&from) {
                    entry.last_seen = now;
                    match msg {
                        Ok(Message::Command(c)) => submit_command(&shared, &entry.peer, &entry.worker, c).into_iter().collect(),
                        Ok(m) => {
                            let h = handle(&shared, &mut entry.peer, m);
                            entry.fragmenter.compress = entry.peer.compress;
                            if h.unauthorized {
                                ban(&mut banned, from.ip(), now);
                            }
                            if h.close
                                && let Some(p) = peers.remove(&from)
                                && let Some(name) = &p.peer.client
                            {
                                shared.release_name(robot, name);
                            }
                            h.replies
                        }
                        Err(e) => vec![e.to_message()],
                    }
                } else {
                    // A stranger: a hello, or a short error.
                    match msg {
                        Ok(Message::Hello(h)) => {
                            if peers.len() >= shared.config.max_udp_peers {
                                vec![error_message("too_many_peers", "this robot has all the UDP peers it can take", None)]
                            } else {
                                let mut peer = Peer::new(robot, true);
                                let out = handle(&shared, &mut peer, Message::Hello(h));
                                if out.unauthorized {
                                    ban(&mut banned, from.ip(), now);
                                }
                                if peer.client.is_some() {
                                    let mut fragmenter = Fragmenter::default();
                                    fragmenter.compress = peer.compress;
                                    let worker = CommandWorker::start(Arc::clone(&shared), robot, from, acks_tx.clone());
                                    peers.insert(from, UdpPeer { peer, fragmenter, last_seen: now, worker });
                                }
                                out.replies
                            }
                        }
                        Ok(m) => {
                            let seq = if let Message::Command(c) = &m { Some(c.seq) } else { None };
                            vec![error_message("no_hello", format!("send hello before `{}`", m.kind()), seq)]
                        }
                        Err(e) => vec![e.to_message()],
                    }
                };
                // A stranger's replies are single short datagrams; a peer's may be fragmented.
                let mut single = Fragmenter::default();
                let fragmenter = peers.get_mut(&from).map_or(&mut single, |p| &mut p.fragmenter);
                for r in replies {
                    for d in fragmenter.datagrams(&r) {
                        debug_assert!(d.len() <= MAX_DATAGRAM);
                        let _ = socket.send_to(&d, from).await;
                    }
                }
            }
        }
    }
    for p in peers.values() {
        if let Some(name) = &p.peer.client {
            shared.release_name(robot, name);
        }
    }
}

/// Counts a failed token from `ip`: it is ignored for twice as long as last time.
fn ban(banned: &mut HashMap<IpAddr, Failures>, ip: IpAddr, now: Instant) {
    if banned.len() >= MAX_BANNED && !banned.contains_key(&ip) {
        // Full: drop the entry whose ban ends first.
        if let Some(first) = banned.iter().min_by_key(|(_, f)| f.until).map(|(k, _)| *k) {
            banned.remove(&first);
        }
    }
    let f = banned.entry(ip).or_insert(Failures { count: 0, until: now });
    f.count = f.count.saturating_add(1);
    let wait = FIRST_BAN.saturating_mul(2u32.saturating_pow(f.count.saturating_sub(1).min(16))).min(MAX_BAN);
    f.until = now + wait;
}
