//! The TCP side of a robot's port: the accept loop (a connection cap, per robot and per
//! address; back-off on accept errors) and one task per connection (newline frames in;
//! replies, acks and state out; closed when it says no `hello` in time or goes silent).

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use bytes::BytesMut;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, mpsc, watch};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::{CommandWorker, Peer, Shared, handle, stopped, submit_command};
use crate::error::error_message;
use crate::frame::{Frame, encode_line, next_frame};
use crate::message::Message;

/// Open connections by peer address.
type PerAddress = Arc<Mutex<HashMap<IpAddr, usize>>>;

pub(super) async fn accept_loop(
    shared: Arc<Shared>,
    robot: usize,
    listener: TcpListener,
    mut stop: watch::Receiver<bool>,
) {
    let permits = Arc::new(Semaphore::new(shared.config.max_connections));
    let per_address: PerAddress = Arc::default();
    let mut conns = Vec::new();
    let mut backoff = Duration::from_millis(10);
    loop {
        let accepted = tokio::select! {
            _ = stopped(&mut stop) => break,
            a = listener.accept() => a,
        };
        let (mut stream, peer) = match accepted {
            Ok(a) => {
                backoff = Duration::from_millis(10);
                a
            }
            Err(e) => {
                // Out of descriptors and the like: wait and retry rather than spin or die.
                tracing::warn!("accept on robot {robot}: {e}; retrying in {backoff:?}");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(1));
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let refuse = |why: &str| encode_line(&error_message("too_many_connections", why, None));
        let Ok(permit) = Arc::clone(&permits).try_acquire_owned() else {
            let _ = stream.write_all(&refuse("connection limit reached; try later")).await;
            continue;
        };
        let ip = peer.ip();
        let room = {
            let mut open = per_address.lock().unwrap_or_else(|e| e.into_inner());
            let n = open.entry(ip).or_default();
            let room = *n < shared.config.max_connections_per_address;
            *n += usize::from(room);
            room
        };
        if !room {
            let why =
                format!("{ip} has {} connections to this robot already", shared.config.max_connections_per_address);
            let _ = stream.write_all(&refuse(&why)).await;
            continue;
        }
        let s = Arc::clone(&shared);
        let stop_conn = stop.clone();
        let open = Arc::clone(&per_address);
        conns.retain(|h: &JoinHandle<()>| !h.is_finished());
        conns.push(tokio::spawn(async move {
            if let Err(e) = tcp_connection(s, robot, stream, stop_conn).await {
                tracing::debug!("connection from {peer}: {e}");
            }
            let mut open = open.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(n) = open.get_mut(&ip) {
                *n -= 1;
                if *n == 0 {
                    open.remove(&ip);
                }
            }
            drop(permit);
        }));
    }
    for c in conns {
        let _ = c.await;
    }
}

async fn tcp_connection(
    shared: Arc<Shared>,
    robot: usize,
    stream: TcpStream,
    stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let mut peer = Peer::new(robot, false);
    let result = serve_connection(&shared, &mut peer, stream, stop).await;
    if let Some(name) = &peer.client {
        shared.release_name(robot, name);
    }
    result
}

async fn serve_connection(
    shared: &Arc<Shared>,
    peer: &mut Peer,
    stream: TcpStream,
    mut stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let robot = peer.robot;
    let (mut rd, mut wr) = stream.into_split();
    let mut buf = BytesMut::with_capacity(4096);
    let (acks_tx, mut acks) = mpsc::unbounded_channel();
    let worker = CommandWorker::start(Arc::clone(shared), robot, (), acks_tx);
    let mut tick = tokio::time::interval(shared.config.state_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let connected = Instant::now();
    let mut last_heard = connected;
    loop {
        // Without a hello in time, or silent too long (a subscriber's heartbeats count), it goes.
        let (deadline, why) = match peer.client {
            None => (connected + shared.config.hello_timeout, ("hello_timeout", "no hello in time")),
            Some(_) => (last_heard + shared.config.idle_timeout, ("idle", "nothing received for too long")),
        };
        tokio::select! {
            _ = stopped(&mut stop) => return Ok(()),
            _ = tokio::time::sleep_until(deadline) => {
                let _ = wr.write_all(&encode_line(&error_message(why.0, why.1, None))).await;
                let _ = wr.shutdown().await;
                return Ok(());
            }
            _ = tick.tick(), if peer.subscribed => {
                wr.write_all(&encode_line(&Message::State(shared.state(robot)))).await?;
            }
            Some(((), ack)) = acks.recv() => wr.write_all(&encode_line(&ack)).await?,
            n = rd.read_buf(&mut buf) => {
                if n? == 0 {
                    return Ok(()); // peer closed; a truncated last line is simply dropped
                }
                last_heard = Instant::now();
                let mut out = Vec::new();
                let mut close = false;
                while let Some(frame) = next_frame(&mut buf) {
                    match frame {
                        Frame::Message(Message::Command(c)) => {
                            if let Some(reply) = submit_command(shared, peer, &worker, c) {
                                out.extend(encode_line(&reply));
                            }
                        }
                        Frame::Message(m) => {
                            let h = handle(shared, peer, m);
                            out.extend(h.replies.iter().flat_map(encode_line));
                            if h.close {
                                close = true;
                                break;
                            }
                        }
                        Frame::Bad(e) => out.extend(encode_line(&e.to_message())),
                        Frame::Oversize(e) => {
                            out.extend(encode_line(&e.to_message()));
                            close = true;
                            break;
                        }
                    }
                }
                if !out.is_empty() {
                    wr.write_all(&out).await?;
                }
                if close {
                    let _ = wr.shutdown().await;
                    return Ok(());
                }
            }
        }
    }
}
