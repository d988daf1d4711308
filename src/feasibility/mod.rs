//! Exact configuration-space feasibility labels (the paper's section IV-B).
//!
//! Clearance d(q, τ) from the ego footprint at pose q to the nearest constraint at label step τ
//! (drivable-region boundary or outside it, static objects, agent boxes), 0 on contact;
//! class c = #{μ ∈ {0, 0.5, 1, 2} m : d > μ}. `cpu` is the parry2d reference, `gpu` the
//! batched WGSL kernel; both read the same `SceneGeometry`.

pub mod bench;
pub mod constructor;
pub mod cpu;
pub mod gpu;
pub mod grid;
pub mod labeler;
pub mod queries;
pub mod scene_geometry;

pub use scene_geometry::SceneGeometry;

/// The inflation radii μ of the ordinal label, metres.
pub const INFLATION_RADII: [f32; 4] = [0.0, 0.5, 1.0, 2.0];
/// Number of classes (0..=4).
pub const NUM_CLASSES: usize = INFLATION_RADII.len() + 1;
/// Clearance saturates here: classes only need d against 2 m, and the cap bounds the GPU search.
pub const CLEARANCE_CAP: f32 = 4.0;

/// The ordinal class of a clearance.
pub fn class_of(clearance: f32) -> u8 {
    INFLATION_RADII.iter().filter(|&&mu| clearance > mu).count() as u8
}

/// Distance from `d` to the nearest class threshold (where f32 round-off may flip a class).
pub fn threshold_margin(d: f32) -> f32 {
    INFLATION_RADII.iter().map(|mu| (d - mu).abs()).fold(f32::INFINITY, f32::min)
}

/// One feasibility query: a rear-axle pose at a label step of a scene in the batch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Query {
    pub scene: u32,
    pub step: u8,
    pub x: f32,
    pub y: f32,
    pub heading: f32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_count_strictly_exceeded_radii() {
        assert_eq!(class_of(0.0), 0);
        assert_eq!(class_of(1e-6), 1);
        assert_eq!(class_of(0.5), 1);
        assert_eq!(class_of(0.75), 2);
        assert_eq!(class_of(2.0), 3);
        assert_eq!(class_of(CLEARANCE_CAP), 4);
        assert!((threshold_margin(0.9) - 0.1).abs() < 1e-6);
    }
}
