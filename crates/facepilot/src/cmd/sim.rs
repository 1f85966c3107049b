//! `facepilot sim`: the simulator on one port per robot, logging each command.

use std::net::IpAddr;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_protocol::Command;
use facepilot_protocol::server::ServerConfig;
use facepilot_sim::server::{DirectInput, start};
use facepilot_sim::{Arena, World};

use super::window::{Show, WindowArgs};
use super::{Common, runtime};

/// Arguments of `facepilot sim`.
#[derive(Args, Debug)]
pub struct SimArgs {
    /// Number of robots (r0, r1, …), one port each.
    #[arg(long, default_value_t = 1)]
    robots: usize,
    /// First port (robot i gets PORT + i); 0 lets the OS choose.
    #[arg(long, default_value_t = 7700)]
    port: u16,
    /// Also serve UDP on the same port numbers.
    #[arg(long)]
    udp: bool,
    /// Address to bind; anything but loopback needs a token (FACEPILOT_TOKEN or --token-file).
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    #[command(flatten)]
    token: super::Token,
    /// Course: gates (two gates and a pick-and-place), or none.
    #[arg(long, default_value = "gates")]
    course: String,
    /// Stop after this many seconds (default: run until Ctrl-C, or until the window closes).
    #[arg(long)]
    duration: Option<f64>,
    /// Show the arena in a 3D window (it only watches: the simulation is the headless one).
    #[arg(long)]
    view: bool,
    #[command(flatten)]
    window: WindowArgs,
    /// Start every robot armed (a ROS 2 teleop, such as teleop_twist_keyboard, has no ARM).
    #[arg(long)]
    armed: bool,
    #[command(flatten)]
    ros2: super::ros2::Ros2Args,
    #[command(flatten)]
    common: Common,
}

/// The simulator's side beside our own ports: arming at start, and the ROS 2 bridge.
struct Extras {
    #[cfg(feature = "ros2")]
    bridge: Option<facepilot_ros2::SimBridge>,
}

impl Drop for Extras {
    fn drop(&mut self) {
        #[cfg(feature = "ros2")]
        if let Some(b) = self.bridge.take()
            && b.malformed() > 0
        {
            eprintln!("ROS 2: {} malformed samples ignored", b.malformed());
        }
    }
}

impl Extras {
    fn start(a: &SimArgs, sim: &facepilot_sim::server::SimServer, names: &[String]) -> Result<Self> {
        if a.armed {
            for robot in 0..names.len() {
                let arm =
                    DirectInput::Command { robot, command: Command::Arm, source: "sim --armed".into(), done: None };
                sim.direct.try_send(arm).map_err(|e| anyhow::anyhow!("arming robot {robot}: {e}"))?;
            }
        }
        #[cfg(feature = "ros2")]
        let bridge = if a.ros2.ros2 {
            let namespaces = names.iter().map(|n| format!("/{n}")).collect();
            let opts = facepilot_ros2::SimBridgeOptions {
                // A router where it listens (others meet through it), else a peer.
                zenoh: {
                    let listens = !a.ros2.zenoh.zenoh_listen.is_empty() || a.ros2.zenoh.zenoh_connect.is_empty();
                    let mode = if listens { facepilot_ros2::Mode::Router } else { facepilot_ros2::Mode::Peer };
                    let fallback_listen = if a.ros2.zenoh.zenoh_connect.is_empty() { "tcp/127.0.0.1:7447" } else { "" };
                    a.ros2.zenoh.options(("", fallback_listen), mode)
                },
                keys: a.ros2.zenoh.keys(),
                namespaces,
            };
            let bridge = facepilot_ros2::sim_bridge::start(opts, sim.direct.clone(), sim.snapshots.clone())
                .context("joining ROS 2 over Zenoh")?;
            if !a.common.quiet {
                eprintln!("ROS 2: {}", bridge.topics.join(", "));
            }
            Some(bridge)
        } else {
            None
        };
        Ok(Self {
            #[cfg(feature = "ros2")]
            bridge,
        })
    }
}

fn print_entry(e: &facepilot_sim::server::CommandLog, common: &Common) -> Result<()> {
    if common.quiet {
        return Ok(());
    }
    if common.json {
        println!("{}", serde_json::to_string(e)?);
    } else {
        match &e.refused {
            None => eprintln!("{} {} executed", e.robot, e.command),
            Some(why) => eprintln!("{} {} refused: {why}", e.robot, e.command),
        }
    }
    Ok(())
}

/// Runs `facepilot sim`.
pub fn run(a: SimArgs) -> Result<()> {
    anyhow::ensure!(a.robots >= 1, "--robots must be at least 1");
    a.ros2.check_built()?;
    let arena = Arena::with_course(&a.course).map_err(anyhow::Error::msg)?;
    let names: Vec<String> = (0..a.robots).map(|i| format!("r{i}")).collect();
    let mut config = ServerConfig::new(names.clone());
    config.bind = a.bind;
    config.port = a.port;
    config.udp = a.udp;
    config.token = a.token.value()?;
    if a.view && super::window::available() {
        return run_with_view(a, arena, names, config);
    }
    if a.view {
        eprintln!("warning: no window (no display, or built without `view`); running headless");
    }
    runtime()?.block_on(async move {
        let sim = start(World::new(arena, &names), config).await.context("starting the simulator")?;
        println!("{}", sim.server.ports_json());
        // Blocks only while the bridge's own thread joins Zenoh.
        let extras = Extras::start(&a, &sim, &names)?;
        let mut log = sim.log.subscribe();
        let until = async {
            match a.duration {
                Some(s) => tokio::time::sleep(std::time::Duration::from_secs_f64(s)).await,
                None => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
        };
        tokio::pin!(until);
        loop {
            tokio::select! {
                _ = &mut until => break,
                entry = log.recv() => match entry {
                    Ok(e) => print_entry(&e, &a.common)?,
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                    Err(_) => break,
                },
            }
        }
        drop(extras);
        let world = sim.shutdown().await;
        if !a.common.quiet {
            eprintln!("simulated {:.1} s; watchdog stops: {}", world.time_s(), world.watchdog_stops);
        }
        Ok(())
    })
}

/// `--view`: the server on the runtime's threads, the window on this one, until it closes.
fn run_with_view(a: SimArgs, arena: Arena, names: Vec<String>, config: ServerConfig) -> Result<()> {
    let rt = runtime()?;
    let sim = rt.block_on(start(World::new(arena.clone(), &names), config)).context("starting the simulator")?;
    println!("{}", sim.server.ports_json());
    let extras = Extras::start(&a, &sim, &names)?;
    let mut log = sim.log.subscribe();
    let common = a.common.clone();
    rt.spawn(async move {
        loop {
            match log.recv().await {
                Ok(e) => {
                    if let Err(err) = print_entry(&e, &common) {
                        eprintln!("error: {err:#}");
                    }
                }
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                Err(_) => break,
            }
        }
    });
    let show = Show { title: "facepilot sim", sim: Some((&sim, arena)), monitor: None, close_after_s: a.duration };
    let shown = super::window::open(show, &a.window);
    drop(extras);
    let world = rt.block_on(sim.shutdown());
    if !a.common.quiet {
        eprintln!("simulated {:.1} s; watchdog stops: {}", world.time_s(), world.watchdog_stops);
    }
    shown
}
