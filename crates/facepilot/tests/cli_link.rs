//! The link's safety from the command line: a token from the environment guards every
//! message of a server bound beyond loopback, and `control --source` sends `STOP` for the space
//! bar and for Ctrl-C, whatever the face does.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn model_dir() -> PathBuf {
    let here = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    here.unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR"))).join("../../models/default")
}

/// One request line to `port` and the first line back (or `None` if the server closed).
fn ask(port: u16, line: &str) -> Option<serde_json::Value> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(format!("{line}\n").as_bytes()).unwrap();
    let mut answer = String::new();
    BufReader::new(s).read_line(&mut answer).ok()?;
    serde_json::from_str(&answer).ok()
}

#[test]
fn a_sim_on_every_interface_refuses_a_stranger_hello_subscribe_and_robots_alike() {
    let mut sim = Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .args(["sim", "--bind", "0.0.0.0", "--port", "0", "--duration", "30", "--course", "none"])
        .env("FACEPILOT_TOKEN", "a-long-random-token")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(sim.stdout.take().unwrap()).read_line(&mut first).unwrap();
    let map: serde_json::Value = serde_json::from_str(&first).unwrap_or_else(|e| panic!("{first:?}: {e}"));
    let port = map["robots"][0]["tcp"].as_u64().unwrap() as u16;
    for line in [
        r#"{"type":"hello","client":"x","robot":"r0","protocol":1}"#,
        r#"{"type":"hello","client":"x","robot":"r0","protocol":1,"token":"not-the-right-token"}"#,
        r#"{"type":"subscribe"}"#,
        r#"{"type":"robots"}"#,
    ] {
        let answer = ask(port, line).unwrap_or_else(|| panic!("{line}: closed without a word"));
        assert_eq!(answer["type"], "error", "{line} → {answer}");
        assert!(answer.get("robots").is_none() && answer.get("pose").is_none(), "{answer}");
    }
    let welcome = ask(port, r#"{"type":"hello","client":"x","robot":"r0","protocol":1,"token":"a-long-random-token"}"#);
    assert_eq!(welcome.unwrap()["type"], "welcome");
    let _ = sim.kill();
    let _ = sim.wait();

    // A short token is refused before anything binds.
    let out = Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .args(["sim", "--bind", "0.0.0.0", "--port", "0", "--duration", "1"])
        .env("FACEPILOT_TOKEN", "short")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 16"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn the_space_bar_and_ctrl_c_send_stop_whatever_the_face_does() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let names = vec!["r0".to_string()];
    let sim = rt
        .block_on(facepilot_sim::server::start(
            facepilot_sim::World::new(facepilot_sim::Arena::standard(), &names),
            facepilot_protocol::server::ServerConfig::new(names.clone()),
        ))
        .unwrap();
    let mut log = sim.log.subscribe();
    let port = sim.server.ports[0].tcp;
    let mut control = Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .args(["control", "--connect", &format!("127.0.0.1:{port}"), "--source", "synthetic:90002"])
        .args(["--true-face", "--calibrate", "0", "--duration", "40", "--model"])
        .arg(model_dir())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the loop to say it listens for the keys.
    let mut stderr = BufReader::new(control.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("space bar") {
        line.clear();
        assert!(stderr.read_line(&mut line).unwrap() > 0, "control ended before its loop");
    }
    let rest = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let stops_within = |log: &mut tokio::sync::broadcast::Receiver<facepilot_sim::server::CommandLog>, wait| {
        rt.block_on(async {
            tokio::time::timeout(wait, async {
                loop {
                    match log.recv().await {
                        Ok(c) if c.command == facepilot_protocol::Command::Stop => return true,
                        Ok(_) | Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                        Err(_) => return false,
                    }
                }
            })
            .await
            .unwrap_or(false)
        })
    };
    std::thread::sleep(Duration::from_millis(500));
    control.stdin.as_mut().unwrap().write_all(b" ").unwrap();
    control.stdin.as_mut().unwrap().flush().unwrap();
    assert!(stops_within(&mut log, Duration::from_secs(5)), "no STOP for the space bar");
    // Ctrl-C: a STOP, then the session ends (long before its 40 s).
    let t0 = Instant::now();
    // SAFETY: signalling our own child.
    unsafe {
        libc::kill(control.id() as i32, libc::SIGINT);
    }
    assert!(stops_within(&mut log, Duration::from_secs(5)), "no STOP for Ctrl-C");
    let status = loop {
        if let Some(s) = control.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "control did not end after Ctrl-C");
        std::thread::sleep(Duration::from_millis(50));
    };
    let text = rest.join().unwrap();
    assert!(status.success(), "{status}: {text}");
    assert!(text.contains("EMERGENCY STOP"), "{text}");
    rt.block_on(sim.shutdown());
}

#[test]
fn ros2_flags_say_how_to_get_ros2_or_what_they_need() {
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_facepilot")).args(args).output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string())
    };
    if cfg!(feature = "ros2") {
        // Built with ROS 2: --ros2 takes no --connect, and a bad namespace is named.
        let (ok, e) = run(&["control", "--ros2", "--connect", "127.0.0.1:1", "--source", "synthetic"]);
        assert!(!ok && e.contains("drop --connect"), "{e}");
        let (ok, e) = run(&["control", "--ros2", "--namespace", "/9x", "--source", "synthetic", "--calibrate", "0"]);
        assert!(!ok && e.contains("namespace"), "{e}");
        let (ok, e) = run(&["sim", "--ros2", "--zenoh-listen", "tcp/0.0.0.0:7447", "--duration", "1"]);
        assert!(!ok && e.contains("not TLS"), "{e}");
    } else {
        for args in [
            &["control", "--ros2", "--source", "synthetic"][..],
            &["sim", "--ros2", "--duration", "1"],
            &["demo", "--ros2", "--headless", "--duration", "1"],
        ] {
            let (ok, e) = run(args);
            assert!(!ok && e.contains("--features ros2"), "{args:?}: {e}");
        }
    }
    // Either way, --control needs somewhere to send.
    let (ok, e) = run(&["control", "--source", "synthetic", "--calibrate", "0"]);
    assert!(!ok && e.contains("--connect"), "{e}");
}
