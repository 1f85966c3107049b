//! The TCP side of a robot's port: the accept loop (a connection cap, back-off on accept
//! errors) and one task per connection (newline frames in, replies, acks and state out).

use std::sync::Arc;
use std::time::Duration;

use bytes::BytesMut;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, mpsc, watch};
use tokio::task::JoinHandle;

use super::{CommandWorker, Peer, Shared, handle, stopped};
use crate::error::error_message;
use crate::frame::{Frame, encode_line, next_frame};
use crate::message::Message;

pub(super) async fn accept_loop(
    shared: Arc<Shared>,
    robot: usize,
    listener: TcpListener,
    mut stop: watch::Receiver<bool>,
) {
    let permits = Arc::new(Semaphore::new(shared.config.max_connections));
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
        let Ok(permit) = Arc::clone(&permits).try_acquire_owned() else {
            let msg = error_message("too_many_connections", "connection limit reached; try later", None);
            let _ = stream.write_all(&encode_line(&msg)).await;
            continue;
        };
        let s = Arc::clone(&shared);
        let stop_conn = stop.clone();
        conns.retain(|h: &JoinHandle<()>| !h.is_finished());
        conns.push(tokio::spawn(async move {
            if let Err(e) = tcp_connection(s, robot, stream, stop_conn).await {
                tracing::debug!("connection from {peer}: {e}");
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
    mut stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let (mut rd, mut wr) = stream.into_split();
    let mut buf = BytesMut::with_capacity(4096);
    let mut peer = Peer { robot, client: None, subscribed: false, compress: false };
    let (acks_tx, mut acks) = mpsc::unbounded_channel();
    let worker = CommandWorker::start(Arc::clone(&shared), robot, (), acks_tx);
    let mut tick = tokio::time::interval(shared.config.state_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = stopped(&mut stop) => return Ok(()),
            _ = tick.tick(), if peer.subscribed => {
                let state = shared.states.borrow().get(robot).cloned().unwrap_or_default();
                wr.write_all(&encode_line(&Message::State(state))).await?;
            }
            Some(((), ack)) = acks.recv() => wr.write_all(&encode_line(&ack)).await?,
            n = rd.read_buf(&mut buf) => {
                if n? == 0 {
                    return Ok(()); // peer closed; a truncated last line is simply dropped
                }
                let mut out = Vec::new();
                let mut close = false;
                while let Some(frame) = next_frame(&mut buf) {
                    match frame {
                        Frame::Message(Message::Command(c)) => worker.submit(peer.client.clone(), c),
                        Frame::Message(m) => {
                            let (replies, c) = handle(&shared, &mut peer, m);
                            out.extend(replies.iter().flat_map(encode_line));
                            if c {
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
