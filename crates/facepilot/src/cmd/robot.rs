//! `facepilot robot --serial PORT`: the protocol served for a microcontroller robot.

use std::net::IpAddr;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_protocol::server::ServerConfig;

use super::{Common, runtime};

/// Arguments of `facepilot robot`.
#[derive(Args, Debug)]
pub struct RobotArgs {
    /// Serial port of the board (e.g. /dev/ttyACM0).
    #[arg(long)]
    serial: String,
    /// Baud rate (the sketch uses 115200).
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// The robot's name on the link.
    #[arg(long, default_value = "r0")]
    name: String,
    /// TCP port (0 lets the OS choose).
    #[arg(long, default_value_t = 7700)]
    port: u16,
    /// Address to bind; anything but loopback needs a token (FACEPILOT_TOKEN or --token-file).
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    #[command(flatten)]
    token: super::Token,
    #[command(flatten)]
    common: Common,
}

/// Runs `facepilot robot`.
pub fn run(a: RobotArgs) -> Result<()> {
    let mut config = ServerConfig::new(vec![a.name.clone()]);
    config.port = a.port;
    config.bind = a.bind;
    config.token = a.token.value()?;
    runtime()?.block_on(async move {
        let bridge = facepilot_robot::start(&a.serial, a.baud, config).await.context("starting the serial bridge")?;
        println!("{}", bridge.server.ports_json());
        let _ = tokio::signal::ctrl_c().await;
        bridge.server.shutdown().await;
        if !a.common.quiet {
            eprintln!("watchdog STOPs sent to the board: {}", *bridge.watchdog_stops.borrow());
        }
        Ok(())
    })
}
