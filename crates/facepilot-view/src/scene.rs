//! The arena in 3D: floor, walls, obstacles, course gates and drop zone, the objects and the
//! robots (body, heading bumper, gripper, wheels, a camera head that yaws, a status lamp), all
//! placed from the simulator's latest snapshot every frame.
//!
//! Coordinates: the simulator is z-up (x east, y north); Bevy is y-up. Sim (x, y, z) is Bevy
//! (x, z, −y), and a sim yaw θ is a Bevy rotation of θ about +y.

use std::collections::VecDeque;

use bevy::prelude::*;
use facepilot_sim::Snapshot;
use facepilot_sim::server::CommandLog;
use facepilot_sim::world::ROBOT_HALF;

use crate::feed::SimFeed;

/// How many judged commands the view keeps.
const RECENT_COMMANDS: usize = 16;

/// The latest world state and recent commands, as the HUD and the placement systems read them.
#[derive(Resource)]
pub struct SimLatest {
    /// The latest snapshot.
    pub snap: Snapshot,
    /// The most recent judged commands, oldest first.
    pub commands: VecDeque<CommandLog>,
}

/// A robot's root entity (its index in the snapshot).
#[derive(Component)]
pub struct RobotMark(pub usize);
/// A robot's camera head, which yaws with `camera_yaw`.
#[derive(Component)]
pub struct CameraHead(pub usize);
/// A robot's status lamp.
#[derive(Component)]
pub struct Lamp(pub usize);
/// A pickable object (its index in the snapshot).
#[derive(Component)]
pub struct ObjectMark(pub usize);
/// A part of gate `k` (posts and bar), coloured once robot 0 has passed it.
#[derive(Component)]
pub struct GatePart(pub usize);

/// Materials the placement systems switch between.
#[derive(Resource)]
pub(crate) struct Palette {
    gate_open: Handle<StandardMaterial>,
    gate_passed: Handle<StandardMaterial>,
    lamp_armed: Handle<StandardMaterial>,
    lamp_stopped: Handle<StandardMaterial>,
    lamp_disarmed: Handle<StandardMaterial>,
}

/// Sim coordinates to Bevy's.
pub fn to_bevy(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, z, -y)
}

/// Adds the scene and its systems.
pub fn install(app: &mut App, feed: SimFeed) {
    let snap = feed.latest();
    app.insert_resource(SimLatest { snap, commands: VecDeque::new() })
        .insert_resource(feed)
        .insert_resource(GlobalAmbientLight { brightness: 350.0, ..default() })
        .add_systems(Startup, spawn_arena)
        .add_systems(Update, (pull, place).chain());
}

/// Copies the feed's latest state into [`SimLatest`].
pub(crate) fn pull(mut feed: ResMut<SimFeed>, mut latest: ResMut<SimLatest>) {
    latest.snap = feed.latest();
    for c in feed.drain_log() {
        if latest.commands.len() == RECENT_COMMANDS {
            latest.commands.pop_front();
        }
        latest.commands.push_back(c);
    }
}

fn material(materials: &mut Assets<StandardMaterial>, r: f32, g: f32, b: f32) -> Handle<StandardMaterial> {
    materials.add(StandardMaterial { base_color: Color::srgb(r, g, b), perceptual_roughness: 0.8, ..default() })
}

fn glowing(materials: &mut Assets<StandardMaterial>, r: f32, g: f32, b: f32) -> Handle<StandardMaterial> {
    materials.add(StandardMaterial {
        base_color: Color::srgb(r, g, b),
        emissive: LinearRgba::rgb(r * 0.6, g * 0.6, b * 0.6),
        ..default()
    })
}

/// Body colours, one per robot.
const ROBOT_COLOURS: [(f32, f32, f32); 4] =
    [(0.13, 0.35, 0.80), (0.75, 0.20, 0.55), (0.15, 0.60, 0.45), (0.55, 0.45, 0.15)];

fn spawn_arena(
    mut commands: Commands,
    feed: Res<SimFeed>,
    latest: Res<SimLatest>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    let arena = &feed.arena;
    let h = arena.half;
    // Floor with a 1 m grid, so motion reads at a glance.
    let floor = material(&mut materials, 0.62, 0.64, 0.60);
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(2.0 * h + 0.4, 2.0 * h + 0.4))),
        MeshMaterial3d(floor),
    ));
    let grid = material(&mut materials, 0.48, 0.50, 0.47);
    let steps = (2.0 * h).round() as i32;
    for k in 1..steps {
        let at = -h + k as f32;
        let along_x = meshes.add(Cuboid::new(2.0 * h, 0.004, 0.025));
        let along_z = meshes.add(Cuboid::new(0.025, 0.004, 2.0 * h));
        commands.spawn((Mesh3d(along_x), MeshMaterial3d(grid.clone()), Transform::from_xyz(0.0, 0.002, at)));
        commands.spawn((Mesh3d(along_z), MeshMaterial3d(grid.clone()), Transform::from_xyz(at, 0.002, 0.0)));
    }
    // Walls, as the physics has them.
    let wall = material(&mut materials, 0.30, 0.32, 0.36);
    for (x, y, hx, hy) in
        [(h + 0.1, 0.0, 0.1, h + 0.2), (-h - 0.1, 0.0, 0.1, h + 0.2), (0.0, h + 0.1, h, 0.1), (0.0, -h - 0.1, h, 0.1)]
    {
        commands.spawn((
            Mesh3d(meshes.add(Cuboid::new(2.0 * hx, 0.5, 2.0 * hy))),
            MeshMaterial3d(wall.clone()),
            Transform::from_translation(to_bevy(x, y, 0.25)),
        ));
    }
    let obstacle = material(&mut materials, 0.62, 0.30, 0.22);
    for b in &arena.obstacles {
        commands.spawn((
            Mesh3d(meshes.add(Cuboid::new(2.0 * b.hx, b.height, 2.0 * b.hy))),
            MeshMaterial3d(obstacle.clone()),
            Transform::from_translation(to_bevy(b.x, b.y, b.height / 2.0)),
        ));
    }
    let palette = Palette {
        gate_open: glowing(&mut materials, 0.95, 0.55, 0.05),
        gate_passed: glowing(&mut materials, 0.15, 0.85, 0.25),
        lamp_armed: glowing(&mut materials, 0.1, 0.9, 0.2),
        lamp_stopped: glowing(&mut materials, 0.95, 0.15, 0.1),
        lamp_disarmed: material(&mut materials, 0.35, 0.35, 0.35),
    };
    if let Some(course) = &arena.course {
        for (k, g) in course.gates.iter().enumerate() {
            let post = meshes.add(Cylinder::new(0.05, 0.7));
            for p in [g.a, g.b] {
                commands.spawn((
                    Mesh3d(post.clone()),
                    MeshMaterial3d(palette.gate_open.clone()),
                    Transform::from_translation(to_bevy(p.0, p.1, 0.35)),
                    GatePart(k),
                ));
            }
            let (a, b) = (to_bevy(g.a.0, g.a.1, 0.7), to_bevy(g.b.0, g.b.1, 0.7));
            let d = b - a;
            commands.spawn((
                Mesh3d(meshes.add(Cuboid::new(d.length() + 0.1, 0.05, 0.05))),
                MeshMaterial3d(palette.gate_open.clone()),
                Transform::from_translation((a + b) / 2.0).with_rotation(Quat::from_rotation_y((-d.z).atan2(d.x))),
                GatePart(k),
            ));
        }
        let zone = materials.add(StandardMaterial {
            base_color: Color::srgba(0.1, 0.8, 0.3, 0.45),
            alpha_mode: AlphaMode::Blend,
            ..default()
        });
        commands.spawn((
            Mesh3d(meshes.add(Cylinder::new(course.zone_radius, 0.01))),
            MeshMaterial3d(zone),
            Transform::from_translation(to_bevy(course.zone.0, course.zone.1, 0.006)),
        ));
    }
    for (i, o) in latest.snap.objects.iter().enumerate() {
        let colour = if o.name == course_parcel(&feed) { (0.95, 0.75, 0.10) } else { (0.55, 0.38, 0.22) };
        let s = 2.0 * o.half;
        commands.spawn((
            Mesh3d(meshes.add(Cuboid::new(s, s, s))),
            MeshMaterial3d(material(&mut materials, colour.0, colour.1, colour.2)),
            Transform::from_translation(to_bevy(o.position[0], o.position[1], o.position[2])),
            ObjectMark(i),
        ));
    }
    for i in 0..latest.snap.robots.len() {
        spawn_robot(&mut commands, &mut meshes, &mut materials, &palette, i);
    }
    commands.spawn((
        DirectionalLight { illuminance: 9000.0, ..default() },
        Transform::from_xyz(3.0, 8.0, 4.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    commands.insert_resource(palette);
}

fn course_parcel(feed: &SimFeed) -> &str {
    feed.arena.course.as_ref().map(|c| c.parcel.as_str()).unwrap_or("")
}

fn spawn_robot(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    palette: &Palette,
    i: usize,
) {
    let [hx, hy, hz] = ROBOT_HALF;
    let (r, g, b) = ROBOT_COLOURS[i % ROBOT_COLOURS.len()];
    let body = material(materials, r, g, b);
    let bumper = glowing(materials, 0.95, 0.85, 0.1);
    let metal = material(materials, 0.55, 0.57, 0.6);
    let rubber = material(materials, 0.05, 0.05, 0.05);
    let head = material(materials, 0.15, 0.15, 0.17);
    let lens = glowing(materials, 0.2, 0.6, 1.0);
    let wheel = meshes.add(Cylinder::new(0.065, 0.04));
    commands.spawn((Transform::default(), Visibility::default(), RobotMark(i))).with_children(|p| {
        // Body: x is the heading (length), Bevy y is up, Bevy z is the width.
        p.spawn((Mesh3d(meshes.add(Cuboid::new(2.0 * hx, 2.0 * hz, 2.0 * hy))), MeshMaterial3d(body)));
        // A bright bumper and an arrow on top make the heading plain from any side.
        p.spawn((
            Mesh3d(meshes.add(Cuboid::new(0.03, 2.0 * hz * 0.8, 2.0 * hy * 1.02))),
            MeshMaterial3d(bumper.clone()),
            Transform::from_xyz(hx + 0.01, 0.0, 0.0),
        ));
        p.spawn((
            Mesh3d(meshes.add(Cuboid::new(0.16, 0.01, 0.04))),
            MeshMaterial3d(bumper),
            Transform::from_xyz(0.04, hz + 0.005, 0.0),
        ));
        // Gripper: two fingers ahead of the bumper.
        for side in [-1.0, 1.0] {
            p.spawn((
                Mesh3d(meshes.add(Cuboid::new(0.14, 0.04, 0.025))),
                MeshMaterial3d(metal.clone()),
                Transform::from_xyz(hx + 0.08, -0.02, side * 0.09),
            ));
        }
        for (x, z) in [(0.12, 1.0), (0.12, -1.0), (-0.12, 1.0), (-0.12, -1.0)] {
            p.spawn((
                Mesh3d(wheel.clone()),
                MeshMaterial3d(rubber.clone()),
                Transform::from_xyz(x, 0.065 - hz, z * (hy + 0.02))
                    .with_rotation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)),
            ));
        }
        // Camera mast and head; the head turns with the robot's camera yaw.
        p.spawn((
            Mesh3d(meshes.add(Cylinder::new(0.012, 0.1))),
            MeshMaterial3d(metal.clone()),
            Transform::from_xyz(-0.06, hz + 0.05, 0.0),
        ));
        p.spawn((Transform::from_xyz(-0.06, hz + 0.13, 0.0), Visibility::default(), CameraHead(i))).with_children(
            |h| {
                h.spawn((Mesh3d(meshes.add(Cuboid::new(0.09, 0.06, 0.08))), MeshMaterial3d(head)));
                h.spawn((
                    Mesh3d(meshes.add(Cylinder::new(0.022, 0.03))),
                    MeshMaterial3d(lens),
                    Transform::from_xyz(0.055, 0.0, 0.0)
                        .with_rotation(Quat::from_rotation_z(std::f32::consts::FRAC_PI_2)),
                ));
            },
        );
        p.spawn((
            Mesh3d(meshes.add(Sphere::new(0.025))),
            MeshMaterial3d(palette.lamp_disarmed.clone()),
            Transform::from_xyz(-hx + 0.04, hz + 0.025, 0.0),
            Lamp(i),
        ));
    });
}

type RobotQuery<'w, 's> = Query<'w, 's, (&'static RobotMark, &'static mut Transform), Without<ObjectMark>>;

/// Moves robots and objects to the snapshot, turns camera heads, colours lamps and gates.
#[allow(clippy::type_complexity)]
pub(crate) fn place(
    latest: Res<SimLatest>,
    palette: Option<Res<Palette>>,
    mut robots: RobotQuery,
    mut objects: Query<(&ObjectMark, &mut Transform), (Without<RobotMark>, Without<CameraHead>)>,
    mut heads: Query<(&CameraHead, &mut Transform), (Without<RobotMark>, Without<ObjectMark>)>,
    mut lamps: Query<(&Lamp, &mut MeshMaterial3d<StandardMaterial>), Without<GatePart>>,
    mut gates: Query<(&GatePart, &mut MeshMaterial3d<StandardMaterial>), Without<Lamp>>,
) {
    let snap = &latest.snap;
    for (m, mut t) in &mut robots {
        if let Some(r) = snap.robots.get(m.0) {
            t.translation = to_bevy(r.pose.x, r.pose.y, ROBOT_HALF[2]);
            t.rotation = Quat::from_rotation_y(r.pose.yaw);
        }
    }
    for (m, mut t) in &mut objects {
        if let Some(o) = snap.objects.get(m.0) {
            t.translation = to_bevy(o.position[0], o.position[1], o.position[2]);
        }
    }
    for (m, mut t) in &mut heads {
        if let Some(r) = snap.robots.get(m.0) {
            t.rotation = Quat::from_rotation_y(r.camera_yaw);
        }
    }
    let Some(palette) = palette else { return };
    for (m, mut mat) in &mut lamps {
        if let Some(r) = snap.robots.get(m.0) {
            let want = match (r.armed, r.stopped) {
                (false, _) => &palette.lamp_disarmed,
                (true, true) => &palette.lamp_stopped,
                (true, false) => &palette.lamp_armed,
            };
            if mat.0 != *want {
                mat.0 = want.clone();
            }
        }
    }
    let passed = snap.robots.first().and_then(|r| r.course.as_ref()).map_or(0, |c| c.gates_passed);
    for (g, mut mat) in &mut gates {
        let want = if g.0 < passed { &palette.gate_passed } else { &palette.gate_open };
        if mat.0 != *want {
            mat.0 = want.clone();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_axes_map_to_bevy_axes() {
        assert_eq!(to_bevy(1.0, 2.0, 3.0), Vec3::new(1.0, 3.0, -2.0));
        // A yaw of +90° turns the sim's +x (east) to +y (north), which is Bevy's −z.
        let heading = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2) * Vec3::X;
        assert!((heading - to_bevy(0.0, 1.0, 0.0)).length() < 1e-6);
    }
}
