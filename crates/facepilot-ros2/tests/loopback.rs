//! facepilot's ROS 2 side against itself over real Zenoh sessions on loopback: the
//! simulator as a ROS 2 robot (a router here), our teleop link, and a bystander session that
//! reads the topics and the graph as a ROS 2 tool would.

use std::net::TcpListener;
use std::time::{Duration, Instant};

use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{Command, CommandLink};
use facepilot_ros2::keys::attachment;
use facepilot_ros2::msg::{Odometry, StringMsg, Twist, decode, encode};
use facepilot_ros2::{KeyStyle, Mode, Ros2Link, SimBridge, SimBridgeOptions, TeleopOptions, ZenohOptions};
use facepilot_sim::server::SimServer;
use facepilot_sim::{Arena, World};
use zenoh::Wait;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

struct Rig {
    rt: tokio::runtime::Runtime,
    sim: Option<SimServer>,
    bridge: Option<SimBridge>,
    endpoint: String,
    keys: KeyStyle,
}

impl Rig {
    fn start(keys: KeyStyle, robots: usize) -> Rig {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        let names: Vec<String> = (0..robots).map(|i| format!("r{i}")).collect();
        let mut config = ServerConfig::new(names.clone());
        config.port = 0;
        let sim = rt.block_on(facepilot_sim::server::start(World::new(Arena::standard(), &names), config)).unwrap();
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let opts = SimBridgeOptions {
            zenoh: ZenohOptions { mode: Mode::Router, listen: vec![endpoint.clone()], ..Default::default() },
            keys,
            namespaces: names.iter().map(|n| format!("/{n}")).collect(),
        };
        let bridge = facepilot_ros2::sim_bridge::start(opts, sim.direct.clone(), sim.snapshots.clone()).unwrap();
        Rig { rt, sim: Some(sim), bridge: Some(bridge), endpoint, keys }
    }

    fn peer(&self) -> zenoh::Session {
        ZenohOptions { connect: vec![self.endpoint.clone()], ..Default::default() }.open().unwrap()
    }

    fn teleop(&self, namespace: &str) -> Ros2Link {
        Ros2Link::start(TeleopOptions {
            zenoh: ZenohOptions { connect: vec![self.endpoint.clone()], ..Default::default() },
            keys: self.keys,
            namespace: namespace.into(),
            twist_stamped: false,
            motion: Default::default(),
        })
        .unwrap()
    }

    fn robot(&self, i: usize) -> facepilot_protocol::RobotState {
        self.sim.as_ref().unwrap().snapshots.borrow().robots[i].clone()
    }

    fn speed(&self, i: usize) -> f32 {
        self.sim.as_ref().unwrap().snapshots.borrow().velocities[i].0
    }

    /// Waits up to `secs` for `ok`, calling `tick` meanwhile (a control loop marking itself alive).
    fn until(&self, secs: f64, mut tick: impl FnMut(), ok: impl Fn(&Rig) -> bool) -> bool {
        let until = Instant::now() + Duration::from_secs_f64(secs);
        while Instant::now() < until {
            if ok(self) {
                return true;
            }
            tick();
            std::thread::sleep(Duration::from_millis(20));
        }
        ok(self)
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        drop(self.bridge.take());
        if let Some(sim) = self.sim.take() {
            self.rt.block_on(sim.shutdown());
        }
    }
}

#[test]
fn the_teleop_link_drives_the_simulated_robot_and_odometry_follows() {
    let rig = Rig::start(KeyStyle::Rmw { domain: 0 }, 1);
    let watcher = rig.peer();
    let odom = watcher.declare_subscriber("0/r0/odom/**").wait().unwrap();
    let vel = watcher.declare_subscriber("0/r0/cmd_vel/**").wait().unwrap();
    let mut link = rig.teleop("/r0");
    assert!(link.robot_seen, "the simulator's cmd_vel subscriber was not matched");
    link.send(Command::Arm, Some(("mouth_open", 0.9)), None);
    assert!(rig.until(3.0, || link.mark_alive(), |r| r.robot(0).armed), "ARM on facepilot/command never arrived");
    let x0 = rig.robot(0).pose.x;
    link.send(Command::Forward, Some(("smile", 0.95)), None);
    assert!(
        rig.until(3.0, || link.mark_alive(), |r| r.robot(0).pose.x - x0 > 0.2),
        "FWD did not move the robot (x {} → {})",
        x0,
        rig.robot(0).pose.x
    );
    // Kept up: well past the robot's 500 ms watchdog, it still drives.
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(1200) {
        link.mark_alive();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(rig.speed(0) > 0.2, "the robot stopped while the loop was alive: {}", rig.speed(0));
    // What went out on cmd_vel: twists at the speed level, each with rmw_zenoh's attachment.
    let mut seqs = Vec::new();
    while let Ok(Some(s)) = vel.try_recv() {
        let t: Twist = decode(&s.payload().to_bytes()).unwrap();
        assert_eq!(t, Twist::planar(0.3, 0.0));
        let a = s.attachment().expect("no attachment").to_bytes();
        assert_eq!(a.len(), 33);
        seqs.push(i64::from_le_bytes(a[..8].try_into().unwrap()));
    }
    assert!(seqs.len() >= 5, "only {} twists in 1.2 s of driving", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "sequence numbers {seqs:?}");
    // Odometry: in the odom frame, where the simulator has the robot.
    let mut last = None;
    while let Ok(Some(s)) = odom.try_recv() {
        last = Some(decode::<Odometry>(&s.payload().to_bytes()).unwrap());
    }
    let o = last.expect("no odometry");
    assert_eq!((o.header.frame_id.as_str(), o.child_frame_id.as_str()), ("r0/odom", "r0/base_link"));
    assert!((o.pose.pose.position.x - rig.robot(0).pose.x as f64).abs() < 0.2, "{:?}", o.pose.pose.position);
    assert!(o.twist.twist.linear.x > 0.2);
    // The control loop stalls: the link halts the robot.
    assert!(rig.until(3.0, || {}, |r| r.speed(0).abs() < 0.02), "a stalled loop left the robot at {}", rig.speed(0));
    // DIS latches: FWD does nothing until ARM.
    link.send(Command::Disarm, None, None);
    assert!(rig.until(3.0, || link.mark_alive(), |r| r.robot(0).stopped));
    let x1 = rig.robot(0).pose.x;
    link.send(Command::Forward, None, None);
    rig.until(0.8, || link.mark_alive(), |_| false);
    assert!((rig.robot(0).pose.x - x1).abs() < 0.02, "moved while DIS was latched");
}

#[test]
fn the_graph_shows_our_nodes_and_topics_as_ros_2_tools_read_it() {
    let rig = Rig::start(KeyStyle::Rmw { domain: 0 }, 1);
    let _link = rig.teleop("/r0");
    let watcher = rig.peer();
    let mut tokens = Vec::new();
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        let replies = watcher.liveliness().get("@ros2_lv/0/**").wait().unwrap();
        tokens = std::iter::from_fn(|| replies.recv().ok())
            .filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string()))
            .collect();
        let control = tokens.iter().any(|t| t.contains("facepilot_control"));
        if control && tokens.iter().any(|t| t.contains("/MS/")) && tokens.iter().any(|t| t.contains("/MP/")) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let has = |kind: &str, tail: &str| tokens.iter().any(|t| t.contains(kind) && t.contains(tail));
    assert!(has("/NN/", "%r0/facepilot_control"), "{tokens:#?}");
    assert!(has("/NN/", "%/facepilot_sim"), "{tokens:#?}");
    assert!(has("/MP/", "%r0%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_"), "{tokens:#?}");
    assert!(has("/MS/", "%r0%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_"), "{tokens:#?}");
    assert!(has("/MP/", "%r0%odom/nav_msgs::msg::dds_::Odometry_/RIHS01_"), "{tokens:#?}");
    assert!(has("/MP/", "%tf/tf2_msgs::msg::dds_::TFMessage_/RIHS01_"), "{tokens:#?}");
}

#[test]
fn every_publisher_is_obeyed_newest_first_and_a_silent_one_is_halted_by_the_watchdog() {
    let rig = Rig::start(KeyStyle::Rmw { domain: 0 }, 2);
    let (a, b) = (rig.peer(), rig.peer());
    let key = KeyStyle::Rmw { domain: 0 }.topic::<Twist>("/r1/cmd_vel");
    let cmd = KeyStyle::Rmw { domain: 0 }.topic::<StringMsg>("/r1/facepilot/command");
    let put = |s: &zenoh::Session, key: &str, payload: Vec<u8>, seq: i64| {
        s.put(key, payload).attachment(attachment(seq, 0, &[7; 16])).wait().unwrap();
    };
    rig.until(3.0, || put(&a, &cmd, encode(&StringMsg { data: "ARM".into() }), 1), |r| r.robot(1).armed);
    assert!(rig.robot(1).armed, "ARM from a plain publisher never arrived");
    // Publisher a drives forward, then b backward: the newest wins.
    let mut seq = 1;
    let forward = rig.until(
        3.0,
        || {
            seq += 1;
            put(&a, &key, encode(&Twist::planar(0.5, 0.0)), seq)
        },
        |r| r.speed(1) > 0.3,
    );
    assert!(forward, "a's twist did not drive r1 ({})", rig.speed(1));
    let backward = rig.until(
        3.0,
        || {
            seq += 1;
            put(&b, &key, encode(&Twist::planar(-0.3, 0.0)), seq)
        },
        |r| r.speed(1) < -0.2,
    );
    assert!(backward, "b's newer twist was not obeyed ({})", rig.speed(1));
    // r0 was never addressed.
    assert!(rig.speed(0).abs() < 0.01);
    // Both go silent: the simulator's own watchdog halts r1.
    assert!(rig.until(3.0, || {}, |r| r.speed(1).abs() < 0.02), "no watchdog halt on twists ({})", rig.speed(1));
    // A yaw rate turns it, counter-clockwise positive (REP 103).
    let yaw0 = rig.robot(1).pose.yaw;
    rig.until(
        0.6,
        || {
            seq += 1;
            put(&a, &key, encode(&Twist::planar(0.0, 1.0)), seq)
        },
        |_| false,
    );
    let turned = facepilot_sim::robot::wrap(rig.robot(1).pose.yaw - yaw0);
    assert!(turned > 0.2, "a +z yaw rate turned r1 by {turned} rad");
}

#[test]
fn bridge_keys_carry_plain_cdr_with_no_attachment() {
    let rig = Rig::start(KeyStyle::Bridge, 1);
    let watcher = rig.peer();
    let odom = watcher.declare_subscriber("r0/odom").wait().unwrap();
    let mut link = rig.teleop("/r0");
    assert!(link.robot_seen);
    link.send(Command::Arm, None, None);
    assert!(rig.until(3.0, || link.mark_alive(), |r| r.robot(0).armed));
    link.send(Command::Backward, None, None);
    assert!(rig.until(3.0, || link.mark_alive(), |r| r.speed(0) < -0.2), "BWD on bridge keys did not drive r0");
    let s = odom.recv_timeout(Duration::from_secs(2)).unwrap().expect("no odometry on r0/odom");
    assert!(s.attachment().is_none());
    assert!(decode::<Odometry>(&s.payload().to_bytes()).is_ok());
    // Malformed samples are counted, not obeyed, and the robot carries on.
    watcher.put("r0/cmd_vel", vec![0u8, 1, 0, 0, 9]).wait().unwrap();
    watcher.put("r0/facepilot/command", encode(&StringMsg { data: "FLY".into() })).wait().unwrap();
    assert!(rig.until(2.0, || link.mark_alive(), |r| r.bridge.as_ref().unwrap().malformed() == 2));
    assert!(rig.speed(0) < -0.2);
}

#[test]
fn unguarded_endpoints_off_this_machine_are_refused() {
    let open = |e: &str, insecure| {
        ZenohOptions { listen: vec![e.into()], insecure, ..Default::default() }.config().map(|_| ())
    };
    let e = open("tcp/0.0.0.0:7447", false).unwrap_err().to_string();
    assert!(e.contains("not TLS"), "{e}");
    let e = open("tls/192.168.1.5:7447", false).unwrap_err().to_string();
    assert!(e.contains("user and password"), "{e}");
    assert!(open("tcp/0.0.0.0:7447", true).is_ok());
    assert!(open("tcp/127.0.0.1:7447", false).is_ok());
    assert!(open("tcp/[::1]:7447", false).is_ok());
    assert!(open("tcp/localhost:7447", false).is_ok());
    // Endpoints in a configuration file are checked too.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("z.json5");
    std::fs::write(&file, r#"{ listen: { endpoints: ["tcp/0.0.0.0:7448"] } }"#).unwrap();
    let e = ZenohOptions { config_file: Some(file.clone()), ..Default::default() }.config().unwrap_err().to_string();
    assert!(e.contains("tcp/0.0.0.0:7448"), "{e}");
    // …whatever their shape (a list per mode), and they stand: no fallback replaces them.
    std::fs::write(&file, r#"{ connect: { endpoints: { peer: ["tcp/10.0.0.1:7447"] } } }"#).unwrap();
    let opts = |insecure| ZenohOptions {
        config_file: Some(file.clone()),
        insecure,
        fallback_connect: vec!["tcp/localhost:7447".into()],
        ..Default::default()
    };
    let e = opts(false).config().unwrap_err().to_string();
    assert!(e.contains("tcp/10.0.0.1:7447"), "{e}");
    let c = opts(true).config().unwrap().get_json("connect/endpoints").unwrap();
    assert!(c.contains("10.0.0.1") && !c.contains("localhost"), "{c}");
    let missing = ZenohOptions { config_file: Some("/no/such.json5".into()), ..Default::default() };
    assert!(missing.config().unwrap_err().to_string().contains("/no/such.json5"));
}

/// Makes a CA and a certificate for `localhost` with openssl, as docs/ros2.md does.
fn certificates(dir: &std::path::Path) {
    let run = |args: &[&str]| {
        let out = std::process::Command::new("openssl").args(args).current_dir(dir).output();
        let out = out.expect("openssl (scripts/setup.sh installs it)");
        assert!(out.status.success(), "openssl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    run(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        "/CN=facepilot-ca",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
    ]);
    run(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        "/CN=localhost",
        "-addext",
        "subjectAltName=DNS:localhost",
        "-keyout",
        "router.key",
        "-out",
        "router.csr",
    ]);
    run(&[
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-copy_extensions",
        "copy",
        "-out",
        "router.pem",
    ]);
}

#[test]
fn tls_with_a_user_and_password_carries_the_topics_and_a_wrong_password_is_shut_out() {
    let dir = tempfile::tempdir().unwrap();
    certificates(dir.path());
    let p = |f: &str| dir.path().join(f).display().to_string();
    std::fs::write(dir.path().join("users.txt"), "operator1:a-long-password\n").unwrap();
    let router = format!(
        r#"{{ transport: {{ link: {{ tls: {{ listen_certificate: "{}", listen_private_key: "{}" }} }},
             auth: {{ usrpwd: {{ dictionary_file: "{}" }} }} }} }}"#,
        p("router.pem"),
        p("router.key"),
        p("users.txt")
    );
    let operator = |password: &str| {
        format!(
            r#"{{ transport: {{ link: {{ tls: {{ root_ca_certificate: "{}" }} }},
                 auth: {{ usrpwd: {{ user: "operator1", password: "{password}" }} }} }} }}"#,
            p("ca.pem")
        )
    };
    std::fs::write(dir.path().join("router.json5"), router).unwrap();
    std::fs::write(dir.path().join("operator.json5"), operator("a-long-password")).unwrap();
    std::fs::write(dir.path().join("intruder.json5"), operator("wrong")).unwrap();
    let endpoint = format!("tls/localhost:{}", free_port());
    let router = ZenohOptions {
        mode: Mode::Router,
        listen: vec![endpoint.clone()],
        config_file: Some(dir.path().join("router.json5")),
        ..Default::default()
    }
    .open()
    .unwrap();
    let client = |file: &str| ZenohOptions {
        connect: vec![endpoint.clone()],
        config_file: Some(dir.path().join(file)),
        ..Default::default()
    };
    let sub = router.declare_subscriber("secret/**").wait().unwrap();
    // The intruder's session never reaches the router (its open may fail or stay alone).
    if let Ok(intruder) = client("intruder.json5").open() {
        for _ in 0..10 {
            intruder.put("secret/x", "intruder").wait().unwrap();
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let operator = client("operator.json5").open().expect("the operator's TLS session");
    let until = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    while Instant::now() < until && !got.iter().any(|s: &String| s == "operator") {
        operator.put("secret/x", "operator").wait().unwrap();
        while let Ok(Some(s)) = sub.try_recv() {
            got.push(String::from_utf8_lossy(&s.payload().to_bytes()).to_string());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(got.iter().any(|s| s == "operator"), "nothing arrived over TLS");
    assert!(!got.iter().any(|s| s == "intruder"), "a wrong password got through");
}

#[test]
fn a_lost_router_halts_the_robot_and_the_link_comes_back_with_it() {
    // Operator and robot as clients of a router of their own (clients talk only through it).
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let names = vec!["r0".to_string()];
    let mut config = ServerConfig::new(names.clone());
    config.port = 0;
    let sim = rt.block_on(facepilot_sim::server::start(World::new(Arena::standard(), &names), config)).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router_opts = ZenohOptions { mode: Mode::Router, listen: vec![endpoint.clone()], ..Default::default() };
    let router = router_opts.open().unwrap();
    let client = ZenohOptions { mode: Mode::Client, connect: vec![endpoint.clone()], ..Default::default() };
    let keys = KeyStyle::Rmw { domain: 0 };
    let opts = SimBridgeOptions { zenoh: client.clone(), keys, namespaces: vec!["/r0".into()] };
    let bridge = facepilot_ros2::sim_bridge::start(opts, sim.direct.clone(), sim.snapshots.clone()).unwrap();
    let teleop = TeleopOptions {
        zenoh: client,
        keys,
        namespace: "/r0".into(),
        twist_stamped: false,
        motion: Default::default(),
    };
    let mut link = Ros2Link::start(teleop).unwrap();
    let state = |f: &dyn Fn(&facepilot_protocol::RobotState, f32) -> bool| {
        let s = sim.snapshots.borrow();
        f(&s.robots[0], s.velocities[0].0)
    };
    let wait = |link: &mut Ros2Link, secs: f64, ok: &dyn Fn(&facepilot_protocol::RobotState, f32) -> bool| {
        let until = Instant::now() + Duration::from_secs_f64(secs);
        while Instant::now() < until && !state(ok) {
            link.mark_alive();
            std::thread::sleep(Duration::from_millis(10));
        }
        state(ok)
    };
    link.send(Command::Arm, None, None);
    assert!(wait(&mut link, 3.0, &|r, _| r.armed));
    link.send(Command::Forward, None, None);
    assert!(wait(&mut link, 3.0, &|_, v| v > 0.25), "FWD through the router did not drive");
    // The router dies mid-drive: nothing reaches the robot, whose watchdog halts it.
    let cut = Instant::now();
    router.close().wait().unwrap();
    drop(router);
    assert!(wait(&mut link, 3.0, &|_, v| v.abs() < 0.02), "the robot drove on without its router");
    let halted_in = cut.elapsed();
    eprintln!("halted {halted_in:?} after the router died");
    assert!(halted_in < Duration::from_secs(2), "halted {halted_in:?} after the router died");
    // The router is back on the same endpoint: both clients reconnect on their own.
    let router = router_opts.open().unwrap();
    let back = {
        let until = Instant::now() + Duration::from_secs(20);
        let mut moved = false;
        while Instant::now() < until && !moved {
            link.send(Command::Forward, None, None);
            moved = wait(&mut link, 0.5, &|_, v| v > 0.25);
        }
        moved
    };
    assert!(back, "no drive after the router came back");
    drop(link);
    drop(bridge);
    drop(router);
    rt.block_on(sim.shutdown());
}

/// What one scripted operator saw.
#[derive(Debug, Default)]
struct OperatorStats {
    drives: usize,
    stops: usize,
    lost_stops: usize,
    slowest_stop_s: f64,
    silences: usize,
    slowest_silence_s: f64,
}

/// One operator on `/r{i}`: drives forward and back in turns, each turn ended by `STOP`, two in
/// eight by going silent instead (the loop stops marking itself alive), one of each direction so
/// that the robot stays where it is.
fn operator(
    i: usize,
    endpoint: String,
    snaps: tokio::sync::watch::Receiver<facepilot_sim::Snapshot>,
    seconds: f64,
) -> OperatorStats {
    let speed = || snaps.borrow().velocities[i].0;
    let mut link = Ros2Link::start(TeleopOptions {
        zenoh: ZenohOptions { connect: vec![endpoint], ..Default::default() },
        keys: KeyStyle::Rmw { domain: 0 },
        namespace: format!("/r{i}"),
        twist_stamped: false,
        motion: Default::default(),
    })
    .unwrap();
    let until = |link: &mut Ros2Link, secs: f64, alive: bool, ok: &dyn Fn() -> bool| -> Option<f64> {
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < secs {
            if ok() {
                return Some(t0.elapsed().as_secs_f64());
            }
            if alive {
                link.mark_alive();
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    };
    link.send(Command::Arm, None, None);
    assert!(until(&mut link, 3.0, true, &|| snaps.borrow().robots[i].armed).is_some(), "r{i} never armed");
    let mut s = OperatorStats::default();
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut turn = 0;
    while Instant::now() < end {
        let forward = turn % 2 == 0;
        link.send(if forward { Command::Forward } else { Command::Backward }, None, None);
        let moving = |_: ()| speed().abs() > 0.2;
        if until(&mut link, 2.0, true, &|| moving(())).is_none() {
            let pose = snaps.borrow().robots[i].pose;
            panic!("r{i} did not drive on turn {turn} ({} m/s at {pose:?})", speed());
        }
        s.drives += 1;
        until(&mut link, 0.3, true, &|| false);
        if turn % 8 == 3 || turn % 8 == 6 {
            s.silences += 1;
            let halted = until(&mut link, 3.0, false, &|| speed().abs() < 0.05);
            let t = halted.unwrap_or_else(|| panic!("r{i} drove on after its operator went silent"));
            s.slowest_silence_s = s.slowest_silence_s.max(t);
        } else {
            s.stops += 1;
            link.send(Command::Stop, None, None);
            match until(&mut link, 1.0, true, &|| speed().abs() < 0.05) {
                Some(t) => s.slowest_stop_s = s.slowest_stop_s.max(t),
                None => s.lost_stops += 1,
            }
        }
        turn += 1;
    }
    s
}

fn fleet(seconds: f64) {
    let rig = Rig::start(KeyStyle::Rmw { domain: 0 }, 4);
    let snaps = rig.sim.as_ref().unwrap().snapshots.clone();
    let stats: Vec<OperatorStats> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|i| {
                let (endpoint, snaps) = (rig.endpoint.clone(), snaps.clone());
                scope.spawn(move || operator(i, endpoint, snaps, seconds))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let sum = |f: &dyn Fn(&OperatorStats) -> usize| stats.iter().map(f).sum::<usize>();
    let max = |f: &dyn Fn(&OperatorStats) -> f64| stats.iter().map(f).fold(0.0, f64::max);
    eprintln!(
        "fleet: 4 robots × 4 operators for {seconds} s: {} drives, {} STOPs ({} lost, slowest halt {:.3} s), \
         {} silences (slowest halt {:.3} s)",
        sum(&|s| s.drives),
        sum(&|s| s.stops),
        sum(&|s| s.lost_stops),
        max(&|s| s.slowest_stop_s),
        sum(&|s| s.silences),
        max(&|s| s.slowest_silence_s)
    );
    assert_eq!(sum(&|s| s.lost_stops), 0, "{stats:?}");
    assert!(sum(&|s| s.silences) >= 4, "{stats:?}");
    assert!(stats.iter().all(|s| s.drives >= 4), "{stats:?}");
    // Silence: the robot's 500 ms watchdog (or the link's stall halt), then braking.
    assert!(max(&|s| s.slowest_silence_s) < 1.0, "{stats:?}");
}

#[test]
fn a_fleet_of_four_through_one_router_loses_no_stop() {
    fleet(12.0);
}

/// The 10-minute run: `cargo test --release --workspace --test loopback -- --ignored fleet_soak --nocapture`
/// (`FLEET_SECONDS` to change it).
#[test]
#[ignore = "10 minutes"]
fn fleet_soak() {
    let seconds = std::env::var("FLEET_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(600.0);
    fleet(seconds);
}
