//! `facepilot bench link-faults`: the link under faults, on loopback. Robots × clients drive a
//! real simulator while clients are killed mid-stream, connections stall, a lossy relay drops
//! UDP datagrams, a hostile client floods malformed frames and a control loop stalls with its
//! socket alive; then every command is accounted for.
//!
//! Reported: commands the client accepted (discrete and `STOP`) that were neither acked nor
//! reported given up (must be 0), commands acked `rejected` that the robot ran anyway (0),
//! commands run twice (0), panics (0), resident memory early and at the end, and the time from
//! a stalled loop's last frame to its robot halting.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use facepilot_demo::stats::{percentile, sorted};
use facepilot_protocol::command::CommandKind;
use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{AckStatus, Client, ClientConfig, ClientEvent, Command};
use facepilot_sim::server::{CommandLog, SimServer, start};
use facepilot_sim::{Arena, World};
use serde::Serialize;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpStream, UdpSocket};

use super::Common;

/// Arguments of `facepilot bench link-faults`.
#[derive(Args, Debug)]
pub struct FaultBench {
    /// How long to run (the run: 600; CI: 20).
    #[arg(long, default_value_t = 600.0)]
    seconds: f64,
    /// Robots served.
    #[arg(long, default_value_t = 3)]
    robots: usize,
    /// Clients per robot (the last of each robot's talks UDP through the lossy relay).
    #[arg(long, default_value_t = 4)]
    clients: usize,
    /// Share of UDP datagrams the relay drops, each way.
    #[arg(long, default_value_t = 0.1)]
    drop: f64,
    /// Malformed frames the hostile client sends over the whole run.
    #[arg(long, default_value_t = 100_000)]
    malformed: u64,
}

/// What the run found.
#[derive(Debug, Default, Serialize)]
struct Report {
    seconds: f64,
    commands_sent: u64,
    executed: u64,
    duplicates: u64,
    rejected: u64,
    dropped_reported: u64,
    /// Discrete commands and STOPs accepted but neither acked nor reported given up.
    lost: u64,
    /// Motion set-points neither acked nor reported given up (DESIGN §5 lets them go, but the
    /// client says so: this should be 0 too).
    lost_motion: u64,
    /// Acked `rejected`, yet the robot applied them.
    refused_executed: u64,
    /// `(client, seq)` pairs the robot applied more than once.
    executed_twice: u64,
    clients_killed: u64,
    stalled_connections: u64,
    malformed_sent: u64,
    panics: u64,
    rss_kib_early: u64,
    rss_kib_end: u64,
    stall_to_halt_ms: Vec<f64>,
}

/// What the robots ran, by `(client, seq)`: how many times, and whether their rules refused it.
type Applied = HashMap<(String, u64), (u32, bool)>;

/// One driving client and the fate of what it sent.
struct Driver {
    client: Client,
    name: String,
    robot: usize,
    /// When it was killed (its answers are settled a while after).
    retired_at: Option<Instant>,
    /// seq → (command, outcome so far).
    sent: BTreeMap<u64, (Command, Option<Outcome>)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Outcome {
    Acked(AckStatus),
    Dropped,
}

impl Driver {
    fn take_events(&mut self) {
        while let Some(ev) = self.client.try_event() {
            match ev {
                ClientEvent::Ack { ack, .. } => {
                    if let Some(slot) = self.sent.get_mut(&ack.seq) {
                        // A duplicate ack never hides the first answer.
                        slot.1.get_or_insert(Outcome::Acked(ack.status));
                    }
                }
                ClientEvent::Dropped { seq, .. } => {
                    if let Some(slot) = self.sent.get_mut(&seq) {
                        slot.1.get_or_insert(Outcome::Dropped);
                    }
                }
                _ => {}
            }
        }
    }
}

/// The commands a driver cycles through: every kind, motion and safety included.
const SCRIPT: [Command; 8] = [
    Command::Arm,
    Command::Forward,
    Command::TurnLeft,
    Command::IncreaseSpeed,
    Command::Stop,
    Command::RotateCamera,
    Command::Backward,
    Command::Stop,
];

/// Folds a driver's commands into the report, and forgets what the robots ran for it.
fn settle_driver(d: &Driver, applied: &std::sync::Mutex<Applied>, report: &mut Report) {
    let mut applied = applied.lock().unwrap_or_else(|e| e.into_inner());
    for (seq, (command, outcome)) in &d.sent {
        let ran = applied.remove(&(d.name.clone(), *seq));
        match outcome {
            Some(Outcome::Acked(AckStatus::Executed)) => report.executed += 1,
            Some(Outcome::Acked(AckStatus::Duplicate)) => report.duplicates += 1,
            Some(Outcome::Acked(AckStatus::Rejected)) => {
                report.rejected += 1;
                // Refused by the robot's rules is logged as refused; anything else ran.
                if ran.is_some_and(|(_, refused_by_rules)| !refused_by_rules) {
                    report.refused_executed += 1;
                }
            }
            Some(Outcome::Dropped) => report.dropped_reported += 1,
            None if command.kind() != CommandKind::Motion => report.lost += 1,
            None => report.lost_motion += 1,
        }
        if ran.is_some_and(|(n, _)| n > 1) {
            report.executed_twice += 1;
        }
    }
}

/// Resident memory of this process, KiB.
fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).map(str::to_string))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Which datagrams a relay drops: a seeded xorshift, `share` of them.
struct Lossy {
    state: u64,
    share: f64,
}

impl Lossy {
    fn new(seed: u64, share: f64) -> Self {
        Self { state: seed.max(1), share }
    }

    /// Whether to drop the next datagram.
    fn drops(&mut self) -> bool {
        let r = &mut self.state;
        *r ^= *r << 13;
        *r ^= *r >> 7;
        *r ^= *r << 17;
        (*r % 10_000) as f64 / 10_000.0 < self.share
    }
}

/// A UDP relay on loopback that drops `drop` of the datagrams each way: clients talk to it as
/// to the robot's port.
async fn lossy_relay(server: SocketAddr, drop: f64) -> Result<SocketAddr> {
    let front = UdpSocket::bind("127.0.0.1:0").await?;
    let addr = front.local_addr()?;
    tokio::spawn(async move {
        let front = Arc::new(front);
        // One upstream socket per client address, so replies find their way back.
        let mut ups: HashMap<SocketAddr, Arc<UdpSocket>> = HashMap::new();
        let mut lose = Lossy::new(0x9E37_79B9_7F4A_7C15, drop);
        let mut buf = vec![0u8; 65_536];
        loop {
            let Ok((n, from)) = front.recv_from(&mut buf).await else { return };
            let up = match ups.get(&from) {
                Some(u) => Arc::clone(u),
                None => {
                    let Ok(u) = UdpSocket::bind("127.0.0.1:0").await else { continue };
                    if u.connect(server).await.is_err() {
                        continue;
                    }
                    let u = Arc::new(u);
                    ups.insert(from, Arc::clone(&u));
                    let (back, f) = (Arc::clone(&u), Arc::clone(&front));
                    let mut lose_back = Lossy::new(u64::from(from.port()) | 1, drop);
                    tokio::spawn(async move {
                        let mut b = vec![0u8; 65_536];
                        while let Ok(n) = back.recv(&mut b).await {
                            if !lose_back.drops() {
                                let _ = f.send_to(&b[..n], from).await;
                            }
                        }
                    });
                    u
                }
            };
            if !lose.drops() {
                let _ = up.send(&buf[..n]).await;
            }
        }
    });
    Ok(addr)
}

/// Sends `count` malformed frames to `port`, spread over `seconds`, reconnecting whenever the
/// server closes the connection (it does, for an oversize line).
async fn hostile(port: u16, count: u64, seconds: f64, sent: Arc<AtomicU64>) {
    const GARBAGE: [&[u8]; 6] = [
        b"not json at all\n",
        b"{\"type\":\"command\",\"seq\":\"x\"}\n",
        b"{\"type\":\"teleport\",\"to\":\"mars\"}\n",
        b"\xff\xfe\xfd\n",
        b"{\"type\":\"hello\",\"client\":\"h\",\"robot\":\"nobody\",\"protocol\":1}\n",
        b"{\"type\":\"command\",\"client\":\"h\",\"robot\":\"r0\",\"seq\":1,\"command\":\"FLY\",\"sent_at_us\":1}\n",
    ];
    let t0 = Instant::now();
    let mut stream: Option<TcpStream> = None;
    let mut i = 0u64;
    while i < count && t0.elapsed().as_secs_f64() < seconds {
        if stream.is_none() {
            stream = TcpStream::connect(("127.0.0.1", port)).await.ok();
        }
        let Some(s) = stream.as_mut() else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        // A batch of 100, then pace to the rate that spreads the count over the run.
        let mut batch = Vec::new();
        for k in 0..100u64.min(count - i) {
            batch.extend_from_slice(GARBAGE[((i + k) % GARBAGE.len() as u64) as usize]);
        }
        if s.write_all(&batch).await.is_err() {
            stream = None;
            continue;
        }
        let n = 100u64.min(count - i);
        i += n;
        sent.fetch_add(n, Ordering::Relaxed);
        let due = Duration::from_secs_f64(seconds * i as f64 / count.max(1) as f64);
        if let Some(wait) = due.checked_sub(t0.elapsed()) {
            tokio::time::sleep(wait.min(Duration::from_millis(200))).await;
        }
        // Drain what the server says back, so its replies never block it.
        let mut sink = [0u8; 65_536];
        while let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(1), async {
            s.readable().await?;
            s.try_read(&mut sink)
        })
        .await
        {
            if n == 0 {
                stream = None;
                break;
            }
        }
    }
}

/// Drives robot `robot` with a looping client, stalls its loop, and measures how long its robot
/// takes to halt; once per call.
async fn stall_once(sim: &SimServer, robot: usize, addr: &str) -> Option<f64> {
    let mut cc =
        ClientConfig::new(addr, format!("stall-{robot}-{}", facepilot_protocol::now_us()), format!("r{robot}"));
    cc.loop_liveness = true;
    let mut c = Client::start(cc);
    c.mark_alive();
    c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.ok()?;
    c.mark_alive();
    c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.ok()?;
    for _ in 0..10 {
        c.mark_alive();
        tokio::time::sleep(Duration::from_millis(33)).await;
    }
    c.mark_alive();
    let stalled = Instant::now();
    let mut snaps = sim.snapshots.clone();
    let halted = tokio::time::timeout(Duration::from_secs(3), async {
        loop {
            if snaps.changed().await.is_err() {
                return None;
            }
            let r = snaps.borrow().robots.get(robot).map(|r| r.last_command);
            if r == Some(Some(Command::Stop)) || r == Some(Some(Command::Disarm)) {
                return Some(stalled.elapsed().as_secs_f64() * 1e3);
            }
        }
    })
    .await
    .ok()
    .flatten();
    c.shutdown();
    halted
}

/// Runs `facepilot bench link-faults`.
pub fn run(b: FaultBench, common: &Common) -> Result<()> {
    let panics = Arc::new(AtomicU64::new(0));
    {
        let p = Arc::clone(&panics);
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            p.fetch_add(1, Ordering::Relaxed);
            previous(info);
        }));
    }
    let report = super::runtime()?.block_on(faults(&b, common, Arc::clone(&panics)))?;
    if common.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        let halt = sorted(report.stall_to_halt_ms.clone());
        println!(
            "{} s, {} robots × {} clients: {} commands sent; executed {}, duplicate {}, rejected {}, dropped (reported) {}",
            report.seconds,
            b.robots,
            b.clients,
            report.commands_sent,
            report.executed,
            report.duplicates,
            report.rejected,
            report.dropped_reported
        );
        println!(
            "lost {} (must be 0; motion set-points {}), refused but executed {} (0), executed twice {} (0), panics {} (0)",
            report.lost, report.lost_motion, report.refused_executed, report.executed_twice, report.panics
        );
        println!(
            "faults: {} clients killed mid-stream, {} stalled connections, {} malformed frames, {:.0} % of UDP datagrams dropped",
            report.clients_killed,
            report.stalled_connections,
            report.malformed_sent,
            b.drop * 100.0
        );
        println!(
            "resident memory {} KiB early, {} KiB at the end ({:+.1} %); stalled loop → halt {} runs, p50 {:.0} ms, max {:.0} ms (rule: 500 ms + a step)",
            report.rss_kib_early,
            report.rss_kib_end,
            (report.rss_kib_end as f64 / report.rss_kib_early.max(1) as f64 - 1.0) * 100.0,
            halt.len(),
            percentile(&halt, 0.5),
            halt.last().copied().unwrap_or(f64::NAN)
        );
    }
    let bad = report.lost + report.refused_executed + report.executed_twice + report.panics;
    anyhow::ensure!(bad == 0, "the link lost, repeated or ran refused commands, or panicked (see above)");
    Ok(())
}

async fn faults(b: &FaultBench, common: &Common, panics: Arc<AtomicU64>) -> Result<Report> {
    // The driven robots, and one more that only the stalling loop drives (any other client's
    // commands would feed its watchdog).
    let driven = b.robots.max(1);
    let names: Vec<String> = (0..=driven).map(|i| format!("r{i}")).collect();
    let mut arena = Arena::standard();
    arena.objects.clear();
    let mut cfg = ServerConfig::new(names.clone());
    cfg.udp = true;
    let sim = start(World::new(arena, &names), cfg).await.context("starting the simulator")?;
    let mut log = sim.log.subscribe();
    // Every command the robots applied (or refused by their rules), by (client, seq).
    let applied: Arc<std::sync::Mutex<Applied>> = Arc::default();
    // Clients whose commands are all settled, and runs seen for them afterwards.
    let settled: Arc<std::sync::Mutex<std::collections::HashSet<String>>> = Arc::default();
    let late = Arc::new(AtomicU64::new(0));
    {
        let (applied, settled, late) = (Arc::clone(&applied), Arc::clone(&settled), Arc::clone(&late));
        tokio::spawn(async move {
            loop {
                match log.recv().await {
                    Ok(CommandLog { client, seq, refused, .. }) => {
                        if settled.lock().unwrap_or_else(|e| e.into_inner()).contains(&client) {
                            late.fetch_add(1, Ordering::Relaxed);
                            continue;
                        }
                        let mut a = applied.lock().unwrap_or_else(|e| e.into_inner());
                        let e = a.entry((client, seq)).or_insert((0, refused.is_some()));
                        e.0 += 1;
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                        eprintln!("warning: the command log lagged by {n} entries");
                    }
                    Err(_) => return,
                }
            }
        });
    }
    let tcp = |r: usize| format!("127.0.0.1:{}", sim.server.ports[r].tcp);
    let mut relays = Vec::new();
    for r in 0..driven {
        let udp = sim.server.ports[r].udp.context("the simulator serves UDP")?;
        relays.push(lossy_relay(SocketAddr::from(([127, 0, 0, 1], udp)), b.drop).await?);
    }
    let new_driver = |r: usize, k: usize, life: u64| -> Driver {
        let name = format!("drv-{r}-{k}-{life}");
        let udp = k + 1 == b.clients;
        let addr = if udp { relays[r].to_string() } else { tcp(r) };
        let mut cc = ClientConfig::new(addr, name.clone(), format!("r{r}"));
        cc.udp = udp;
        Driver { client: Client::start(cc), name, robot: r, retired_at: None, sent: BTreeMap::new() }
    };
    let mut drivers: Vec<Driver> = Vec::new();
    for r in 0..driven {
        for k in 0..b.clients.max(1) {
            drivers.push(new_driver(r, k, 0));
        }
    }
    let malformed = Arc::new(AtomicU64::new(0));
    tokio::spawn(hostile(sim.server.ports[0].tcp, b.malformed, b.seconds, Arc::clone(&malformed)));
    let mut report = Report { seconds: b.seconds, ..Report::default() };
    let mut retired: Vec<Driver> = Vec::new();
    let mut stalls: Vec<TcpStream> = Vec::new();
    let t0 = Instant::now();
    let (mut step, mut generation) = (0u64, 1u64);
    let early_at = (b.seconds / 10.0).clamp(1.0, 60.0);
    let mut next_stall_probe = 5.0_f64.min(b.seconds / 2.0);
    while t0.elapsed().as_secs_f64() < b.seconds {
        let elapsed = t0.elapsed().as_secs_f64();
        // Each driver sends its next command at about 20 Hz.
        for d in drivers.iter_mut() {
            let c = SCRIPT[(step as usize + d.robot) % SCRIPT.len()];
            let seq = d.client.send(c, None, None);
            d.sent.insert(seq, (c, None));
            report.commands_sent += 1;
            d.take_events();
        }
        step += 1;
        // Every 2 s: a client killed mid-stream (shut down with commands in flight), a new one
        // in its place; a connection that stalls before hello, one that stalls after.
        if step % 40 == 0 {
            let i = (step / 40) as usize % drivers.len();
            let (r, k) = (drivers[i].robot, i % b.clients.max(1));
            let mut killed = std::mem::replace(&mut drivers[i], new_driver(r, k, generation));
            generation += 1;
            killed.client.shutdown();
            killed.retired_at = Some(Instant::now());
            retired.push(killed);
            // Settle the clients killed long enough ago, so that the run's own bookkeeping does
            // not grow with its length (the memory figures are the server's).
            let settle = Duration::from_secs(10);
            let (old, young): (Vec<Driver>, Vec<Driver>) =
                retired.drain(..).partition(|d| d.retired_at.is_some_and(|t| t.elapsed() > settle));
            retired = young;
            for mut d in old {
                d.take_events();
                settle_driver(&d, &applied, &mut report);
                settled.lock().unwrap_or_else(|e| e.into_inner()).insert(d.name.clone());
            }
            report.clients_killed += 1;
            if let Ok(s) = TcpStream::connect(("127.0.0.1", sim.server.ports[r].tcp)).await {
                stalls.push(s);
                report.stalled_connections += 1;
            }
            // The server closes them after its hello timeout; ours are let go in time too.
            if stalls.len() > 32 {
                stalls.remove(0);
            }
        }
        if report.rss_kib_early == 0 && elapsed >= early_at {
            report.rss_kib_early = rss_kib();
        }
        if elapsed >= next_stall_probe {
            if let Some(ms) = stall_once(&sim, driven, &tcp(driven)).await {
                report.stall_to_halt_ms.push(ms);
            }
            next_stall_probe = t0.elapsed().as_secs_f64() + 10.0;
        }
        if !common.quiet && step % 200 == 0 {
            eprint!("\r{:.0}/{:.0} s, {} commands", elapsed, b.seconds, report.commands_sent);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    if !common.quiet {
        eprintln!();
    }
    // Let every answer come in while the clients live (an un-acked STOP is re-sent until
    // acked, a discrete command gives up after 2 s), then shut them down.
    let drain = |drivers: &mut Vec<Driver>, retired: &mut Vec<Driver>| {
        for d in drivers.iter_mut().chain(retired.iter_mut()) {
            d.take_events();
        }
    };
    let drain_until = Instant::now() + Duration::from_secs(4);
    while Instant::now() < drain_until {
        drain(&mut drivers, &mut retired);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    for d in drivers.iter() {
        d.client.shutdown();
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    drain(&mut drivers, &mut retired);
    report.rss_kib_end = rss_kib();
    report.malformed_sent = malformed.load(Ordering::Relaxed);
    for d in drivers.iter().chain(retired.iter()) {
        settle_driver(d, &applied, &mut report);
    }
    // Anything run for a client already settled ran after all its commands were answered.
    report.executed_twice += late.load(Ordering::Relaxed);
    report.panics = panics.load(Ordering::Relaxed);
    drop(stalls);
    sim.shutdown().await;
    Ok(report)
}
