//! The paper's local query pattern: at each pose of a trajectory, the pose itself and its
//! lateral (±0.5, ±1.0 m), longitudinal (±0.5 m) and heading (±5°) perturbations, offsets in the
//! pose's own frame.

use crate::scene::Pose;

/// (longitudinal m, lateral m, heading rad) offsets, the unperturbed pose first.
pub const PERTURBATIONS: [(f64, f64, f64); 9] = [
    (0.0, 0.0, 0.0),
    (0.0, 0.5, 0.0),
    (0.0, -0.5, 0.0),
    (0.0, 1.0, 0.0),
    (0.0, -1.0, 0.0),
    (0.5, 0.0, 0.0),
    (-0.5, 0.0, 0.0),
    (0.0, 0.0, 5.0 * std::f64::consts::PI / 180.0),
    (0.0, 0.0, -5.0 * std::f64::consts::PI / 180.0),
];

/// The nine query poses around `p`.
pub fn around(p: Pose) -> [Pose; 9] {
    let (s, c) = p.heading.sin_cos();
    PERTURBATIONS.map(|(lon, lat, dh)| Pose::new(p.x + c * lon - s * lat, p.y + s * lon + c * lat, p.heading + dh))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_are_in_the_pose_frame() {
        let q = around(Pose::new(1.0, 2.0, std::f64::consts::FRAC_PI_2));
        assert_eq!(q[0], Pose::new(1.0, 2.0, std::f64::consts::FRAC_PI_2));
        // Heading +y: lateral left is -x, longitudinal forward is +y.
        assert!((q[1].x - 0.5).abs() < 1e-12 && (q[1].y - 2.0).abs() < 1e-12);
        assert!((q[5].x - 1.0).abs() < 1e-12 && (q[5].y - 2.5).abs() < 1e-12);
        assert!((q[7].heading - q[0].heading - 5f64.to_radians()).abs() < 1e-12);
    }
}
