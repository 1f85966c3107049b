//! The simulator behind real sockets on loopback: foreign clients, bad input, exactly-once,
//! reconnection, the watchdog over the network, latched DIS, tokens, UDP.

use std::time::Duration;

use facepilot_protocol::message::{Message, Robots};
use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{AckStatus, Client, ClientConfig, ClientEvent, Command};
use facepilot_sim::server::{SimServer, start};
use facepilot_sim::{Arena, World};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

async fn sim(robots: usize, config: impl FnOnce(&mut ServerConfig)) -> SimServer {
    let names: Vec<String> = (0..robots).map(|i| format!("r{i}")).collect();
    let mut arena = Arena::standard();
    arena.objects.clear();
    let mut c = ServerConfig::new(names.clone());
    config(&mut c);
    start(World::new(arena, &names), c).await.expect("server starts")
}

fn addr(s: &SimServer, robot: usize) -> String {
    format!("127.0.0.1:{}", s.server.ports[robot].tcp)
}

/// A raw line-oriented connection, for speaking bytes to the server.
struct Raw {
    rd: BufReader<tokio::net::tcp::OwnedReadHalf>,
    wr: tokio::net::tcp::OwnedWriteHalf,
}

impl Raw {
    async fn connect(addr: &str) -> Self {
        let (rd, wr) = TcpStream::connect(addr).await.unwrap().into_split();
        Self { rd: BufReader::new(rd), wr }
    }
    async fn send(&mut self, bytes: &[u8]) {
        self.wr.write_all(bytes).await.unwrap();
    }
    async fn line(&mut self) -> Option<serde_json::Value> {
        let mut s = String::new();
        match tokio::time::timeout(Duration::from_secs(5), self.rd.read_line(&mut s)).await {
            Ok(Ok(0)) | Ok(Err(_)) => None,
            Ok(Ok(_)) => Some(serde_json::from_str(&s).unwrap_or_else(|e| panic!("server sent non-JSON {s:?}: {e}"))),
            Err(_) => panic!("no reply within 5 s"),
        }
    }
    async fn hello(&mut self, client: &str, robot: &str) {
        self.send(
            format!("{{\"type\":\"hello\",\"client\":\"{client}\",\"robot\":\"{robot}\",\"protocol\":1}}\n").as_bytes(),
        )
        .await;
        let w = self.line().await.unwrap();
        assert_eq!(w["type"], "welcome", "{w}");
    }
    async fn command(&mut self, client: &str, seq: u64, cmd: &str) {
        let line = format!(
            "{{\"type\":\"command\",\"client\":\"{client}\",\"robot\":\"r0\",\"seq\":{seq},\"command\":\"{cmd}\",\"sent_at_us\":{}}}\n",
            facepilot_protocol::now_us()
        );
        self.send(line.as_bytes()).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_python_client_drives_a_robot_and_the_ack_times_are_ordered() {
    let s = sim(1, |_| {}).await;
    let port = s.server.ports[0].tcp;
    let script = r#"
import json, socket, sys, time
s = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
f = s.makefile("rw")
def send(m):
    f.write(json.dumps(m) + "\n"); f.flush()
def recv():
    return json.loads(f.readline())
send({"type": "hello", "client": "py", "robot": "r0", "protocol": 1})
print(json.dumps(recv()))
for seq, cmd in [(1, "ARM"), (2, "FWD")]:
    send({"type": "command", "client": "py", "robot": "r0", "seq": seq, "command": cmd,
          "sent_at_us": int(time.time() * 1e6)})
    print(json.dumps(recv()))
for i in range(8):  # heartbeats keep the watchdog fed while it drives
    send({"type": "heartbeat", "client": "py", "seq": i, "sent_at_us": int(time.time() * 1e6)})
    print(json.dumps(recv()))
    time.sleep(0.1)
"#;
    let out =
        tokio::process::Command::new("python3").arg("-c").arg(script).arg(port.to_string()).output().await.unwrap();
    assert!(out.status.success(), "python: {}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<serde_json::Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines[0]["type"], "welcome");
    for ack in &lines[1..3] {
        assert_eq!(ack["type"], "ack");
        assert_eq!(ack["status"], "executed", "{ack}");
        let (rx, ex) = (ack["received_at_us"].as_u64().unwrap(), ack["executed_at_us"].as_u64().unwrap());
        assert!(rx <= ex, "received {rx} after executed {ex}");
    }
    assert!(lines[3..].iter().all(|l| l["type"] == "heartbeat_ack"));
    let x = s.snapshots.borrow().robots[0].pose.x;
    assert!(x > -3.5 + 0.1, "the robot did not move forward: x = {x}");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_gets_its_error_and_others_keep_being_served() {
    let s = sim(1, |_| {}).await;
    // A well-behaved client, acked throughout.
    let mut good = Client::start(ClientConfig::new(addr(&s, 0), "good", "r0"));
    assert!(matches!(good.next_event().await, Some(ClientEvent::Connected(_))));

    let mut raw = Raw::connect(&addr(&s, 0)).await;
    let cases: [(&[u8], &str); 8] = [
        (b"this is not json\n", "not_json"),
        (b"[1,2,3]\n", "bad_message"),
        (b"{\"type\":\"teleport\"}\n", "unknown_type"),
        (b"{\"type\":\"command\",\"client\":\"x\",\"robot\":\"r0\",\"seq\":1,\"command\":\"JUMP\",\"sent_at_us\":0}\n", "unknown_command"),
        (b"{\"type\":\"command\",\"client\":\"x\",\"robot\":\"r0\",\"seq\":\"one\",\"command\":\"FWD\",\"sent_at_us\":0}\n", "bad_message"),
        (b"{\"type\":\"command\",\"client\":\"x\",\"robot\":\"r0\",\"seq\":1,\"command\":\"FWD\",\"sent_at_us\":0}\n", "no_hello"),
        (b"{\"type\":\"hello\",\"client\":\"x\",\"robot\":\"nope\",\"protocol\":1}\n", "wrong_robot"),
        (b"\xff\xfe\xfd\n", "not_json"),
    ];
    for (bytes, code) in cases {
        raw.send(bytes).await;
        let e = raw.line().await.expect("an error reply");
        assert_eq!(e["type"], "error", "{e}");
        assert_eq!(e["code"], code, "for {:?}: {e}", String::from_utf8_lossy(bytes));
        assert!(!e["message"].as_str().unwrap().is_empty());
    }
    // A flood of garbage: one error per line, and the good client is still acked.
    let flood: Vec<u8> = (0..2000).flat_map(|i| format!("garbage {i} {{\n").into_bytes()).collect();
    raw.send(&flood).await;
    let (ack, _) = good.send_and_wait(Command::RotateCamera, Duration::from_secs(2)).await.unwrap();
    assert_eq!(ack.status, AckStatus::Executed);
    for _ in 0..2000 {
        assert_eq!(raw.line().await.unwrap()["code"], "not_json");
    }
    // A 1 MB line: an oversize error, then the server closes that connection.
    // (The server may close while the megabyte is still going out: a broken pipe is fine.)
    let _ = raw.wr.write_all(&vec![b'x'; 1 << 20]).await;
    let e = raw.line().await.unwrap();
    assert_eq!(e["code"], "oversize", "{e}");
    assert!(raw.line().await.is_none(), "connection should be closed after an oversize frame");
    // A truncated line, then a close.
    let mut t = Raw::connect(&addr(&s, 0)).await;
    t.send(b"{\"type\":\"hello\",\"cli").await;
    drop(t);
    let (ack, _) = good.send_and_wait(Command::RotateCamera, Duration::from_secs(2)).await.unwrap();
    assert_eq!(ack.status, AckStatus::Executed);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replays_and_reordering_apply_each_command_once() {
    let s = sim(1, |_| {}).await;
    let mut raw = Raw::connect(&addr(&s, 0)).await;
    raw.hello("replayer", "r0").await;
    raw.command("replayer", 1, "ARM").await;
    assert_eq!(raw.line().await.unwrap()["status"], "executed");
    // The same (client, seq) 10,000 times: applied once; every copy answered, as a duplicate
    // or, past the connection's bounded queue, as overloaded.
    let line = format!(
        "{{\"type\":\"command\",\"client\":\"replayer\",\"robot\":\"r0\",\"seq\":2,\"command\":\"RC\",\"sent_at_us\":{}}}\n",
        facepilot_protocol::now_us()
    );
    let burst: Vec<u8> = line.repeat(10_000).into_bytes();
    raw.send(&burst).await;
    let (mut executed, mut duplicate, mut overloaded) = (0, 0, 0);
    for _ in 0..10_000 {
        let m = raw.line().await.unwrap();
        match (m["status"].as_str(), m["code"].as_str()) {
            (Some("executed"), _) => executed += 1,
            (Some("duplicate"), _) => duplicate += 1,
            (None, Some("overloaded")) => overloaded += 1,
            _ => panic!("unexpected {m}"),
        }
    }
    assert_eq!(executed, 1, "{duplicate} duplicates, {overloaded} overloaded");
    assert!(duplicate >= 64, "{duplicate} duplicates, {overloaded} overloaded");
    // Out of order: 5, 3, 4, then 3 and 5 again: three camera steps in all.
    let mut last = serde_json::Value::Null;
    for seq in [5, 3, 4, 3, 5] {
        raw.command("replayer", seq, "RC").await;
        last = raw.line().await.unwrap();
    }
    let yaw = last["state"]["camera_yaw"].as_f64().unwrap() as f32;
    let want = facepilot_sim::robot::wrap(4.0 * facepilot_sim::robot::CAMERA_STEP_RAD);
    assert!(facepilot_sim::robot::wrap(yaw - want).abs() < 1e-4, "camera yaw {yaw}, want {want} (4 steps)");
    // A motion set-point older than the newest command is stale, not applied.
    raw.command("replayer", 4, "FWD").await;
    let ack = raw.line().await.unwrap();
    assert_eq!(ack["status"], "duplicate", "{ack}");
    raw.command("replayer", 4_000_000, "STOP").await;
    raw.line().await.unwrap();
    raw.command("replayer", 3_999_999, "FWD").await;
    let ack = raw.line().await.unwrap();
    assert_eq!(ack["status"], "rejected");
    assert!(ack["reason"].as_str().unwrap().contains("stale"), "{ack}");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_client_reconnects_after_the_server_restarts() {
    let s = sim(1, |_| {}).await;
    let port = s.server.ports[0].tcp;
    let mut c = Client::start(ClientConfig::new(addr(&s, 0), "rc", "r0"));
    assert!(matches!(c.next_event().await, Some(ClientEvent::Connected(_))));
    tokio::time::timeout(Duration::from_secs(10), s.shutdown()).await.expect("the server shuts down");
    let mut lost = false;
    while let Some(ev) =
        tokio::time::timeout(Duration::from_secs(3), c.next_event()).await.expect("events after shutdown")
    {
        eprintln!("event: {ev:?}");
        if let ClientEvent::LinkLost(_) = ev {
            lost = true;
        }
        if lost && matches!(ev, ClientEvent::Reconnecting { .. }) {
            break;
        }
    }
    // A discrete command queued while down goes through after the reconnect.
    let seq = c.send(Command::RotateCamera, None, None);
    let s2 = sim(1, |cfg| cfg.port = port).await;
    let mut connected = false;
    loop {
        match tokio::time::timeout(Duration::from_secs(5), c.next_event()).await.unwrap() {
            Some(ClientEvent::Connected(_)) => connected = true,
            Some(ClientEvent::Ack { ack, .. }) if ack.seq == seq => {
                assert!(connected);
                assert_eq!(ack.status, AckStatus::Executed);
                break;
            }
            Some(_) => {}
            None => panic!("client stopped"),
        }
    }
    s2.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silence_on_the_link_stops_the_robot_and_dis_stays_latched_across_reconnects() {
    let s = sim(1, |_| {}).await;
    {
        let mut c = Client::start(ClientConfig::new(addr(&s, 0), "w", "r0"));
        c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap();
        c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(400)).await;
        assert!(s.snapshots.borrow().robots[0].last_command == Some(Command::Forward));
    } // the client goes away: no more heartbeats
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let snap = s.snapshots.borrow().clone();
    assert_eq!(snap.robots[0].last_command, Some(Command::Stop), "the watchdog should have sent STOP");

    // DIS, disconnect, reconnect as someone else: still latched until ARM.
    {
        let mut c = Client::start(ClientConfig::new(addr(&s, 0), "a", "r0"));
        c.send_and_wait(Command::Disarm, Duration::from_secs(2)).await.unwrap();
    }
    let mut c = Client::start(ClientConfig::new(addr(&s, 0), "b", "r0"));
    let (ack, _) = c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
    assert_eq!(ack.status, AckStatus::Rejected);
    assert!(ack.reason.unwrap().contains("DIS latched"));
    assert!(ack.state.stopped);
    assert_eq!(c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap().0.status, AckStatus::Executed);
    assert_eq!(c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap().0.status, AckStatus::Executed);
    let world = s.shutdown().await;
    assert_eq!(world.watchdog_stops, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_is_required_when_set_and_for_any_non_loopback_bind() {
    let names = vec!["r0".to_string()];
    let mut cfg = ServerConfig::new(names.clone());
    cfg.bind = "0.0.0.0".parse().unwrap();
    let e = start(World::new(Arena::standard(), &names), cfg).await.err().expect("refused without a token");
    assert!(e.to_string().contains("needs a token"), "{e}");

    let s = sim(1, |c| c.token = Some("a-long-random-token".into())).await;
    let mut raw = Raw::connect(&addr(&s, 0)).await;
    raw.send(b"{\"type\":\"hello\",\"client\":\"x\",\"robot\":\"r0\",\"protocol\":1}\n").await;
    assert_eq!(raw.line().await.unwrap()["code"], "unauthorized");
    assert!(raw.line().await.is_none(), "closed after a missing token");
    let mut raw = Raw::connect(&addr(&s, 0)).await;
    raw.send(
        b"{\"type\":\"hello\",\"client\":\"x\",\"robot\":\"r0\",\"protocol\":1,\"token\":\"wrong-but-long-enough\"}\n",
    )
    .await;
    assert_eq!(raw.line().await.unwrap()["code"], "unauthorized");
    let mut cfg = ClientConfig::new(addr(&s, 0), "ok", "r0");
    cfg.token = Some("a-long-random-token".into());
    let mut c = Client::start(cfg);
    assert!(matches!(c.next_event().await, Some(ClientEvent::Connected(_))));
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_robots_over_udp_with_fragmented_replies() {
    let s = sim(3, |c| c.udp = true).await;
    assert!(s.server.ports.iter().all(|p| p.udp == Some(p.tcp)));
    let mut cfg = ClientConfig::new(format!("127.0.0.1:{}", s.server.ports[2].tcp), "u", "r2");
    cfg.udp = true;
    let mut c = Client::start(cfg);
    assert!(matches!(c.next_event().await, Some(ClientEvent::Connected(_))));
    let (ack, rtt) = c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap();
    assert_eq!(ack.status, AckStatus::Executed);
    assert_eq!(ack.state.robot, "r2");
    assert!(rtt > 0);
    // `robots` from a raw UDP socket, after its hello (before it, a stranger gets only a short
    // error): the map of three robots fits in one datagram.
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    sock.connect(("127.0.0.1", s.server.ports[0].tcp)).await.unwrap();
    let mut buf = vec![0u8; 2048];
    sock.send(Message::Robots(Robots::default()).to_json().as_bytes()).await.unwrap();
    let n = tokio::time::timeout(Duration::from_secs(2), sock.recv(&mut buf)).await.unwrap().unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).contains("no_hello"));
    sock.send(b"{\"type\":\"hello\",\"client\":\"raw\",\"robot\":\"r0\",\"protocol\":1}").await.unwrap();
    let n = tokio::time::timeout(Duration::from_secs(2), sock.recv(&mut buf)).await.unwrap().unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).contains("welcome"));
    sock.send(Message::Robots(Robots::default()).to_json().as_bytes()).await.unwrap();
    let n = tokio::time::timeout(Duration::from_secs(2), sock.recv(&mut buf)).await.unwrap().unwrap();
    match facepilot_protocol::frame::parse_datagram(&buf[..n]).unwrap() {
        Message::Robots(Robots { robots: Some(r) }) => assert_eq!(r.len(), 3),
        other => panic!("{other:?}"),
    }
    s.shutdown().await;
}
