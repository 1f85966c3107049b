//! One module per subcommand, plus the flags they share.

pub mod bench;
pub mod bench_live;
pub mod control;
pub mod demo;
pub mod eval;
pub mod generate;
pub mod info;
pub mod predict;
pub mod robot;
pub mod send;
pub mod sim;
pub mod train;
pub mod window;

use clap::Args;

/// Flags every subcommand takes the same way.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Print one JSON object instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    /// No progress output.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Compute threads for the CPU backend.
    #[arg(long, global = true, default_value_t = 2)]
    pub threads: usize,
}

impl Common {
    /// Applies the thread count (once, before any tensor work).
    pub fn apply(&self) {
        facepilot_model::infer::set_threads(self.threads);
    }
}

/// Parses a length of time in seconds, 0 or more (`--calibrate`): clap names the flag in the error.
pub fn seconds(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(s) if s.is_finite() && s >= 0.0 => Ok(s),
        Ok(_) => Err(format!("{text} is not a length of time: give seconds, 0 or more")),
        Err(e) => Err(format!("{text} is not a number of seconds ({e})")),
    }
}

/// How to reach a robot: shared by `send`, `control` and `demo`.
#[derive(Args, Debug, Clone)]
pub struct Link {
    /// The robot's name on the server.
    #[arg(long, default_value = "r0")]
    pub robot: String,
    /// This client's name (sessions and duplicate detection are keyed by it).
    #[arg(long, default_value = "facepilot")]
    pub client: String,
    /// The server's token, when it needs one.
    #[arg(long, env = "FACEPILOT_TOKEN")]
    pub token: Option<String>,
    /// Speak UDP instead of TCP.
    #[arg(long)]
    pub udp: bool,
}

impl Link {
    /// A client config for `addr`.
    pub fn config(&self, addr: &str) -> facepilot_protocol::ClientConfig {
        let mut c = facepilot_protocol::ClientConfig::new(addr, self.client.clone(), self.robot.clone());
        c.token = self.token.clone();
        c.udp = self.udp;
        c
    }
}

/// A multi-threaded tokio runtime for the network subcommands.
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?)
}

#[cfg(test)]
mod tests {
    #[test]
    fn seconds_are_zero_or_more_and_finite() {
        assert_eq!(super::seconds("5"), Ok(5.0));
        assert_eq!(super::seconds(" 0 "), Ok(0.0));
        for bad in ["-1", "inf", "NaN", "five", ""] {
            assert!(super::seconds(bad).is_err(), "{bad}");
        }
    }
}
