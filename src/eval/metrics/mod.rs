//! The per-plan metrics on 41 simulated states, each NAVSIM's definition: `areas` (where the
//! footprint is: several lanes, off the drivable region, in an intersection), `nc` (at-fault
//! collisions), `dac`, `ttc`, `comfort` (on `savgol` filters), `progress`; and v2's
//! `driving_direction`, `traffic_light`, `lane_keeping`.

pub mod areas;
pub mod comfort;
pub mod dac;
pub mod driving_direction;
pub mod lane_keeping;
pub mod nc;
pub mod progress;
pub mod savgol;
pub mod traffic_light;
pub mod ttc;

use crate::geometry::Obb;
use crate::scene::sample::{Point, Pose};

/// Speed at or below which the ego or a track counts as stopped in collision typing.
pub const STOPPED_SPEED: f64 = 5e-2;

/// Angle between `ego`'s heading and the direction from its position to `p`, in [0, π].
/// A point on the ego position counts as straight ahead.
pub fn relative_angle(ego: Pose, p: Point) -> f64 {
    let (dx, dy) = (p[0] - ego.x, p[1] - ego.y);
    let norm = dx.hypot(dy);
    if norm == 0.0 {
        return 0.0;
    }
    let (s, c) = ego.heading.sin_cos();
    ((c * dx + s * dy) / norm).clamp(-1.0, 1.0).acos()
}

/// Within 30° of the ego's heading.
pub fn is_ahead(ego: Pose, p: Point) -> bool {
    relative_angle(ego, p) < 30f64.to_radians()
}

/// More than 150° from the ego's heading.
pub fn is_behind(ego: Pose, p: Point) -> bool {
    relative_angle(ego, p) > 150f64.to_radians()
}

/// The centre of a box.
pub fn centre(b: &Obb) -> Point {
    [b.cx, b.cy]
}
