//! Oriented boxes and the ego footprint.

use crate::geometry::planar::{Point, Pose, ego};

/// An oriented rectangle: centre, heading of its length axis, half extents.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    pub cx: f64,
    pub cy: f64,
    pub heading: f64,
    pub half_length: f64,
    pub half_width: f64,
}

impl Obb {
    /// A box of `length` × `width` centred at `pose`.
    pub fn centered(pose: Pose, length: f64, width: f64) -> Self {
        Self { cx: pose.x, cy: pose.y, heading: pose.heading, half_length: length / 2.0, half_width: width / 2.0 }
    }

    /// Corners counter-clockwise from front-left... starting front-right: FR, FL, RL, RR.
    pub fn corners(&self) -> [Point; 4] {
        let (s, c) = self.heading.sin_cos();
        let (l, w) = (self.half_length, self.half_width);
        let p = |a: f64, b: f64| [self.cx + c * a - s * b, self.cy + s * a + c * b];
        [p(l, -w), p(l, w), p(-l, w), p(-l, -w)]
    }

    /// Radius of the circle around the centre that holds the box.
    pub fn radius(&self) -> f64 {
        self.half_length.hypot(self.half_width)
    }

    /// True when `p` lies in the closed box.
    pub fn contains(&self, p: Point) -> bool {
        let (s, c) = self.heading.sin_cos();
        let (dx, dy) = (p[0] - self.cx, p[1] - self.cy);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        u.abs() <= self.half_length && v.abs() <= self.half_width
    }
}

/// The ego footprint (NAVSIM Pacifica) when its rear axle is at `pose`.
pub fn ego_footprint(pose: Pose) -> Obb {
    let (s, c) = pose.heading.sin_cos();
    Obb {
        cx: pose.x + c * ego::CENTER_OFFSET,
        cy: pose.y + s * ego::CENTER_OFFSET,
        heading: pose.heading,
        half_length: ego::LENGTH / 2.0,
        half_width: ego::WIDTH / 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn footprint_extends_from_rear_bumper_to_front_bumper() {
        let f = ego_footprint(Pose::new(1.0, 2.0, 0.0));
        let xs: Vec<f64> = f.corners().iter().map(|c| c[0]).collect();
        let max = xs.iter().cloned().fold(f64::MIN, f64::max);
        let min = xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!((max - (1.0 + ego::REAR_AXLE_TO_FRONT)).abs() < 1e-12);
        assert!((min - (1.0 - ego::REAR_AXLE_TO_REAR)).abs() < 1e-12);
        assert!(f.contains([1.0, 2.0]));
        assert!(!f.contains([1.0, 2.0 + ego::WIDTH]));
    }
}
