//! `facepilot send ADDR COMMAND...`: one-shot commands, acks printed as JSON.

use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_protocol::{ClientEvent, Command, Message};

use super::{Link, runtime};

/// Arguments of `facepilot send`.
#[derive(Args, Debug)]
pub struct SendArgs {
    /// host:port of the robot's port (see the JSON line `facepilot sim` prints).
    addr: String,
    /// Commands, in order: FWD BWD IS LT RT ARM DIS PCK DRP RC STOP.
    #[arg(required = true)]
    commands: Vec<String>,
    /// Seconds to wait for each ack.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
    #[command(flatten)]
    link: Link,
}

/// Runs `facepilot send`.
pub fn run(a: SendArgs) -> Result<()> {
    let commands: Vec<Command> =
        a.commands.iter().map(|c| c.parse::<Command>()).collect::<Result<_, _>>().map_err(anyhow::Error::new)?;
    let mut config = a.link.config(&a.addr)?;
    config.backoff.1 = Duration::from_millis(200);
    runtime()?.block_on(async move {
        let mut client = facepilot_protocol::Client::start(config);
        // Wait for the welcome; the client retries by itself until the deadline.
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(a.timeout);
        loop {
            match tokio::time::timeout_at(deadline, client.next_event()).await {
                Ok(Some(ClientEvent::Connected(_))) => break,
                Ok(Some(ClientEvent::LinkLost(why))) => anyhow::bail!("{}: {why}", a.addr),
                Ok(Some(_)) => {}
                Ok(None) | Err(_) => {
                    anyhow::bail!("cannot connect to {} within {} s (is `facepilot sim` running?)", a.addr, a.timeout)
                }
            }
        }
        for c in commands {
            let (ack, rtt) = client
                .send_and_wait(c, Duration::from_secs_f64(a.timeout))
                .await
                .map_err(anyhow::Error::msg)
                .with_context(|| format!("sending {c}"))?;
            let mut v = serde_json::to_value(Message::Ack(ack))?;
            v["command"] = serde_json::json!(c);
            v["round_trip_us"] = serde_json::json!(rtt);
            println!("{v}");
        }
        Ok(())
    })
}
