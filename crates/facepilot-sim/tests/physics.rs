//! The world on its own, stepped headless: inertia, walls, gripper, watchdog, course.

use facepilot_protocol::Command;
use facepilot_sim::world::{ROBOT_HALF, STEP_HZ, WATCHDOG_S};
use facepilot_sim::{Arena, World};

fn one_robot(arena: Arena) -> World {
    World::new(arena, &["r0".to_string()])
}

/// Keeps the watchdog fed, as a connected client's heartbeats would.
fn run_alive(w: &mut World, seconds: f64) {
    let steps = (seconds * STEP_HZ) as usize;
    for s in 0..steps {
        if s % 12 == 0 {
            w.alive(0);
        }
        w.step();
    }
}

#[test]
fn driving_into_a_wall_stops_at_the_wall() {
    let mut arena = Arena::standard();
    arena.objects.clear(); // the parcel lies on the robot's path
    let mut w = one_robot(arena);
    w.execute(0, Command::Arm).unwrap();
    w.execute(0, Command::IncreaseSpeed).unwrap();
    w.execute(0, Command::IncreaseSpeed).unwrap(); // level 3, 1 m/s
    w.execute(0, Command::Forward).unwrap();
    run_alive(&mut w, 12.0);
    let s = w.state(0, 0);
    let wall = w.arena.half - ROBOT_HALF[0];
    assert!(s.pose.x <= wall + 0.02, "went through the wall: x = {}", s.pose.x);
    assert!(s.pose.x >= wall - 0.05, "did not reach the wall: x = {}", s.pose.x);
    assert!(w.speed(0).abs() < 0.05, "still moving at the wall: {}", w.speed(0));
}

#[test]
fn it_has_inertia_it_accelerates_and_coasts_to_a_halt() {
    let mut w = one_robot(Arena::standard());
    w.execute(0, Command::Arm).unwrap();
    w.execute(0, Command::Forward).unwrap();
    w.step();
    let early = w.speed(0);
    assert!(early > 0.0 && early < 0.1, "no inertia: {early} m/s after one step");
    run_alive(&mut w, 1.0);
    assert!((w.speed(0) - 0.3).abs() < 0.03, "level 1 is 0.3 m/s, got {}", w.speed(0));
    w.execute(0, Command::Stop).unwrap();
    w.step();
    assert!(w.speed(0) > 0.2, "stopped instantly");
    run_alive(&mut w, 1.0);
    assert!(w.speed(0).abs() < 0.01);
}

#[test]
fn turns_by_the_turn_step() {
    let mut w = one_robot(Arena::standard());
    w.execute(0, Command::Arm).unwrap();
    w.execute(0, Command::TurnLeft).unwrap();
    run_alive(&mut w, 1.5);
    let yaw = w.state(0, 0).pose.yaw;
    assert!((yaw - 30f32.to_radians()).abs() < 0.02, "yaw {yaw}");
    w.execute(0, Command::TurnRight).unwrap();
    w.execute(0, Command::TurnRight).unwrap();
    run_alive(&mut w, 1.5);
    assert!((w.state(0, 0).pose.yaw + 30f32.to_radians()).abs() < 0.02);
}

#[test]
fn pick_then_drop_moves_the_object() {
    let mut arena = Arena::standard();
    arena.objects[0].x = -3.0; // parcel 0.5 m ahead of robot 0's start (-3.5, -1)
    arena.objects[0].y = -1.0;
    let mut w = one_robot(arena);
    assert!(w.execute(0, Command::Pick).is_err(), "picking while disarmed");
    w.execute(0, Command::Arm).unwrap();
    w.execute(0, Command::Pick).unwrap();
    assert_eq!(w.state(0, 0).holding.as_deref(), Some("parcel"));
    let before = w.snapshot(0).objects[0].position;
    w.execute(0, Command::Forward).unwrap();
    run_alive(&mut w, 3.0);
    w.execute(0, Command::Stop).unwrap();
    run_alive(&mut w, 1.0);
    w.execute(0, Command::Drop).unwrap();
    run_alive(&mut w, 1.0);
    let after = &w.snapshot(0).objects[0];
    assert!(!after.held);
    assert!(after.position[0] - before[0] > 0.7, "parcel moved {:?} → {:?}", before, after.position);
    assert!(after.position[2] < 0.1, "parcel is back on the floor: {:?}", after.position);
    assert!(w.execute(0, Command::Drop).is_err(), "dropping nothing");
}

#[test]
fn nothing_in_reach_is_refused() {
    let mut w = one_robot(Arena::standard());
    w.execute(0, Command::Arm).unwrap();
    let e = w.execute(0, Command::Pick).unwrap_err();
    assert!(e.contains("nothing within"), "{e}");
}

#[test]
fn silence_stops_a_driving_robot_within_the_watchdog_time() {
    let mut w = one_robot(Arena::standard());
    w.execute(0, Command::Arm).unwrap();
    w.execute(0, Command::Forward).unwrap();
    let last_command = w.time_s();
    let mut stopped_at = None;
    for _ in 0..(2.0 * STEP_HZ) as usize {
        w.step();
        if stopped_at.is_none() && w.state(0, 0).last_command == Some(Command::Stop) {
            stopped_at = Some(w.time_s());
        }
    }
    let t = stopped_at.expect("the watchdog never stopped the robot");
    assert!(t - last_command <= WATCHDOG_S + 1.0 / STEP_HZ + 1e-9, "stopped after {} s", t - last_command);
    assert!(t - last_command >= WATCHDOG_S - 1e-9, "stopped early, after {} s", t - last_command);
    assert!(w.speed(0).abs() < 0.01);
    assert_eq!(w.watchdog_stops, 1);
}

#[test]
fn dis_stays_latched_until_arm() {
    let mut w = one_robot(Arena::standard());
    w.execute(0, Command::Arm).unwrap();
    w.execute(0, Command::Disarm).unwrap();
    for c in [Command::Forward, Command::TurnLeft, Command::Pick] {
        assert!(w.execute(0, c).unwrap_err().contains("DIS latched"));
    }
    assert!(w.state(0, 0).stopped);
    w.execute(0, Command::Arm).unwrap();
    assert!(!w.state(0, 0).stopped);
    w.execute(0, Command::Forward).unwrap();
}

#[test]
fn a_scripted_lap_of_the_course_is_timed() {
    let mut w = one_robot(Arena::with_course("gates").unwrap());
    let cmd = |w: &mut World, c: Command, then_s: f64| {
        w.execute(0, c).unwrap_or_else(|e| panic!("{c}: {e}"));
        run_alive(w, then_s);
    };
    // Through both gates to the parcel at (2.5, -1): 5.5 m from (-3.5, -1), stop short.
    cmd(&mut w, Command::Arm, 0.0);
    cmd(&mut w, Command::IncreaseSpeed, 0.0);
    cmd(&mut w, Command::IncreaseSpeed, 0.0);
    cmd(&mut w, Command::Forward, 5.4);
    cmd(&mut w, Command::Stop, 1.0);
    let s = w.state(0, 0);
    assert_eq!(s.course.as_ref().unwrap().gates_passed, 2, "{s:?}");
    cmd(&mut w, Command::Pick, 0.0);
    // Five right turns (−150°), then straight to the zone at (−1.5, −3).
    for _ in 0..5 {
        cmd(&mut w, Command::TurnRight, 0.0);
    }
    run_alive(&mut w, 2.0);
    let here = w.state(0, 0).pose;
    let (zx, zy) = (-1.5f32, -3.0f32);
    let dist = ((zx - here.x).powi(2) + (zy - here.y).powi(2)).sqrt();
    cmd(&mut w, Command::Forward, (dist as f64 - 0.5) / 1.0);
    cmd(&mut w, Command::Stop, 1.0);
    cmd(&mut w, Command::Drop, 1.0);
    let p = w.progress(0).unwrap();
    assert!(p.delivered, "{p:?} at {:?}", w.state(0, 0).pose);
    assert!(p.finished);
    let lap = p.lap_time_s.unwrap();
    assert!(lap > 5.0 && lap < 30.0, "lap {lap}");
}

#[test]
fn a_velocity_command_drives_and_turns_by_rate_times_time() {
    let mut w = one_robot(Arena::standard());
    // Motion needs ARM; a zero twist is always obeyed.
    assert!(w.drive(0, 0.5, 0.0).unwrap_err().contains("ARM"));
    w.drive(0, 0.0, 0.0).unwrap();
    w.execute(0, Command::Arm).unwrap();
    // A timed turn on the spot, as a ROS 2 teleop sends it: 1 rad/s for the turn step.
    let step = 30f32.to_radians();
    w.drive(0, 0.0, 1.0).unwrap();
    assert_eq!(w.state(0, 0).last_command, Some(Command::TurnLeft));
    run_alive(&mut w, step as f64);
    // The halt, three times 50 ms apart as a teleop sends it: the turn's momentum is kept.
    for _ in 0..3 {
        w.drive(0, 0.0, 0.0).unwrap();
        run_alive(&mut w, 0.05);
    }
    run_alive(&mut w, 1.0);
    let yaw = w.state(0, 0).pose.yaw;
    assert!((yaw - step).abs() < 2f32.to_radians(), "turned {}° for 30°", yaw.to_degrees());
    // A discrete LT after a twist still turns it (the twist holds its heading, not overrides it).
    w.drive(0, 0.3, 0.0).unwrap();
    w.execute(0, Command::TurnLeft).unwrap();
    run_alive(&mut w, 1.5);
    let yaw2 = w.state(0, 0).pose.yaw;
    assert!((yaw2 - yaw - step).abs() < 2f32.to_radians(), "LT after a twist turned {}°", (yaw2 - yaw).to_degrees());
    assert!((w.speed(0) - 0.3).abs() < 0.03, "{}", w.speed(0));
    // Forward at 0.5 m/s, clamped to the top speed beyond it, and a halt.
    w.drive(0, 0.5, 0.0).unwrap();
    run_alive(&mut w, 1.0);
    assert!((w.speed(0) - 0.5).abs() < 0.03, "{}", w.speed(0));
    w.drive(0, 9.0, f32::NAN).unwrap();
    run_alive(&mut w, 1.0);
    assert!((w.speed(0) - 1.0).abs() < 0.03, "{}", w.speed(0));
    w.drive(0, 0.0, 0.0).unwrap();
    assert_eq!(w.state(0, 0).last_command, Some(Command::Stop));
    run_alive(&mut w, 1.0);
    assert!(w.speed(0).abs() < 0.01);
    // Silence while moving: the watchdog halts it.
    w.drive(0, -0.3, 0.0).unwrap();
    for _ in 0..(STEP_HZ as usize) {
        w.step();
    }
    assert!(w.speed(0).abs() < 0.01, "drove on without commands: {}", w.speed(0));
    assert_eq!(w.watchdog_stops, 1);
}
