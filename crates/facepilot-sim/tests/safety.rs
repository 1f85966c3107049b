//! The link's safety rules against the real simulator on loopback: a `STOP` always gets
//! through, and a stalled control loop halts the robot whatever its socket does.

use std::time::{Duration, Instant};

use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{AckStatus, Client, ClientConfig, ClientEvent, Command};
use facepilot_sim::server::{SimServer, start};
use facepilot_sim::{Arena, World};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpListener;

async fn sim(port: u16) -> SimServer {
    let names = vec!["r0".to_string()];
    let mut arena = Arena::standard();
    arena.objects.clear();
    let mut c = ServerConfig::new(names.clone());
    c.port = port;
    start(World::new(arena, &names), c).await.expect("server starts")
}

/// Events until `f` says done, within `wait`.
async fn until(c: &mut Client, wait: Duration, mut f: impl FnMut(&ClientEvent) -> bool) {
    tokio::time::timeout(wait, async {
        while let Some(ev) = c.next_event().await {
            if f(&ev) {
                return;
            }
        }
        panic!("the client stopped");
    })
    .await
    .expect("in time");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_given_while_the_link_is_down_goes_first_on_reconnect() {
    let s = sim(0).await;
    let port = s.server.ports[0].tcp;
    let mut c = Client::start(ClientConfig::new(format!("127.0.0.1:{port}"), "stopper", "r0"));
    c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap();
    s.shutdown().await;
    until(&mut c, Duration::from_secs(3), |e| matches!(e, ClientEvent::Reconnecting { .. })).await;
    // While down: a turn, then a STOP. Neither is dropped; the STOP is applied first.
    let turn = c.send(Command::TurnLeft, None, None);
    let stop = c.send(Command::Stop, None, None);
    let s2 = sim(port).await;
    let mut log = s2.log.subscribe();
    let mut acked = Vec::new();
    until(&mut c, Duration::from_secs(6), |e| {
        match e {
            ClientEvent::Ack { ack, .. } => acked.push((ack.seq, ack.status)),
            ClientEvent::Dropped { seq, reason, .. } => panic!("seq {seq} dropped: {reason}"),
            _ => {}
        }
        acked.len() == 2
    })
    .await;
    assert!(acked.contains(&(stop, AckStatus::Executed)), "{acked:?}");
    assert!(acked.iter().any(|&(s, _)| s == turn), "{acked:?}");
    let first = log.recv().await.unwrap();
    assert_eq!(first.command, Command::Stop, "the STOP goes before the turn");
    s2.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_is_sent_again_until_it_is_acked_however_many_times_that_takes() {
    // A robot that loses the first five STOPs it is sent, then acks.
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let robot = tokio::spawn(async move {
        let (stream, _) = listener.accept().await.unwrap();
        let (rd, mut wr) = stream.into_split();
        let mut lines = BufReader::new(rd).lines();
        let mut stops = 0;
        while let Ok(Some(line)) = lines.next_line().await {
            let m: serde_json::Value = serde_json::from_str(&line).unwrap();
            let reply = match m["type"].as_str() {
                Some("hello") => format!(
                    "{{\"type\":\"welcome\",\"robot\":\"r0\",\"session\":1,\"server_time_us\":{}}}",
                    facepilot_protocol::now_us()
                ),
                Some("heartbeat") => {
                    format!("{{\"type\":\"heartbeat_ack\",\"seq\":{},\"server_time_us\":1}}", m["seq"])
                }
                Some("command") if m["command"] == "STOP" => {
                    stops += 1;
                    if stops <= 5 {
                        continue;
                    }
                    let state = "{\"robot\":\"r0\",\"pose\":{\"x\":0,\"y\":0,\"yaw\":0},\"speed_level\":1,\"armed\":true,\"stopped\":false,\"holding\":null,\"camera_yaw\":0,\"t_us\":1}";
                    format!(
                        "{{\"type\":\"ack\",\"client\":\"c\",\"seq\":{},\"status\":\"executed\",\"received_at_us\":1,\"executed_at_us\":1,\"state\":{state}}}",
                        m["seq"]
                    )
                }
                _ => continue,
            };
            if wr.write_all(format!("{reply}\n").as_bytes()).await.is_err() {
                break;
            }
        }
        stops
    });
    let mut c = Client::start(ClientConfig::new(format!("127.0.0.1:{port}"), "c", "r0"));
    until(&mut c, Duration::from_secs(3), |e| matches!(e, ClientEvent::Connected(_))).await;
    let seq = c.send(Command::Stop, None, None);
    let mut sends = 0;
    until(&mut c, Duration::from_secs(5), |e| match e {
        ClientEvent::Ack { ack, sends: n, .. } if ack.seq == seq => {
            sends = *n;
            true
        }
        ClientEvent::Dropped { seq: s, reason, .. } if *s == seq => panic!("the STOP was given up: {reason}"),
        _ => false,
    })
    .await;
    assert!(sends >= 6, "acked after {sends} sends");
    c.shutdown();
    drop(c);
    let stops = tokio::time::timeout(Duration::from_secs(3), robot).await.unwrap().unwrap();
    assert!(stops >= 6, "{stops}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_control_loop_halts_the_robot_though_its_heartbeats_go_on() {
    let s = sim(0).await;
    let mut cc = ClientConfig::new(format!("127.0.0.1:{}", s.server.ports[0].tcp), "looper", "r0");
    cc.loop_liveness = true;
    let c = Client::start(cc);
    let mut c = c;
    c.mark_alive();
    c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap();
    c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
    // The loop runs for a second (frames at 30 FPS), then stalls; the client's task and its
    // heartbeats live on.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(1) {
        c.mark_alive();
        tokio::time::sleep(Duration::from_millis(33)).await;
    }
    c.mark_alive();
    let stalled = Instant::now();
    assert_eq!(s.snapshots.borrow().robots[0].last_command, Some(Command::Forward), "driving while the loop runs");
    let mut snaps = s.snapshots.clone();
    let halted = tokio::time::timeout(Duration::from_secs(3), async {
        loop {
            snaps.changed().await.unwrap();
            if snaps.borrow().robots[0].last_command == Some(Command::Stop) {
                return stalled.elapsed();
            }
        }
    })
    .await
    .expect("the robot halts although heartbeats still arrive");
    // The rule: 500 ms from the loop's last frame, plus a step and the scheduler's slack.
    assert!(halted >= Duration::from_millis(400), "halted after {halted:?}: too early");
    // (Generous above: a loaded CI machine steps the world late; without liveness it never halts.)
    assert!(halted <= Duration::from_millis(1500), "halted after {halted:?}");
    // The socket was alive all along.
    let mut heartbeats = 0;
    while let Some(ev) = c.try_event() {
        heartbeats += usize::from(matches!(ev, ClientEvent::Heartbeat(_)));
    }
    assert!(heartbeats >= 10, "{heartbeats} heartbeats answered");
    let world = s.shutdown().await;
    assert_eq!(world.watchdog_stops, 1);
}
