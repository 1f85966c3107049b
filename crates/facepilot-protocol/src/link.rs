//! What a control loop needs of whatever carries its commands to a robot: our own link
//! ([`Client`]) or another transport (ROS 2's topics, `facepilot-ros2`). The loop sends,
//! says it is alive each frame, and reads what comes back.

use crate::client::{Client, ClientEvent};
use crate::command::Command;

/// A way to command a robot.
pub trait CommandLink {
    /// Hands a command over; returns its seq. `gesture` names what fired it (and its
    /// probability), `captured_at_us` the frame it came from.
    fn send(&mut self, command: Command, gesture: Option<(&str, f32)>, captured_at_us: Option<u64>) -> u64;
    /// The control loop ran (once per frame): a link that goes quiet when the loop stalls
    /// lets the robot's own timeout halt it.
    fn mark_alive(&mut self);
    /// What came back, if anything is waiting (acks, state, link changes). A transport with
    /// no answers (pub/sub) gives `None`.
    fn try_event(&mut self) -> Option<ClientEvent>;
}

impl CommandLink for Client {
    fn send(&mut self, command: Command, gesture: Option<(&str, f32)>, captured_at_us: Option<u64>) -> u64 {
        Client::send(self, command, gesture, captured_at_us)
    }

    fn mark_alive(&mut self) {
        Client::mark_alive(self);
    }

    fn try_event(&mut self) -> Option<ClientEvent> {
        Client::try_event(self)
    }
}
