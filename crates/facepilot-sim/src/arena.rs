//! The arena's layout: walls, obstacles, pickable objects, robot start poses and courses.
//! Coordinates: metres, the floor is z = 0, +z is up; yaw is counter-clockwise from +x.

use serde::Serialize;

/// An axis-aligned box on the floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Block {
    /// Centre, x.
    pub x: f32,
    /// Centre, y.
    pub y: f32,
    /// Half extent along x.
    pub hx: f32,
    /// Half extent along y.
    pub hy: f32,
    /// Height.
    pub height: f32,
}

/// A pickable object's initial placement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectSpec {
    /// Its name (what `holding` reports).
    pub name: String,
    /// Position.
    pub x: f32,
    /// Position.
    pub y: f32,
    /// Cube half size.
    pub half: f32,
}

/// A gate: pass between its two posts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gate {
    /// One post.
    pub a: (f32, f32),
    /// The other post.
    pub b: (f32, f32),
}

/// A timed course: gates in order, then deliver `parcel` into the drop zone.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Course {
    /// Its name.
    pub name: String,
    /// Gates, in order.
    pub gates: Vec<Gate>,
    /// The object to deliver.
    pub parcel: String,
    /// Drop zone centre.
    pub zone: (f32, f32),
    /// Drop zone radius.
    pub zone_radius: f32,
}

/// Everything static about a world.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Arena {
    /// Inner half size of the square arena (walls at ±half).
    pub half: f32,
    /// Obstacles.
    pub obstacles: Vec<Block>,
    /// Pickable objects.
    pub objects: Vec<ObjectSpec>,
    /// The course, if one runs.
    pub course: Option<Course>,
}

impl Arena {
    /// The default 10 m × 10 m arena with two obstacles, a parcel and two crates.
    pub fn standard() -> Self {
        Self {
            half: 5.0,
            obstacles: vec![
                Block { x: 1.5, y: 1.5, hx: 0.4, hy: 0.4, height: 0.5 },
                Block { x: -2.0, y: 2.5, hx: 0.8, hy: 0.2, height: 0.5 },
            ],
            objects: vec![
                ObjectSpec { name: "parcel".into(), x: 2.5, y: -1.0, half: 0.08 },
                ObjectSpec { name: "crate-1".into(), x: -3.0, y: -3.0, half: 0.1 },
                ObjectSpec { name: "crate-2".into(), x: 3.5, y: 3.5, half: 0.1 },
            ],
            course: None,
        }
    }

    /// The standard arena with a named course (`gates`; `none` for no course).
    pub fn with_course(name: &str) -> Result<Self, String> {
        let mut a = Self::standard();
        a.course = match name {
            "none" => None,
            "gates" => Some(Course {
                name: "gates".into(),
                // Driving +x from the start at (-3.5, -1): two gates, then the parcel at
                // (2.5, -1), carried 4 m back at a bearing of −150° (five right turns) to
                // the zone.
                gates: vec![Gate { a: (-1.5, -1.6), b: (-1.5, -0.4) }, Gate { a: (0.5, -1.6), b: (0.5, -0.4) }],
                parcel: "parcel".into(),
                zone: (-1.5, -3.0),
                zone_radius: 0.7,
            }),
            other => return Err(format!("unknown course `{other}` (known: gates, none)")),
        };
        Ok(a)
    }

    /// Start pose of robot `i`: a column at x = −3.5 facing +x.
    pub fn start_pose(&self, i: usize) -> (f32, f32, f32) {
        let y = -1.0 + 1.2 * i as f32;
        (-3.5, if i == 0 { -1.0 } else { y.min(self.half - 0.5) }, 0.0)
    }
}
