//! The demo's pilot drives the `gates` course in the simulator when every gesture it makes is
//! understood: gestures map straight to their default commands here, each taking effect 0.6 s
//! after the previous one (a gesture's length plus the recognizer's delay).

use facepilot_demo::pilot::{Phase, Pilot};
use facepilot_protocol::bindings::Profile;
use facepilot_sim::{Arena, World};

#[test]
fn the_pilot_finishes_the_course() {
    let names = vec!["r0".to_string()];
    let arena = Arena::with_course("gates").unwrap();
    let mut pilot = Pilot::new(&arena).unwrap();
    let mut world = World::new(arena, &names);
    let profile = Profile::default();
    let mut gestures = Vec::new();
    for _ in 0..200 {
        world.alive(0);
        let state = world.state(0, 0);
        match pilot.decide(&state) {
            Some(g) => {
                gestures.push(g);
                let _ = world.execute(0, profile.bindings[g]);
            }
            None if pilot.phase == Phase::Done => break,
            None => {}
        }
        // Keep the watchdog fed (the link's heartbeats do this live) while time passes.
        for _ in 0..6 {
            world.alive(0);
            world.run_for(0.1);
        }
    }
    let p = world.progress(0).unwrap();
    assert!(p.finished, "course not finished: {p:?} after {gestures:?}");
    for g in [
        "mouth_open",
        "smile",
        "blink_left",
        "blink_right",
        "raise_eyebrows",
        "puff_cheeks",
        "lip_bite",
        "wink",
        "frown",
        "head_tilt",
    ] {
        assert!(gestures.contains(&g), "{g} never used: {gestures:?}");
    }
    assert!(gestures.len() < 60, "{} gestures: {gestures:?}", gestures.len());
}
