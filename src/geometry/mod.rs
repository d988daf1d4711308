//! Host geometry (f64) shared by the label engine and the evaluator: oriented boxes, the ego
//! footprint, and the drivable region as boundary rings with an exact inside test.
//!
//! The distance queries of the CPU reference are parry2d's (`feasibility::cpu`); this module
//! holds the shapes both sides agree on.

pub mod intersect;
pub mod obb;
pub mod planar;
pub mod polygon;
pub mod region;
pub mod sat;

pub use intersect::{ring_contains, segment_intersects_obb};
pub use obb::{Obb, ego_footprint};
pub use planar::{Point, Polygon, Pose, ego};
pub use region::Region;
pub use sat::obb_overlap;
