//! The server's rules that no well-behaved backend or client shows: a backend too slow to
//! answer, a client that never says hello, goes silent, floods, or comes without the token;
//! spoken as raw bytes over loopback to the real server, with a backend of the test's own.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use facepilot_protocol::server::{BackendRequest, Execution, ServeError, ServerConfig, serve};
use facepilot_protocol::{Command, RobotState, now_us};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::{mpsc, watch};

const TOKEN: &str = "a-long-random-token";

/// A backend that waits `delay` before each request, honours the claim, and notes what ran.
fn backend(delay: Duration) -> (mpsc::Sender<BackendRequest>, Arc<Mutex<Vec<Command>>>) {
    let (tx, mut rx) = mpsc::channel::<BackendRequest>(64);
    let ran = Arc::new(Mutex::new(Vec::new()));
    let log = Arc::clone(&ran);
    tokio::spawn(async move {
        while let Some(req) = rx.recv().await {
            tokio::time::sleep(delay).await;
            if let BackendRequest::Execute { command, claim, reply, .. } = req {
                if !claim.take() {
                    continue;
                }
                log.lock().unwrap().push(command);
                let _ =
                    reply.send(Execution { result: Ok(()), executed_at_us: now_us(), state: RobotState::default() });
            }
        }
    });
    (tx, ran)
}

async fn server(
    delay: Duration,
    config: impl FnOnce(&mut ServerConfig),
) -> (facepilot_protocol::RunningServer, Arc<Mutex<Vec<Command>>>) {
    let mut c = ServerConfig::new(vec!["r0".into()]);
    c.udp = true;
    config(&mut c);
    let (tx, ran) = backend(delay);
    let (_states_tx, states) = watch::channel(vec![RobotState { robot: "r0".into(), ..Default::default() }]);
    // The state sender must outlive the server: leak it for the test's length.
    std::mem::forget(_states_tx);
    (serve(c, tx, states).await.expect("serves"), ran)
}

struct Raw {
    rd: BufReader<tokio::net::tcp::OwnedReadHalf>,
    wr: tokio::net::tcp::OwnedWriteHalf,
}

impl Raw {
    async fn connect(port: u16) -> Self {
        let (rd, wr) = TcpStream::connect(("127.0.0.1", port)).await.unwrap().into_split();
        Self { rd: BufReader::new(rd), wr }
    }
    async fn send(&mut self, line: &str) {
        self.wr.write_all(format!("{line}\n").as_bytes()).await.unwrap();
    }
    /// The next line as JSON, `None` once the server closed, panicking after `wait`.
    async fn line_within(&mut self, wait: Duration) -> Option<serde_json::Value> {
        let mut s = String::new();
        match tokio::time::timeout(wait, self.rd.read_line(&mut s)).await {
            Ok(Ok(0)) | Ok(Err(_)) => None,
            Ok(Ok(_)) => Some(serde_json::from_str(&s).unwrap()),
            Err(_) => panic!("nothing within {wait:?}"),
        }
    }
    async fn line(&mut self) -> Option<serde_json::Value> {
        self.line_within(Duration::from_secs(5)).await
    }
}

fn hello(client: &str, token: Option<&str>) -> String {
    let token = token.map(|t| format!(",\"token\":\"{t}\"")).unwrap_or_default();
    format!("{{\"type\":\"hello\",\"client\":\"{client}\",\"robot\":\"r0\",\"protocol\":1{token}}}")
}

fn command(client: &str, seq: u64, cmd: &str) -> String {
    format!(
        "{{\"type\":\"command\",\"client\":\"{client}\",\"robot\":\"r0\",\"seq\":{seq},\"command\":\"{cmd}\",\"sent_at_us\":{}}}",
        now_us()
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_acked_rejected_for_a_slow_backend_never_runs_later() {
    // The backend takes 2.6 s a request, past the server's 2 s deadline.
    let (s, ran) = server(Duration::from_millis(2600), |_| {}).await;
    let mut c = Raw::connect(s.ports[0].tcp).await;
    c.send(&hello("slow", None)).await;
    assert_eq!(c.line().await.unwrap()["type"], "welcome");
    c.send(&command("slow", 1, "ARM")).await;
    let ack = c.line().await.unwrap();
    assert_eq!((ack["type"].as_str(), ack["status"].as_str()), (Some("ack"), Some("rejected")), "{ack}");
    // Long after the backend got round to it, it has still not run.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert!(ran.lock().unwrap().is_empty(), "a rejected command ran: {:?}", ran.lock().unwrap());
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_a_stranger_gets_nothing_but_a_short_error() {
    let (s, ran) = server(Duration::ZERO, |c| c.token = Some(TOKEN.into())).await;
    let port = s.ports[0].tcp;
    for first in [
        "{\"type\":\"robots\"}".to_string(),
        "{\"type\":\"subscribe\"}".to_string(),
        "{\"type\":\"heartbeat\",\"client\":\"x\",\"seq\":1,\"sent_at_us\":1}".to_string(),
        command("x", 1, "FWD"),
    ] {
        let mut c = Raw::connect(port).await;
        c.send(&first).await;
        let e = c.line().await.unwrap();
        assert_eq!(e["type"], "error", "{first} → {e}");
        assert!(e.to_string().len() < 200, "a long answer to a stranger: {e}");
        // Subscribed to nothing: no state comes.
        let mut quiet = String::new();
        let more = tokio::time::timeout(Duration::from_millis(300), c.rd.read_line(&mut quiet)).await;
        assert!(more.is_err(), "{first} was followed by {quiet}");
    }
    for bad in [None, Some("wrong-token-of-length")] {
        let mut c = Raw::connect(port).await;
        c.send(&hello("x", bad)).await;
        assert_eq!(c.line().await.unwrap()["code"], "unauthorized");
        assert!(c.line().await.is_none(), "the connection closes after a failed token");
    }
    let mut ok = Raw::connect(port).await;
    ok.send(&hello("me", Some(TOKEN))).await;
    assert_eq!(ok.line().await.unwrap()["type"], "welcome");
    ok.send("{\"type\":\"robots\"}").await;
    assert_eq!(ok.line().await.unwrap()["type"], "robots");
    assert!(ran.lock().unwrap().is_empty());
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_token_and_a_port_range_past_65535_are_refused() {
    let (tx, _) = backend(Duration::ZERO);
    let (_s, states) = watch::channel(vec![RobotState::default()]);
    let mut c = ServerConfig::new(vec!["r0".into()]);
    c.token = Some("short".into());
    assert!(matches!(serve(c, tx.clone(), states.clone()).await, Err(ServeError::WeakToken(5))));
    let mut c = ServerConfig::new(vec!["r0".into(), "r1".into()]);
    c.port = u16::MAX;
    let e = serve(c, tx, states).await.err().expect("refused");
    assert!(matches!(e, ServeError::PortRange { robot: 1, .. }), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_connections_close_and_one_address_cannot_take_every_slot() {
    let (s, _) = server(Duration::ZERO, |c| {
        c.hello_timeout = Duration::from_millis(300);
        c.idle_timeout = Duration::from_millis(600);
        c.max_connections_per_address = 3;
    })
    .await;
    let port = s.ports[0].tcp;
    // No hello: closed after the hello timeout, with a word why.
    let mut mute = Raw::connect(port).await;
    assert_eq!(mute.line_within(Duration::from_secs(2)).await.unwrap()["code"], "hello_timeout");
    assert!(mute.line().await.is_none());
    // Welcomed, then silent: closed after the idle timeout.
    let mut idle = Raw::connect(port).await;
    idle.send(&hello("idle", None)).await;
    assert_eq!(idle.line().await.unwrap()["type"], "welcome");
    assert_eq!(idle.line_within(Duration::from_secs(2)).await.unwrap()["code"], "idle");
    // A subscriber's heartbeats keep it open past that.
    let mut sub = Raw::connect(port).await;
    sub.send(&hello("sub", None)).await;
    sub.send("{\"type\":\"subscribe\"}").await;
    let t0 = tokio::time::Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        sub.send(&format!("{{\"type\":\"heartbeat\",\"client\":\"sub\",\"seq\":1,\"sent_at_us\":{}}}", now_us())).await;
        let m = sub.line().await.expect("still open");
        assert_ne!(m["type"], "error", "{m}");
    }
    // Three connections from 127.0.0.1 (one of them `sub`); a fourth is refused.
    let _a = Raw::connect(port).await;
    let _b = Raw::connect(port).await;
    let mut d = Raw::connect(port).await;
    assert_eq!(d.line().await.unwrap()["code"], "too_many_connections");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_commands_is_bounded_and_told_overloaded() {
    // A slow robot and room for 2 waiting commands.
    let (s, _) = server(Duration::from_millis(200), |c| c.command_queue = 2).await;
    let mut c = Raw::connect(s.ports[0].tcp).await;
    c.send(&hello("flood", None)).await;
    assert_eq!(c.line().await.unwrap()["type"], "welcome");
    let burst: String = (1..=20).map(|seq| command("flood", seq, "IS") + "\n").collect();
    c.wr.write_all(burst.as_bytes()).await.unwrap();
    let (mut overloaded, mut acked) = (0, 0);
    while overloaded + acked < 20 {
        let m = c.line().await.expect("an answer to every command");
        match (m["type"].as_str(), m["code"].as_str()) {
            (Some("ack"), _) => acked += 1,
            (Some("error"), Some("overloaded")) => overloaded += 1,
            other => panic!("unexpected {other:?}: {m}"),
        }
    }
    assert!(overloaded >= 15, "{overloaded} of 20 refused as overloaded");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_connections_under_one_name_are_told_so() {
    let (s, _) = server(Duration::ZERO, |_| {}).await;
    let port = s.ports[0].tcp;
    let mut a = Raw::connect(port).await;
    a.send(&hello("same", None)).await;
    assert!(a.line().await.unwrap().get("name_in_use").is_none());
    let mut b = Raw::connect(port).await;
    b.send(&hello("same", None)).await;
    assert_eq!(b.line().await.unwrap()["name_in_use"], true);
    drop(a);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut c = Raw::connect(port).await;
    c.send(&hello("same", None)).await;
    assert_eq!(c.line().await.unwrap()["name_in_use"], true, "b still has it");
    s.shutdown().await;
}

/// One datagram to the server and whatever comes back within `wait`.
async fn udp_exchange(sock: &UdpSocket, port: u16, msg: &str, wait: Duration) -> Vec<serde_json::Value> {
    sock.send_to(msg.as_bytes(), ("127.0.0.1", port)).await.unwrap();
    let mut got = Vec::new();
    let mut buf = vec![0u8; 2048];
    while let Ok(Ok((n, _))) = tokio::time::timeout(wait, sock.recv_from(&mut buf)).await {
        got.push(serde_json::from_slice(&buf[..n]).unwrap());
    }
    got
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_udp_a_stranger_earns_one_short_error_and_a_failed_token_silence() {
    let (s, _) = server(Duration::ZERO, |c| c.token = Some(TOKEN.into())).await;
    let port = s.ports[0].udp.unwrap();
    let wait = Duration::from_millis(400);
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    // Before hello: no state pushes for a subscribe, no port map.
    for m in ["{\"type\":\"subscribe\"}", "{\"type\":\"robots\"}"] {
        let got = udp_exchange(&sock, port, m, wait).await;
        assert_eq!(got.len(), 1, "{m}: {got:?}");
        assert_eq!(got[0]["code"], "no_hello");
    }
    // A wrong token: refused once, then nothing at all from this address for a while.
    let got = udp_exchange(&sock, port, &hello("x", Some("wrong-token-of-length")), Duration::from_millis(200)).await;
    assert_eq!(got.len(), 1);
    assert_eq!(got[0]["code"], "unauthorized");
    let got = udp_exchange(&sock, port, &hello("x", Some(TOKEN)), Duration::from_millis(100)).await;
    assert!(got.is_empty(), "answered while backing off: {got:?}");
    // After the back-off (1 s for a first failure), the right token is welcomed.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let got = udp_exchange(&sock, port, &hello("x", Some(TOKEN)), wait).await;
    assert_eq!(got.first().map(|m| m["type"].clone()), Some("welcome".into()), "{got:?}");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udp_peers_are_bounded() {
    let (s, _) = server(Duration::ZERO, |c| c.max_udp_peers = 2).await;
    let port = s.ports[0].udp.unwrap();
    let wait = Duration::from_millis(300);
    let mut socks = Vec::new();
    for i in 0..3 {
        let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let got = udp_exchange(&sock, port, &hello(&format!("p{i}"), None), wait).await;
        socks.push((sock, got));
    }
    assert_eq!(socks[0].1[0]["type"], "welcome");
    assert_eq!(socks[1].1[0]["type"], "welcome");
    assert_eq!(socks[2].1[0]["code"], "too_many_peers", "{:?}", socks[2].1);
    s.shutdown().await;
}
