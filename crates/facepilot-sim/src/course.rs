//! Lap timing on a course: gates passed in order, then the parcel delivered into the zone.
//! The lap starts at the robot's first drive command and ends when both are done.

use facepilot_protocol::message::CourseProgress;

use crate::arena::Course;

/// One robot's lap.
#[derive(Debug, Clone, PartialEq)]
pub struct LapTimer {
    /// The course.
    pub course: Course,
    last: (f32, f32),
    gates_passed: usize,
    delivered: bool,
    started_s: Option<f64>,
    finished_s: Option<f64>,
}

impl LapTimer {
    /// A lap not yet started, from `start`.
    pub fn new(course: Course, start: (f32, f32)) -> Self {
        Self { course, last: start, gates_passed: 0, delivered: false, started_s: None, finished_s: None }
    }

    /// Starts the clock at the first drive command.
    pub fn observe_motion(&mut self, now_s: f64, driving: bool) {
        if driving && self.started_s.is_none() {
            self.started_s = Some(now_s);
        }
    }

    /// Follows the robot (gate crossings) and the parcel (position, held).
    pub fn observe_position(&mut self, now_s: f64, p: (f32, f32), parcel: Option<((f32, f32), bool)>) {
        if self.finished_s.is_some() {
            return;
        }
        if let Some(g) = self.course.gates.get(self.gates_passed)
            && segments_cross(self.last, p, g.a, g.b)
        {
            self.gates_passed += 1;
        }
        self.last = p;
        if let Some(((x, y), held)) = parcel {
            let (zx, zy) = self.course.zone;
            self.delivered = !held && ((x - zx).powi(2) + (y - zy).powi(2)).sqrt() <= self.course.zone_radius;
        }
        if self.started_s.is_some() && self.delivered && self.gates_passed == self.course.gates.len() {
            self.finished_s = Some(now_s);
        }
    }

    /// Seconds on the lap clock at `now_s`: running from the first drive command, frozen at
    /// the finish; `None` before the start.
    pub fn elapsed_s(&self, now_s: f64) -> Option<f64> {
        self.started_s.map(|s| self.finished_s.unwrap_or(now_s) - s)
    }

    /// Progress as the wire reports it.
    pub fn progress(&self) -> CourseProgress {
        CourseProgress {
            name: self.course.name.clone(),
            gates_passed: self.gates_passed,
            gates_total: self.course.gates.len(),
            delivered: self.delivered,
            lap_time_s: self.started_s.map(|s| self.finished_s.unwrap_or(s) - s).filter(|_| self.finished_s.is_some()),
            finished: self.finished_s.is_some(),
        }
    }
}

/// Whether segment p1–p2 crosses segment q1–q2.
fn segments_cross(p1: (f32, f32), p2: (f32, f32), q1: (f32, f32), q2: (f32, f32)) -> bool {
    let cross = |a: (f32, f32), b: (f32, f32), c: (f32, f32)| (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    (d1 > 0.0) != (d2 > 0.0) && (d3 > 0.0) != (d4 > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing() {
        assert!(segments_cross((0.0, 0.0), (2.0, 0.0), (1.0, -1.0), (1.0, 1.0)));
        assert!(!segments_cross((0.0, 0.0), (0.5, 0.0), (1.0, -1.0), (1.0, 1.0)));
        assert!(!segments_cross((0.0, 2.0), (2.0, 2.0), (1.0, -1.0), (1.0, 1.0)));
    }
}
