//! The ROS 2 flags of `control` and `sim` (`--ros2`, Zenoh endpoints, namespaces, key
//! layout). Built with `--features ros2`; without it, `--ros2` says how to get it.

use clap::Args;

/// `--ros2` and how to join Zenoh.
#[derive(Args, Debug, Clone, Default)]
pub struct Ros2Args {
    /// Speak ROS 2 over Zenoh instead of our own link (`control`: publish cmd_vel and
    /// facepilot/command; `sim`: be a ROS 2 robot). See docs/ros2.md.
    #[arg(long)]
    pub ros2: bool,
    #[cfg(feature = "ros2")]
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Joining the Zenoh network.
#[cfg(feature = "ros2")]
#[derive(Args, Debug, Clone, Default)]
pub struct ZenohArgs {
    /// Connect to a Zenoh router or peer (repeatable), e.g. tcp/HOST:7447 or tls/HOST:7447
    /// (control's default: tcp/localhost:7447, where rmw_zenohd or `sim --ros2` listens).
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT", requires = "ros2")]
    pub zenoh_connect: Vec<String>,
    /// Listen for Zenoh peers here (repeatable); sim's default: tcp/127.0.0.1:7447, as a router.
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT", requires = "ros2")]
    pub zenoh_listen: Vec<String>,
    /// A Zenoh configuration file (JSON5) underneath: TLS certificates, user and password,
    /// access control (docs/ros2.md has one for two machines).
    #[arg(long = "zenoh-config", value_name = "FILE", requires = "ros2")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Allow plain TCP, or no user and password, off loopback (a network you trust).
    #[arg(long = "zenoh-insecure", requires = "ros2")]
    pub zenoh_insecure: bool,
    /// Key layout: rmw (ROS 2 nodes on rmw_zenoh, as of Jazzy) or bridge (zenoh-bridge-ros2dds,
    /// for robots on DDS).
    #[arg(long = "ros2-keys", default_value = "rmw", value_parser = ["rmw", "bridge"], requires = "ros2")]
    pub zenoh_keys: String,
    /// The ROS domain (rmw keys).
    #[arg(long = "ros-domain-id", env = "ROS_DOMAIN_ID", default_value_t = 0)]
    pub zenoh_domain: u32,
}

#[cfg(feature = "ros2")]
impl ZenohArgs {
    /// The key layout.
    pub fn keys(&self) -> facepilot_ros2::KeyStyle {
        match self.zenoh_keys.as_str() {
            "bridge" => facepilot_ros2::KeyStyle::Bridge,
            _ => facepilot_ros2::KeyStyle::Rmw { domain: self.zenoh_domain },
        }
    }

    /// The session options; `fallback` (connect, listen) is used where neither the flags nor
    /// the configuration file name endpoints.
    pub fn options(&self, fallback: (&str, &str), mode: facepilot_ros2::Mode) -> facepilot_ros2::ZenohOptions {
        let one = |e: &str| if e.is_empty() { vec![] } else { vec![e.to_string()] };
        facepilot_ros2::ZenohOptions {
            mode,
            connect: self.zenoh_connect.clone(),
            listen: self.zenoh_listen.clone(),
            config_file: self.zenoh_config.clone(),
            insecure: self.zenoh_insecure,
            fallback_connect: one(fallback.0),
            fallback_listen: one(fallback.1),
        }
    }
}

impl Ros2Args {
    /// Refuses `--ros2` in a build without the feature, saying how to build one.
    pub fn check_built(&self) -> anyhow::Result<()> {
        check_built(self.ros2)
    }
}

/// Refuses `--ros2` (`asked`) in a build without the feature, saying how to build one.
pub fn check_built(asked: bool) -> anyhow::Result<()> {
    anyhow::ensure!(
        cfg!(feature = "ros2") || !asked,
        "this facepilot was built without ROS 2: cargo build --release --features ros2 (see docs/ros2.md)"
    );
    Ok(())
}
