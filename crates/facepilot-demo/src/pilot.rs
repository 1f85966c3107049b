//! The demo's synthetic pilot: a person watching the robot and choosing their next facial
//! gesture from what they see (the robot's state), to drive the `gates` course — through the
//! gates, pick the parcel, carry it to the zone, drop it, back away, stop. It retries what did
//! not work (a missed gesture, a refused pick), as a real user would.

use facepilot_protocol::command::Command;
use facepilot_protocol::message::RobotState;
use facepilot_sim::Arena;
use facepilot_sim::robot::wrap;
use facepilot_vision::live::Steer;

/// Where the pilot is in the course.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Arm, look around (camera, a turn each way), speed up, go.
    Setup,
    /// Through the gates to the parcel.
    Outbound,
    /// Stopped by the parcel: pick it.
    Pick,
    /// Turn towards the zone and drive there.
    Return,
    /// Stopped at the zone: drop it.
    Deliver,
    /// Back away and stop.
    Finish,
    /// Nothing left to do.
    Done,
}

/// Centre-to-centre distance at which to stop for the parcel (the gripper reaches ~0.75 m).
const PICK_STOP_M: f32 = 1.0;
const ZONE_STOP_M: f32 = 0.55;

/// The pilot.
#[derive(Debug, Clone)]
pub struct Pilot {
    /// Current phase.
    pub phase: Phase,
    /// Where the course's parcel starts.
    parcel: (f32, f32),
    /// The centre of the course's drop zone.
    zone: (f32, f32),
    setup: usize,
    backed: bool,
    picks: usize,
    stop_m: f32,
    /// Whether the robot drives (its last motion command was FWD or BWD, and it is armed);
    /// turns and speed changes keep it driving.
    driving: bool,
}

fn angle_to(s: &RobotState, p: (f32, f32)) -> f32 {
    wrap((p.1 - s.pose.y).atan2(p.0 - s.pose.x) - s.pose.yaw)
}

fn dist(s: &RobotState, p: (f32, f32)) -> f32 {
    ((p.0 - s.pose.x).powi(2) + (p.1 - s.pose.y).powi(2)).sqrt()
}

impl Pilot {
    /// A pilot for `arena`'s course: its parcel and drop zone, read from the simulator's layout.
    pub fn new(arena: &Arena) -> Result<Self, String> {
        let course = arena.course.as_ref().ok_or("the pilot needs a course (--course gates)")?;
        let parcel = arena
            .objects
            .iter()
            .find(|o| o.name == course.parcel)
            .ok_or_else(|| format!("the course's parcel {:?} is not in the arena", course.parcel))?;
        Ok(Self {
            phase: Phase::Setup,
            parcel: (parcel.x, parcel.y),
            zone: course.zone,
            setup: 0,
            backed: false,
            picks: 0,
            stop_m: PICK_STOP_M,
            driving: false,
        })
    }

    /// The next gesture, given the robot's latest state (`None`: wait).
    pub fn decide(&mut self, s: &RobotState) -> Option<&'static str> {
        match s.last_command {
            Some(Command::Forward | Command::Backward) => self.driving = true,
            Some(Command::Stop | Command::Disarm) => self.driving = false,
            _ => {}
        }
        self.driving &= s.armed;
        const SETUP: [&str; 6] = ["mouth_open", "head_tilt", "blink_left", "blink_right", "raise_eyebrows", "smile"];
        loop {
            match self.phase {
                Phase::Setup => {
                    if self.setup >= SETUP.len() {
                        self.phase = Phase::Outbound;
                        continue;
                    }
                    if !s.armed {
                        return Some("mouth_open");
                    }
                    let g = SETUP[self.setup];
                    self.setup += 1;
                    if g == "mouth_open" {
                        continue; // already armed
                    }
                    return Some(g);
                }
                Phase::Outbound => {
                    if !s.armed {
                        // Stopped by the parcel (or disarmed by a misread): go on from there.
                        if dist(s, self.parcel) <= self.stop_m + 0.15 {
                            self.phase = Phase::Pick;
                            continue;
                        }
                        return Some("mouth_open");
                    }
                    let d = dist(s, self.parcel);
                    if d <= self.stop_m {
                        return Some("puff_cheeks");
                    }
                    let err = angle_to(s, self.parcel);
                    if d > 1.2 && err.abs() > 0.35 {
                        return Some(if err > 0.0 { "blink_left" } else { "blink_right" });
                    }
                    // Slow down for the approach: 2 → 3 → 1 (the levels wrap).
                    if s.pose.x > 0.9 && s.speed_level != 1 {
                        return Some("raise_eyebrows");
                    }
                    if !self.driving {
                        return Some("smile");
                    }
                    return None;
                }
                Phase::Pick => {
                    if s.holding.is_some() {
                        self.phase = Phase::Return;
                        continue;
                    }
                    if !s.armed {
                        return Some("mouth_open");
                    }
                    if self.picks >= 2 {
                        // Out of reach: creep closer and stop again.
                        self.picks = 0;
                        self.stop_m = (self.stop_m - 0.2).max(0.6);
                        self.phase = Phase::Outbound;
                        continue;
                    }
                    self.picks += 1;
                    return Some("lip_bite");
                }
                Phase::Return => {
                    let d = dist(s, self.zone);
                    if d <= ZONE_STOP_M || (!s.armed && d <= ZONE_STOP_M + 0.3) {
                        if s.armed {
                            return Some("puff_cheeks");
                        }
                        self.phase = Phase::Deliver;
                        continue;
                    }
                    if !s.armed {
                        return Some("mouth_open");
                    }
                    let err = angle_to(s, self.zone);
                    if err.abs() > 0.3 {
                        return Some(if err > 0.0 { "blink_left" } else { "blink_right" });
                    }
                    // Carry the parcel slowly, so it stops over the zone.
                    if s.speed_level != 1 {
                        return Some("raise_eyebrows");
                    }
                    if !self.driving || s.last_command == Some(Command::Backward) {
                        return Some("smile");
                    }
                    return None;
                }
                Phase::Deliver => {
                    if !s.armed {
                        return Some("mouth_open");
                    }
                    if s.holding.is_some() {
                        return Some("wink");
                    }
                    self.phase = Phase::Finish;
                    continue;
                }
                Phase::Finish => {
                    if !self.backed {
                        self.backed = true;
                        return Some("frown");
                    }
                    self.phase = Phase::Done;
                    return Some("puff_cheeks");
                }
                Phase::Done => return None,
            }
        }
    }
}

impl Steer for Pilot {
    fn decide(&mut self, state: &RobotState) -> Option<&'static str> {
        Pilot::decide(self, state)
    }

    fn done(&self) -> bool {
        self.phase == Phase::Done
    }
}
