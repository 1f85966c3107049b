//! A robot's controller: the command state machine (DESIGN §2) and the forces that realise
//! it on a differential-drive body (it can push along its heading and turn; it cannot slide).

use std::f32::consts::PI;

use facepilot_protocol::Command;

/// Linear speed per speed level, m/s.
pub const SPEEDS_MPS: [f32; 3] = [0.3, 0.6, 1.0];
/// Default turn step (DESIGN: 30°).
pub const TURN_STEP_RAD: f32 = PI / 6.0;
/// Default camera step (DESIGN: 45°).
pub const CAMERA_STEP_RAD: f32 = PI / 4.0;
/// The fastest turn a velocity command may ask for, rad/s.
pub const MAX_YAW_RATE: f32 = 2.0;

/// What the robot is asked to do with its wheels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Brake to a halt.
    Idle,
    /// Drive forward at the current speed.
    Forward,
    /// Drive backward at the current speed.
    Backward,
    /// Follow a velocity command (a ROS 2 `cmd_vel` twist): [`Controller::twist`].
    Velocity,
}

/// The command-level state of one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Controller {
    /// Motors enabled.
    pub armed: bool,
    /// `DIS` latched until `ARM`.
    pub stopped: bool,
    /// 1–3.
    pub speed_level: u8,
    /// Wheel intent.
    pub motion: Motion,
    /// Heading the robot turns to, radians.
    pub target_yaw: f32,
    /// Camera yaw relative to the body, radians in (−π, π].
    pub camera_yaw: f32,
    /// Turn step, radians.
    pub turn_step: f32,
    /// The velocity command in force under [`Motion::Velocity`]: forward m/s, yaw rate rad/s
    /// (counter-clockwise positive, REP 103).
    pub twist: (f32, f32),
    /// The last command executed.
    pub last_command: Option<Command>,
}

/// What a command asks of the world beyond the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Nothing more.
    None,
    /// Pick the nearest object in reach.
    Pick,
    /// Drop the held object.
    Drop,
}

impl Controller {
    /// A disarmed robot at speed level 1 facing `yaw`.
    pub fn new(yaw: f32) -> Self {
        Self {
            armed: false,
            stopped: false,
            speed_level: 1,
            motion: Motion::Idle,
            target_yaw: yaw,
            camera_yaw: 0.0,
            turn_step: TURN_STEP_RAD,
            twist: (0.0, 0.0),
            last_command: None,
        }
    }

    /// Applies a command, or says why it cannot be applied now.
    pub fn apply(&mut self, c: Command, current_yaw: f32) -> Result<Effect, String> {
        let needs_arm = !matches!(c, Command::Arm | Command::Disarm | Command::Stop | Command::RotateCamera);
        if needs_arm && !self.armed {
            return Err(if self.stopped {
                format!("{c} refused: stopped (DIS latched); send ARM first")
            } else {
                format!("{c} refused: motors disarmed; send ARM first")
            });
        }
        let effect = match c {
            Command::Forward => {
                self.motion = Motion::Forward;
                Effect::None
            }
            Command::Backward => {
                self.motion = Motion::Backward;
                Effect::None
            }
            Command::Stop => {
                self.motion = Motion::Idle;
                self.target_yaw = current_yaw;
                Effect::None
            }
            Command::IncreaseSpeed => {
                self.speed_level = self.speed_level % 3 + 1;
                Effect::None
            }
            Command::TurnLeft | Command::TurnRight => {
                if self.motion == Motion::Velocity && self.twist.1 != 0.0 {
                    // The newest command wins over a turning twist: hold a heading from here.
                    self.twist.1 = 0.0;
                    self.target_yaw = current_yaw;
                }
                let step = if c == Command::TurnLeft { self.turn_step } else { -self.turn_step };
                self.target_yaw = wrap(self.target_yaw + step);
                Effect::None
            }
            Command::Arm => {
                self.armed = true;
                self.stopped = false;
                Effect::None
            }
            Command::Disarm => {
                self.armed = false;
                self.stopped = true;
                self.motion = Motion::Idle;
                self.target_yaw = current_yaw;
                Effect::None
            }
            Command::Pick => Effect::Pick,
            Command::Drop => Effect::Drop,
            Command::RotateCamera => {
                self.camera_yaw = wrap(self.camera_yaw + CAMERA_STEP_RAD);
                Effect::None
            }
        };
        self.last_command = Some(c);
        Ok(effect)
    }

    /// Applies a velocity command (forward m/s, yaw rate rad/s), clamped to what the robot can
    /// do; `settle_yaw` is the heading the body would come to rest at if its turning stopped
    /// now (so a timed turn keeps its momentum, as a robot under `cmd_vel` does). A zero twist
    /// halts like `STOP` and is always obeyed; motion needs `ARM`, as for the discrete
    /// commands. Without a yaw rate the heading is held, so `LT`/`RT` still turn it. The
    /// state's `last_command` names the twist in our vocabulary (FWD/BWD by the forward
    /// speed's sign, LT/RT for a turn on the spot, STOP for zero).
    pub fn apply_twist(&mut self, linear: f32, angular: f32, settle_yaw: f32) -> Result<(), String> {
        let (linear, angular) = (finite_or_zero(linear), finite_or_zero(angular));
        let zero = linear == 0.0 && angular == 0.0;
        if !zero && !self.armed {
            return Err(if self.stopped {
                "cmd_vel ignored: stopped (DIS latched); send ARM first".into()
            } else {
                "cmd_vel ignored: motors disarmed; send ARM first".into()
            });
        }
        let top = SPEEDS_MPS[SPEEDS_MPS.len() - 1];
        self.twist = (linear.clamp(-top, top), angular.clamp(-MAX_YAW_RATE, MAX_YAW_RATE));
        self.motion = if zero { Motion::Idle } else { Motion::Velocity };
        self.target_yaw = wrap(settle_yaw);
        self.last_command = Some(match (linear, angular) {
            (l, _) if l > 0.0 => Command::Forward,
            (l, _) if l < 0.0 => Command::Backward,
            (_, a) if a > 0.0 => Command::TurnLeft,
            (_, a) if a < 0.0 => Command::TurnRight,
            _ => Command::Stop,
        });
        Ok(())
    }

    /// The yaw rate it wants under a velocity command that turns, rad/s (`None`: it holds a
    /// heading).
    pub fn target_rate(&self) -> Option<f32> {
        (self.armed && self.motion == Motion::Velocity && self.twist.1 != 0.0).then_some(self.twist.1)
    }

    /// The forward speed it wants, m/s (negative backwards).
    pub fn target_speed(&self) -> f32 {
        let v = SPEEDS_MPS[(self.speed_level.clamp(1, 3) - 1) as usize];
        match (self.armed, self.motion) {
            (true, Motion::Forward) => v,
            (true, Motion::Backward) => -v,
            (true, Motion::Velocity) => self.twist.0,
            _ => 0.0,
        }
    }
}

fn finite_or_zero(x: f32) -> f32 {
    if x.is_finite() { x } else { 0.0 }
}

/// Wraps an angle into (−π, π].
pub fn wrap(a: f32) -> f32 {
    let mut a = (a + PI).rem_euclid(2.0 * PI) - PI;
    if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disarm_latches_until_arm() {
        let mut c = Controller::new(0.0);
        assert!(c.apply(Command::Forward, 0.0).is_err());
        c.apply(Command::Arm, 0.0).unwrap();
        c.apply(Command::Forward, 0.0).unwrap();
        assert!(c.target_speed() > 0.0);
        c.apply(Command::Disarm, 0.0).unwrap();
        assert_eq!(c.target_speed(), 0.0);
        let e = c.apply(Command::Forward, 0.0).unwrap_err();
        assert!(e.contains("DIS latched"), "{e}");
        c.apply(Command::Stop, 0.0).unwrap(); // STOP does not clear it
        assert!(c.stopped);
        c.apply(Command::Arm, 0.0).unwrap();
        assert!(!c.stopped);
    }

    #[test]
    fn speed_wraps_and_turns_step() {
        let mut c = Controller::new(0.0);
        c.apply(Command::Arm, 0.0).unwrap();
        for want in [2, 3, 1] {
            c.apply(Command::IncreaseSpeed, 0.0).unwrap();
            assert_eq!(c.speed_level, want);
        }
        c.apply(Command::TurnLeft, 0.0).unwrap();
        assert!((c.target_yaw - TURN_STEP_RAD).abs() < 1e-6);
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-5);
    }
}
