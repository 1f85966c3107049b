//! The simulated world: rapier3d rigid bodies for the floor, walls, obstacles, objects and
//! robots, stepped at a fixed 120 Hz. Robots are driven by forces, so they have inertia and
//! stop at walls; a gripper carries the nearest object in reach.

use facepilot_protocol::message::CourseProgress;
use facepilot_protocol::{Command, Pose, RobotState};
use rapier3d::prelude::*;
use serde::Serialize;

use crate::arena::Arena;
use crate::course::LapTimer;
use crate::robot::{Controller, Effect, Motion, wrap};

/// Physics steps per second.
pub const STEP_HZ: f64 = 120.0;
/// A robot halts after this long with no command or heartbeat (DESIGN: 500 ms).
pub const WATCHDOG_S: f64 = 0.5;
/// Robot body half extents (length, width, height), metres.
pub const ROBOT_HALF: [f32; 3] = [0.2, 0.15, 0.075];
/// Robot mass, kg.
pub const ROBOT_MASS: f32 = 4.0;
/// The gripper reaches objects this far beyond the robot's front, metres.
pub const REACH_M: f32 = 0.45;

// Drive gains: speed tracking (1/s), sideways grip (1/s), acceleration limit (m/s²),
// heading stiffness (1/s²) and damping (1/s), angular acceleration limit (rad/s²).
const K_SPEED: f32 = 8.0;
const K_GRIP: f32 = 40.0;
const MAX_ACCEL: f32 = 3.0;
const K_YAW: f32 = 40.0;
const D_YAW: f32 = 12.0;
const MAX_ANG_ACCEL: f32 = 25.0;

struct RobotBody {
    name: String,
    body: RigidBodyHandle,
    ctl: Controller,
    holding: Option<usize>,
    /// Step count at the last command or heartbeat.
    last_alive_step: u64,
    /// The watchdog halted it during the current silence (it fires once per silence).
    watchdog_tripped: bool,
    lap: Option<LapTimer>,
}

struct ObjectBody {
    name: String,
    body: RigidBodyHandle,
    half: f32,
    held_by: Option<usize>,
}

/// Where everything is, for views and tests.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    /// Simulated seconds since start.
    pub time_s: f64,
    /// Each robot's state (`t_us` is the caller's clock).
    pub robots: Vec<RobotState>,
    /// Each object: name, position (x, y, z), held.
    pub objects: Vec<ObjectState>,
    /// Each robot's lap clock, seconds (`None`: no course, or not started).
    pub lap_clock_s: Vec<Option<f64>>,
    /// Each robot's velocity in its own frame: forward m/s, yaw rate rad/s (odometry's twist).
    pub velocities: Vec<(f32, f32)>,
}

/// One object's place.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectState {
    /// Name.
    pub name: String,
    /// Centre, metres.
    pub position: [f32; 3],
    /// Cube half size.
    pub half: f32,
    /// Held by a robot.
    pub held: bool,
}

/// The arena with its robots.
pub struct World {
    physics: PhysicsWorld,
    /// The static layout.
    pub arena: Arena,
    robots: Vec<RobotBody>,
    objects: Vec<ObjectBody>,
    steps: u64,
    /// Watchdog halts so far.
    pub watchdog_stops: u64,
}

fn yaw_of(body: &RigidBody) -> f32 {
    let x = *body.rotation() * Vector::X;
    x.y.atan2(x.x)
}

impl World {
    /// Builds the arena and places `robots` at their start poses.
    pub fn new(arena: Arena, robots: &[String]) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -9.81);
        physics.integration_parameters.dt = (1.0 / STEP_HZ) as f32;
        let fixed = physics.insert_body(RigidBodyBuilder::fixed());
        let h = arena.half;
        physics.insert_collider(
            ColliderBuilder::cuboid(h + 1.0, h + 1.0, 0.1).translation(Vector::new(0.0, 0.0, -0.1)).friction(0.6),
            Some(fixed),
        );
        for (x, y, hx, hy) in [
            (h + 0.1, 0.0, 0.1, h + 0.2),
            (-h - 0.1, 0.0, 0.1, h + 0.2),
            (0.0, h + 0.1, h, 0.1),
            (0.0, -h - 0.1, h, 0.1),
        ] {
            physics.insert_collider(
                ColliderBuilder::cuboid(hx, hy, 0.25).translation(Vector::new(x, y, 0.25)),
                Some(fixed),
            );
        }
        for b in &arena.obstacles {
            let half_z = b.height / 2.0;
            physics.insert_collider(
                ColliderBuilder::cuboid(b.hx, b.hy, half_z).translation(Vector::new(b.x, b.y, half_z)),
                Some(fixed),
            );
        }
        let objects = arena
            .objects
            .iter()
            .map(|o| {
                let (body, _) = physics.insert(
                    RigidBodyBuilder::dynamic().translation(Vector::new(o.x, o.y, o.half)).linear_damping(0.5),
                    ColliderBuilder::cuboid(o.half, o.half, o.half).density(200.0).friction(0.6),
                );
                ObjectBody { name: o.name.clone(), body, half: o.half, held_by: None }
            })
            .collect();
        let [hx, hy, hz] = ROBOT_HALF;
        let robots = robots
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let (x, y, yaw) = arena.start_pose(i);
                let volume = 8.0 * hx * hy * hz;
                let (body, _) = physics.insert(
                    RigidBodyBuilder::dynamic()
                        .translation(Vector::new(x, y, hz + 0.005))
                        .rotation(Vector::new(0.0, 0.0, yaw))
                        .enabled_rotations(false, false, true)
                        .can_sleep(false),
                    // Frictionless: the drive forces below are the wheels' grip.
                    ColliderBuilder::cuboid(hx, hy, hz)
                        .density(ROBOT_MASS / volume)
                        .friction(0.0)
                        .friction_combine_rule(CoefficientCombineRule::Min),
                );
                RobotBody {
                    name: name.clone(),
                    body,
                    ctl: Controller::new(yaw),
                    holding: None,
                    last_alive_step: 0,
                    watchdog_tripped: false,
                    lap: arena.course.as_ref().map(|c| LapTimer::new(c.clone(), (x, y))),
                }
            })
            .collect();
        Self { physics, arena, robots, objects, steps: 0, watchdog_stops: 0 }
    }

    /// Simulated seconds since start.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 / STEP_HZ
    }

    /// Number of robots.
    pub fn robot_count(&self) -> usize {
        self.robots.len()
    }

    /// Robot names.
    pub fn robot_names(&self) -> Vec<String> {
        self.robots.iter().map(|r| r.name.clone()).collect()
    }

    /// A client showed life for robot `i`: resets its watchdog.
    pub fn alive(&mut self, i: usize) {
        self.alive_since(i, std::time::Duration::ZERO);
    }

    /// A client showed life for robot `i`, its control loop last running `idle` ago: the
    /// watchdog counts from then, so a loop that stalled halts the robot 500 ms after its last
    /// frame however many heartbeats its socket still sends.
    pub fn alive_since(&mut self, i: usize, idle: std::time::Duration) {
        // Rounded up: the loop went silent at least this many steps ago.
        let idle_steps = (idle.as_secs_f64() * STEP_HZ).ceil() as u64;
        let at = self.steps.saturating_sub(idle_steps);
        if let Some(r) = self.robots.get_mut(i)
            && at > r.last_alive_step
        {
            r.last_alive_step = at;
            r.watchdog_tripped = false;
        }
    }

    /// Applies a command to robot `i` (also feeds its watchdog).
    pub fn execute(&mut self, i: usize, c: Command) -> Result<(), String> {
        let (r, yaw) = self.commanded(i)?;
        match r.ctl.apply(c, yaw)? {
            Effect::None => Ok(()),
            Effect::Pick => self.pick(i),
            Effect::Drop => self.drop_held(i),
        }
    }

    /// Applies a velocity command to robot `i` (forward m/s, yaw rate rad/s; a ROS 2 twist),
    /// or says why not. Feeds its watchdog like any command.
    pub fn drive(&mut self, i: usize, linear: f32, angular: f32) -> Result<(), String> {
        let w = self.robots.get(i).map_or(0.0, |r| self.physics.bodies[r.body].angvel().z);
        let (r, yaw) = self.commanded(i)?;
        // Under rate control the turn rate decays at the damping rate: it still covers w / D.
        let zero = linear == 0.0 && angular == 0.0;
        let settle = match r.ctl.target_rate() {
            Some(_) => yaw + w / D_YAW,
            // A halt repeated (a teleop sends several): the first one's heading stands.
            None if zero && r.ctl.motion == Motion::Idle && r.ctl.last_command == Some(Command::Stop) => {
                r.ctl.target_yaw
            }
            None if zero => yaw, // a halt, like STOP: no turn goes on
            None => r.ctl.target_yaw,
        };
        r.ctl.apply_twist(linear, angular, settle)
    }

    /// Robot `i`, its watchdog fed (a command came), and its heading now.
    fn commanded(&mut self, i: usize) -> Result<(&mut RobotBody, f32), String> {
        let now = self.steps;
        let r = self.robots.get_mut(i).ok_or_else(|| format!("no robot {i}"))?;
        r.last_alive_step = now;
        r.watchdog_tripped = false;
        let yaw = yaw_of(&self.physics.bodies[r.body]);
        Ok((r, yaw))
    }

    fn front(&self, i: usize, ahead: f32) -> (Vector, f32) {
        let b = &self.physics.bodies[self.robots[i].body];
        let yaw = yaw_of(b);
        let t = b.translation();
        (Vector::new(t.x + yaw.cos() * ahead, t.y + yaw.sin() * ahead, 0.0), yaw)
    }

    fn pick(&mut self, i: usize) -> Result<(), String> {
        if self.robots[i].holding.is_some() {
            return Err("PCK refused: already holding an object".into());
        }
        let (front, yaw) = self.front(i, ROBOT_HALF[0]);
        let heading = Vector::new(yaw.cos(), yaw.sin(), 0.0);
        let best = self
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| o.held_by.is_none())
            .filter_map(|(k, o)| {
                let p = self.physics.bodies[o.body].translation();
                let d = Vector::new(p.x - front.x, p.y - front.y, 0.0);
                let dist = d.length() - o.half;
                // In front (within ±60°) and within reach.
                (dist <= REACH_M && d.normalize_or_zero().dot(heading) > 0.5).then_some((k, dist))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((k, _)) = best else {
            return Err(format!("PCK refused: nothing within {REACH_M} m in front"));
        };
        self.objects[k].held_by = Some(i);
        self.robots[i].holding = Some(k);
        self.physics.bodies[self.objects[k].body].set_body_type(RigidBodyType::KinematicPositionBased, true);
        Ok(())
    }

    fn drop_held(&mut self, i: usize) -> Result<(), String> {
        let Some(k) = self.robots[i].holding.take() else {
            return Err("DRP refused: not holding anything".into());
        };
        let half = self.objects[k].half;
        let (front, _) = self.front(i, ROBOT_HALF[0] + half + 0.05);
        self.objects[k].held_by = None;
        let b = &mut self.physics.bodies[self.objects[k].body];
        b.set_body_type(RigidBodyType::Dynamic, true);
        b.set_translation(Vector::new(front.x, front.y, half + 0.01), true);
        b.set_linvel(Vector::ZERO, true);
        Ok(())
    }

    /// One fixed physics step: watchdogs, drive forces, carried objects, the solver, laps.
    pub fn step(&mut self) {
        let now = self.time_s();
        let watchdog_steps = (WATCHDOG_S * STEP_HZ).round() as u64;
        for i in 0..self.robots.len() {
            let yaw = yaw_of(&self.physics.bodies[self.robots[i].body]);
            let r = &mut self.robots[i];
            let turning = match r.ctl.target_rate() {
                Some(rate) => rate != 0.0,
                None => r.ctl.armed && wrap(r.ctl.target_yaw - yaw).abs() > 0.02,
            };
            let moving = r.ctl.target_speed() != 0.0 || turning;
            // Counted in whole steps, so the halt lands exactly on the 500 ms step.
            if moving && !r.watchdog_tripped && self.steps - r.last_alive_step >= watchdog_steps {
                let _ = r.ctl.apply(Command::Stop, yaw);
                r.watchdog_tripped = true;
                self.watchdog_stops += 1;
            }
            let b = &mut self.physics.bodies[r.body];
            let heading = Vector::new(yaw.cos(), yaw.sin(), 0.0);
            let left = Vector::new(-yaw.sin(), yaw.cos(), 0.0);
            let v = b.linvel();
            let (v_fwd, v_lat) = (v.dot(heading), v.dot(left));
            let m = ROBOT_MASS;
            let f_fwd = (m * K_SPEED * (r.ctl.target_speed() - v_fwd)).clamp(-m * MAX_ACCEL, m * MAX_ACCEL);
            let f_lat = (-m * K_GRIP * v_lat).clamp(-m * 4.0 * MAX_ACCEL, m * 4.0 * MAX_ACCEL);
            let [hx, hy, _] = ROBOT_HALF;
            let inertia = m * (hx * hx + hy * hy) / 3.0;
            let w = b.angvel().z;
            let alpha = match r.ctl.target_rate() {
                // A velocity command: track the yaw rate, and hold the heading it ends on.
                Some(rate) => {
                    r.ctl.target_yaw = yaw;
                    D_YAW * (rate - w)
                }
                None => {
                    let target = if r.ctl.armed { r.ctl.target_yaw } else { yaw };
                    K_YAW * wrap(target - yaw) - D_YAW * w
                }
            }
            .clamp(-MAX_ANG_ACCEL, MAX_ANG_ACCEL);
            b.reset_forces(true);
            b.reset_torques(true);
            b.add_force(heading * f_fwd + left * f_lat, true);
            b.add_torque(Vector::new(0.0, 0.0, inertia * alpha), true);
            if let Some(lap) = &mut r.lap {
                lap.observe_motion(now, r.ctl.target_speed() != 0.0);
            }
        }
        for i in 0..self.robots.len() {
            if let Some(k) = self.robots[i].holding {
                let half = self.objects[k].half;
                let (p, _) = self.front(i, ROBOT_HALF[0] + half + 0.06);
                let body = self.objects[k].body;
                self.physics.bodies[body].set_next_kinematic_translation(Vector::new(p.x, p.y, 0.25));
            }
        }
        self.physics.step();
        self.steps += 1;
        let now = self.time_s();
        let parcel_at = |world: &World, name: &str| {
            world.objects.iter().find(|o| o.name == name).map(|o| {
                let p = world.physics.bodies[o.body].translation();
                ((p.x, p.y), o.held_by.is_some())
            })
        };
        for i in 0..self.robots.len() {
            let t = self.physics.bodies[self.robots[i].body].translation();
            let parcel = self.robots[i].lap.as_ref().and_then(|l| parcel_at(self, &l.course.parcel));
            if let Some(lap) = &mut self.robots[i].lap {
                lap.observe_position(now, (t.x, t.y), parcel);
            }
        }
    }

    /// Steps for `seconds` of simulated time.
    pub fn run_for(&mut self, seconds: f64) {
        let n = (seconds * STEP_HZ).round() as u64;
        for _ in 0..n {
            self.step();
        }
    }

    /// Robot `i`'s state, stamped `t_us`.
    pub fn state(&self, i: usize, t_us: u64) -> RobotState {
        let r = &self.robots[i];
        let b = &self.physics.bodies[r.body];
        let t = b.translation();
        RobotState {
            robot: r.name.clone(),
            pose: Pose { x: t.x, y: t.y, yaw: yaw_of(b) },
            speed_level: r.ctl.speed_level,
            armed: r.ctl.armed,
            stopped: r.ctl.stopped,
            holding: r.holding.map(|k| self.objects[k].name.clone()),
            camera_yaw: r.ctl.camera_yaw,
            t_us,
            last_command: r.ctl.last_command,
            course: r.lap.as_ref().map(LapTimer::progress),
        }
    }

    /// Every robot's state.
    pub fn states(&self, t_us: u64) -> Vec<RobotState> {
        (0..self.robots.len()).map(|i| self.state(i, t_us)).collect()
    }

    /// Robot `i`'s forward speed, m/s.
    pub fn speed(&self, i: usize) -> f32 {
        let b = &self.physics.bodies[self.robots[i].body];
        let yaw = yaw_of(b);
        b.linvel().dot(Vector::new(yaw.cos(), yaw.sin(), 0.0))
    }

    /// Robot `i`'s course progress.
    pub fn progress(&self, i: usize) -> Option<CourseProgress> {
        self.robots[i].lap.as_ref().map(LapTimer::progress)
    }

    /// Everything, for a view.
    pub fn snapshot(&self, t_us: u64) -> Snapshot {
        Snapshot {
            time_s: self.time_s(),
            robots: self.states(t_us),
            objects: self
                .objects
                .iter()
                .map(|o| {
                    let p = self.physics.bodies[o.body].translation();
                    ObjectState {
                        name: o.name.clone(),
                        position: [p.x, p.y, p.z],
                        half: o.half,
                        held: o.held_by.is_some(),
                    }
                })
                .collect(),
            lap_clock_s: self.robots.iter().map(|r| r.lap.as_ref().and_then(|l| l.elapsed_s(self.time_s()))).collect(),
            velocities: (0..self.robots.len())
                .map(|i| (self.speed(i), self.physics.bodies[self.robots[i].body].angvel().z))
                .collect(),
        }
    }
}
