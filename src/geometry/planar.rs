//! The planar primitives every layer shares: points, poses (rear axle position and heading),
//! polygons with holes, and the ego vehicle's dimensions its footprint is built from. SI units;
//! headings counter-clockwise from +x. The scene model re-exports them (`scene::sample`).

use serde::{Deserialize, Serialize};

/// A planar pose: position and heading.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

impl Pose {
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.heading.is_finite()
    }
}

pub type Point = [f64; 2];

/// A simple polygon with holes. The exterior is counter-clockwise, holes clockwise.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Polygon {
    pub exterior: Vec<Point>,
    #[serde(default)]
    pub holes: Vec<Vec<Point>>,
}

/// The ego vehicle (NAVSIM's Pacifica), rear-axle referenced.
pub mod ego {
    pub const WIDTH: f64 = 2.297;
    pub const REAR_AXLE_TO_FRONT: f64 = 4.049;
    pub const REAR_AXLE_TO_REAR: f64 = 1.127;
    pub const LENGTH: f64 = REAR_AXLE_TO_FRONT + REAR_AXLE_TO_REAR;
    pub const WHEELBASE: f64 = 3.089;
    /// Distance from the rear axle forward to the footprint's centre.
    pub const CENTER_OFFSET: f64 = (REAR_AXLE_TO_FRONT - REAR_AXLE_TO_REAR) / 2.0;
}
