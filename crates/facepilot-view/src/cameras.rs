//! The 3D camera: behind the selected robot (follow), circling it (orbit), or over the whole
//! arena (top). Keys: Tab selects the next robot, C the next camera, arrows turn and tilt,
//! +/− (or the wheel) zoom.

use bevy::input::mouse::AccumulatedMouseScroll;
use bevy::prelude::*;

use crate::scene::{SimLatest, to_bevy};

/// How the camera moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CamMode {
    /// Behind the selected robot, turning with it.
    Follow,
    /// Circling the selected robot.
    Orbit,
    /// Looking down on the whole arena.
    Top,
}

impl CamMode {
    /// Its name on the HUD.
    pub fn name(self) -> &'static str {
        match self {
            CamMode::Follow => "follow",
            CamMode::Orbit => "orbit",
            CamMode::Top => "top",
        }
    }

    fn next(self) -> Self {
        match self {
            CamMode::Follow => CamMode::Orbit,
            CamMode::Orbit => CamMode::Top,
            CamMode::Top => CamMode::Follow,
        }
    }
}

/// The camera's settings, changed by keys.
#[derive(Resource, Debug, Clone)]
pub struct ViewCam {
    /// How it moves.
    pub mode: CamMode,
    /// Which robot it watches.
    pub selected: usize,
    /// Extra turn around the robot, radians (orbit adds to it over time).
    pub yaw: f32,
    /// Height angle above the floor, radians.
    pub pitch: f32,
    /// Distance to the robot, metres.
    pub distance: f32,
}

impl Default for ViewCam {
    fn default() -> Self {
        Self { mode: CamMode::Follow, selected: 0, yaw: 0.45, pitch: 0.55, distance: 4.2 }
    }
}

/// The 3D camera entity.
#[derive(Component)]
pub struct ArenaCamera;

/// Spawns the 3D camera and its systems' state.
pub fn spawn(commands: &mut Commands) {
    commands.spawn((
        Camera3d::default(),
        Camera { order: 0, ..default() },
        // No multisampling: four samples a pixel quarter the frame rate of software rendering.
        Msaa::Off,
        Transform::from_xyz(-6.0, 4.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y),
        ArenaCamera,
    ));
}

/// Adds the camera systems (they need the scene's [`SimLatest`]).
pub fn install(app: &mut App) {
    app.init_resource::<ViewCam>().add_systems(Update, (keys, follow).chain().after(crate::scene::place));
}

fn keys(
    input: Res<ButtonInput<KeyCode>>,
    scroll: Res<AccumulatedMouseScroll>,
    time: Res<Time>,
    latest: Res<SimLatest>,
    mut cam: ResMut<ViewCam>,
) {
    let dt = time.delta_secs();
    let n = latest.snap.robots.len().max(1);
    if input.just_pressed(KeyCode::Tab) {
        cam.selected = (cam.selected + 1) % n;
    }
    if input.just_pressed(KeyCode::KeyC) {
        cam.mode = cam.mode.next();
    }
    if input.pressed(KeyCode::ArrowLeft) {
        cam.yaw += 1.5 * dt;
    }
    if input.pressed(KeyCode::ArrowRight) {
        cam.yaw -= 1.5 * dt;
    }
    if input.pressed(KeyCode::ArrowUp) {
        cam.pitch = (cam.pitch + dt).min(1.45);
    }
    if input.pressed(KeyCode::ArrowDown) {
        cam.pitch = (cam.pitch - dt).max(0.08);
    }
    let mut zoom = -scroll.delta.y * 0.25;
    if input.pressed(KeyCode::Equal) || input.pressed(KeyCode::NumpadAdd) {
        zoom -= 3.0 * dt;
    }
    if input.pressed(KeyCode::Minus) || input.pressed(KeyCode::NumpadSubtract) {
        zoom += 3.0 * dt;
    }
    cam.distance = (cam.distance * (1.0 + zoom)).clamp(0.8, 20.0);
    if cam.mode == CamMode::Orbit {
        cam.yaw += 0.25 * dt;
    }
}

fn follow(time: Res<Time>, latest: Res<SimLatest>, cam: Res<ViewCam>, mut q: Query<&mut Transform, With<ArenaCamera>>) {
    let Ok(mut t) = q.single_mut() else { return };
    let Some(r) = latest.snap.robots.get(cam.selected) else { return };
    let target = to_bevy(r.pose.x, r.pose.y, 0.15);
    let (eye, look) = match cam.mode {
        CamMode::Top => (Vec3::new(0.0, 9.0 + cam.distance, 0.01), Vec3::ZERO),
        CamMode::Follow | CamMode::Orbit => {
            let around =
                if cam.mode == CamMode::Follow { r.pose.yaw + std::f32::consts::PI + cam.yaw } else { cam.yaw };
            let back = Quat::from_rotation_y(around) * Vec3::X;
            let eye = target + back * cam.distance * cam.pitch.cos() + Vec3::Y * cam.distance * cam.pitch.sin();
            (eye, target)
        }
    };
    // Ease towards the wanted pose, so a turning robot does not swing the world.
    let k = 1.0 - (-6.0 * time.delta_secs()).exp();
    t.translation = t.translation.lerp(eye, k);
    let wanted = t.looking_at(look, Vec3::Y).rotation;
    t.rotation = t.rotation.slerp(wanted, k.max(0.2));
}
