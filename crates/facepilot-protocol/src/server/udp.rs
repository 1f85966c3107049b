//! The UDP side of a robot's port: one socket, peers by source address, each message a
//! datagram (or fragments of one, reassembled), replies fragmented to fit.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::net::UdpSocket;
use tokio::sync::{mpsc, watch};

use super::{CommandWorker, Peer, Shared, handle, stopped};
use crate::fragment::{Fragmenter, Reassembler};
use crate::frame::{MAX_DATAGRAM, parse_datagram};
use crate::message::Message;

/// A UDP peer, by source address.
struct UdpPeer {
    peer: Peer,
    fragmenter: Fragmenter,
    last_seen: Instant,
    worker: CommandWorker,
}

pub(super) async fn udp_loop(shared: Arc<Shared>, robot: usize, socket: UdpSocket, mut stop: watch::Receiver<bool>) {
    let mut peers: HashMap<SocketAddr, UdpPeer> = HashMap::new();
    let mut reassembler = Reassembler::new(Duration::from_secs(1));
    let mut buf = vec![0u8; 64 * 1024];
    // Command replies from every peer's worker, with the address they go to.
    let (acks_tx, mut acks) = mpsc::unbounded_channel::<(SocketAddr, Message)>();
    let mut tick = tokio::time::interval(shared.config.state_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = stopped(&mut stop) => return,
            _ = tick.tick() => {
                // Forget peers silent for a minute; push state to subscribers.
                peers.retain(|_, p| p.last_seen.elapsed() < Duration::from_secs(60));
                let state = shared.states.borrow().get(robot).cloned().unwrap_or_default();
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
                let entry = peers.entry(from).or_insert_with(|| UdpPeer {
                    peer: Peer { robot, client: None, subscribed: false, compress: false },
                    fragmenter: Fragmenter::default(),
                    last_seen: Instant::now(),
                    worker: CommandWorker::start(Arc::clone(&shared), robot, from, acks_tx.clone()),
                });
                entry.last_seen = Instant::now();
                let msg = match parse_datagram(&buf[..n]) {
                    Ok(Message::Fragment(f)) => match reassembler.push(from, f, Instant::now()) {
                        Ok(Some(m)) => Ok(m),
                        Ok(None) => continue,
                        Err(e) => Err(e),
                    },
                    other => other,
                };
                let replies = match msg {
                    Ok(Message::Command(c)) => {
                        entry.worker.submit(entry.peer.client.clone(), c);
                        vec![]
                    }
                    Ok(m) => {
                        let (replies, close) = handle(&shared, &mut entry.peer, m);
                        entry.fragmenter.compress = entry.peer.compress;
                        if close {
                            entry.peer.client = None;
                        }
                        replies
                    }
                    Err(e) => vec![e.to_message()],
                };
                for r in replies {
                    for d in entry.fragmenter.datagrams(&r) {
                        debug_assert!(d.len() <= MAX_DATAGRAM);
                        let _ = socket.send_to(&d, from).await;
                    }
                }
            }
        }
    }
}
