//! facepilot's sidecar topics beside the ROS 2 ones, published by our simulator only (a
//! ROS 2 robot has no such thing, and a link to one then counts commands sent, not executed):
//! - `<ns>/facepilot/applied`: each sample the robot judged, named by its publisher's GID and
//!   sequence number (rmw_zenoh's attachment), with the outcome and the robot's state then,
//!   so that a sender's commands get acks and latencies over Zenoh as over our own link;
//! - `<ns>/facepilot/state`: the robot's state at 10 Hz (what our link pushes).
//!
//! Both are `std_msgs/msg/String` holding JSON.

use facepilot_protocol::RobotState;
use serde::{Deserialize, Serialize};

/// One judged sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Applied {
    /// The publisher's GID, hex.
    pub gid: String,
    /// The sample's sequence number.
    pub seq: i64,
    /// Why it was refused (`None`: it took effect).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
    /// The robot's state once judged (`t_us`: when).
    pub state: RobotState,
}

/// Lowercase hex of a GID.
pub fn hex(gid: &[u8; 16]) -> String {
    gid.iter().map(|b| format!("{b:02x}")).collect()
}

/// The sequence number and GID of an rmw_zenoh attachment (`None` if it is not one).
pub fn parse_attachment(a: &[u8]) -> Option<(i64, [u8; 16])> {
    if a.len() != 33 || a[16] != 16 {
        return None;
    }
    let seq = i64::from_le_bytes(a[..8].try_into().ok()?);
    Some((seq, a[17..].try_into().ok()?))
}
