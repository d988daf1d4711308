//! Oriented-box overlap by the separating-axis theorem (exact for rectangles: the four edge
//! normals are the only candidate axes).

use super::Obb;

/// True when the closed boxes share a point (touching counts as overlap).
pub fn obb_overlap(a: &Obb, b: &Obb) -> bool {
    let (dx, dy) = (b.cx - a.cx, b.cy - a.cy);
    let r = a.radius() + b.radius();
    if dx * dx + dy * dy > r * r {
        return false;
    }
    let axes = |o: &Obb| {
        let (s, c) = o.heading.sin_cos();
        [(c, s), (-s, c)]
    };
    let (ua, ub) = (axes(a), axes(b));
    let extent = |o: &Obb, u: &[(f64, f64); 2], n: (f64, f64)| {
        o.half_length * (u[0].0 * n.0 + u[0].1 * n.1).abs() + o.half_width * (u[1].0 * n.0 + u[1].1 * n.1).abs()
    };
    ua.iter().chain(ub.iter()).all(|&n| (dx * n.0 + dy * n.1).abs() <= extent(a, &ua, n) + extent(b, &ub, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::planar::Pose;

    #[test]
    fn separated_touching_and_rotated_boxes() {
        let a = Obb::centered(Pose::new(0.0, 0.0, 0.0), 4.0, 2.0);
        assert!(obb_overlap(&a, &Obb::centered(Pose::new(4.0, 0.0, 0.0), 4.0, 2.0)), "touching ends");
        assert!(!obb_overlap(&a, &Obb::centered(Pose::new(4.001, 0.0, 0.0), 4.0, 2.0)));
        // A diamond whose tip is just short of a's side: the circles meet, an edge axis separates.
        let d = Obb::centered(Pose::new(0.0, 1.0 + 2f64.sqrt() + 0.01, std::f64::consts::FRAC_PI_4), 2.0, 2.0);
        assert!(!obb_overlap(&a, &d));
        let d = Obb::centered(Pose::new(0.0, 1.0 + 2f64.sqrt() - 0.01, std::f64::consts::FRAC_PI_4), 2.0, 2.0);
        assert!(obb_overlap(&a, &d));
        // Corner-to-corner near miss that only the rotated box's own axes separate.
        let b = Obb::centered(Pose::new(2.0 + 1.2, 1.0 + 1.2, std::f64::consts::FRAC_PI_4), 2.0, 0.4);
        let corner_hit = b.corners().iter().any(|&p| a.contains(p)) || a.corners().iter().any(|&p| b.contains(p));
        assert_eq!(obb_overlap(&a, &b), corner_hit);
    }
}
