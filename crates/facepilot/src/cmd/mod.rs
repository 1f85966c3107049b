//! One module per subcommand, plus the flags they share.

pub mod adapt;
pub mod bench;
pub mod bench_faults;
pub mod bench_live;
pub mod bench_model;
pub mod control;
pub mod convert_replay;
pub mod demo;
pub mod enroll;
pub mod eval;
pub mod eval_video;
pub mod generate;
pub mod info;
pub mod mesh_input;
pub mod predict;
pub mod robot;
pub mod ros2;
pub mod send;
pub mod sim;
pub mod stop_keys;
pub mod train;
pub mod window;

use clap::Args;
use facepilot_protocol::bindings::Profile;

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

/// A share of 0–1 (`enroll --backdrop`, `--base-mix`, `train --camera-look`).
pub fn share(s: &str) -> std::result::Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} is not a share between 0 and 1")),
        Err(e) => Err(format!("{s:?} is not a number: {e}")),
    }
}

/// Writes a `size`² RGB crop the model saw as a PNG (`eval-video --crops`, `adapt --crops`).
pub fn save_crop(path: &std::path::Path, size: u32, rgb: Vec<u8>) -> anyhow::Result<()> {
    use anyhow::Context;
    image::RgbImage::from_raw(size, size, rgb)
        .context("a crop of the wrong size")?
        .save(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// How to reach a robot: shared by `send`, `control` and `demo`.
#[derive(Args, Debug, Clone)]
pub struct Link {
    /// The robot's name on the server.
    #[arg(long, default_value = "r0")]
    pub robot: String,
    /// This client's name (sessions and duplicate detection are keyed by it); default: one of
    /// its own, `facepilot-<host>-<pid>`, so that two controllers never share a session.
    #[arg(long)]
    pub client: Option<String>,
    #[command(flatten)]
    pub token: Token,
    /// Speak UDP instead of TCP.
    #[arg(long)]
    pub udp: bool,
}

impl Link {
    /// A client config for `addr`.
    pub fn config(&self, addr: &str) -> anyhow::Result<facepilot_protocol::ClientConfig> {
        let name = self.client.clone().unwrap_or_else(default_client_name);
        let mut c = facepilot_protocol::ClientConfig::new(addr, name, self.robot.clone());
        c.token = self.token.value()?;
        c.udp = self.udp;
        Ok(c)
    }
}

/// The link's shared secret, for servers and clients alike. Best from the environment or a
/// file: a command line is visible to every user of the machine (`ps`).
#[derive(Args, Debug, Clone)]
pub struct Token {
    /// The token (a server needs one to bind anything but loopback; at least 16 characters).
    #[arg(long, env = "FACEPILOT_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Read the token from this file (its first line), instead of --token / FACEPILOT_TOKEN.
    #[arg(long, value_name = "FILE")]
    token_file: Option<std::path::PathBuf>,
}

impl Token {
    /// The token, if one was given.
    pub fn value(&self) -> anyhow::Result<Option<String>> {
        use anyhow::Context;
        if let Some(path) = &self.token_file {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading the token from {}", path.display()))?;
            let token = text.lines().next().unwrap_or("").trim().to_string();
            anyhow::ensure!(!token.is_empty(), "{}: no token on its first line", path.display());
            return Ok(Some(token));
        }
        Ok(self.token.clone().filter(|t| !t.is_empty()))
    }
}

/// A client name no other process uses: `facepilot-<host>-<pid>`.
pub fn default_client_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "host".into());
    format!("facepilot-{host}-{}", std::process::id())
}

/// The bindings profile a session uses: `--profile` when given, else the model folder's own
/// `profile.toml` (an enrollment writes one), else DESIGN §2's default.
pub fn profile_for(explicit: Option<&std::path::Path>, model: &std::path::Path) -> anyhow::Result<Profile> {
    use anyhow::Context;
    let own = model.join("profile.toml");
    match explicit {
        Some(p) => Profile::load(p).with_context(|| format!("loading {}", p.display())),
        None if own.is_file() => Profile::load(&own).with_context(|| format!("loading the model's {}", own.display())),
        None => Ok(Profile::default()),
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
