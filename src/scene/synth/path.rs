//! Reference paths made of lines and arcs, evaluated exactly at arc length `s`, with lateral
//! offsets `d` (left positive). Lanes are offsets of a road's reference path, so a lane change is
//! a change of `d` and every vehicle on a road shares one longitudinal coordinate.

use crate::scene::sample::{Point, Pose};

/// Curvatures below this are straight lines (avoids dividing by ~0 in the arc formulas).
const STRAIGHT: f64 = 1e-9;

/// One constant-curvature piece: start pose, curvature (1/m, left positive), length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Piece {
    pub start: Pose,
    pub curvature: f64,
    pub length: f64,
}

/// Position, heading and curvature at one arc length.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub curvature: f64,
}

impl Frame {
    /// The point `d` to the left of this frame.
    pub fn offset(&self, d: f64) -> Point {
        [self.x - self.heading.sin() * d, self.y + self.heading.cos() * d]
    }
}

impl Piece {
    fn at(&self, u: f64) -> Frame {
        let (k, p) = (self.curvature, self.start);
        let h = p.heading + k * u;
        let (x, y) = if k.abs() < STRAIGHT {
            (p.x + u * p.heading.cos(), p.y + u * p.heading.sin())
        } else {
            (p.x + (h.sin() - p.heading.sin()) / k, p.y - (h.cos() - p.heading.cos()) / k)
        };
        Frame { x, y, heading: h, curvature: k }
    }
}

/// A tangent-continuous chain of pieces. Outside `[0, length]` it continues straight.
#[derive(Clone, Debug)]
pub struct Path {
    pieces: Vec<Piece>,
    starts: Vec<f64>,
    length: f64,
}

impl Path {
    /// Chains `(curvature, length)` pieces from `start`.
    pub fn chain(start: Pose, segments: &[(f64, f64)]) -> Self {
        let mut pieces = Vec::with_capacity(segments.len());
        let mut pose = start;
        for &(curvature, length) in segments {
            let piece = Piece { start: pose, curvature, length };
            let end = piece.at(length);
            pose = Pose::new(end.x, end.y, end.heading);
            pieces.push(piece);
        }
        Self::from_pieces(pieces)
    }

    fn from_pieces(pieces: Vec<Piece>) -> Self {
        let mut starts = Vec::with_capacity(pieces.len());
        let mut s = 0.0;
        for p in &pieces {
            starts.push(s);
            s += p.length;
        }
        Self { pieces, starts, length: s }
    }

    pub fn length(&self) -> f64 {
        self.length
    }

    pub fn pieces(&self) -> &[Piece] {
        &self.pieces
    }

    /// The frame at arc length `s`, extended straight beyond both ends.
    pub fn frame(&self, s: f64) -> Frame {
        if s <= 0.0 {
            let f = self.pieces[0].at(0.0);
            return Frame { x: f.x + s * f.heading.cos(), y: f.y + s * f.heading.sin(), curvature: 0.0, ..f };
        }
        if s >= self.length {
            let last = self.pieces.last().expect("paths have pieces");
            let f = last.at(last.length);
            let u = s - self.length;
            return Frame { x: f.x + u * f.heading.cos(), y: f.y + u * f.heading.sin(), curvature: 0.0, ..f };
        }
        let i = self.starts.partition_point(|&a| a <= s) - 1;
        self.pieces[i].at(s - self.starts[i])
    }

    pub fn end_pose(&self) -> Pose {
        let f = self.frame(self.length);
        Pose::new(f.x, f.y, f.heading)
    }

    /// The path driven the other way.
    pub fn reversed(&self) -> Self {
        let pieces = self
            .pieces
            .iter()
            .rev()
            .map(|p| {
                let e = p.at(p.length);
                Piece {
                    start: Pose::new(e.x, e.y, e.heading + std::f64::consts::PI),
                    curvature: -p.curvature,
                    length: p.length,
                }
            })
            .collect();
        Self::from_pieces(pieces)
    }

    /// The parallel path `d` to the left (exact: an arc's offset is a concentric arc).
    pub fn offset(&self, d: f64) -> Self {
        let pieces = self
            .pieces
            .iter()
            .map(|p| {
                let f = p.at(0.0);
                let o = f.offset(d);
                let scale = 1.0 - p.curvature * d;
                Piece {
                    start: Pose::new(o[0], o[1], p.start.heading),
                    curvature: p.curvature / scale,
                    length: p.length * scale,
                }
            })
            .collect();
        Self::from_pieces(pieces)
    }

    /// Points at offset `d` from `s0` to `s1` (either order), spaced at most `arc_step` on curves
    /// and `line_step` on lines, ends included.
    pub fn sample(&self, s0: f64, s1: f64, d: f64, arc_step: f64, line_step: f64) -> Vec<Point> {
        let (lo, hi) = (s0.min(s1), s0.max(s1));
        let mut out = vec![self.frame(lo).offset(d)];
        let mut s = lo;
        while s < hi - 1e-9 {
            let curved = self.frame(s + 1e-6).curvature.abs() >= STRAIGHT;
            let step = if curved { arc_step } else { line_step };
            // Stop at piece starts so a line never cuts across the start of an arc.
            let next_start = self.starts.iter().copied().find(|&a| a > s + 1e-9).unwrap_or(f64::INFINITY);
            s = (s + step).min(next_start).min(hi);
            out.push(self.frame(s).offset(d));
        }
        if s0 > s1 {
            out.reverse();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed-form arc evaluation is exact to rounding.
    const EXACT: f64 = 1e-9;

    #[test]
    fn offsets_reversal_and_chaining_agree_with_geometry() {
        let p = Path::chain(Pose::new(1.0, -2.0, 0.3), &[(0.0, 20.0), (1.0 / 50.0, 40.0), (-1.0 / 80.0, 30.0)]);
        assert!((p.length() - 90.0).abs() < EXACT);
        // Arc length by chords matches the parameter.
        let pts = p.sample(0.0, 90.0, 0.0, 0.05, 0.05);
        let chord: f64 = pts.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        assert!((chord - 90.0).abs() < 1e-4, "{chord}");
        // The offset path runs at distance d everywhere.
        let o = p.offset(3.5);
        for i in 0..=30 {
            let s = i as f64 * 3.0;
            let f = p.frame(s);
            let q = f.offset(3.5);
            let g = o.frame(offset_arc_length(&p, &o, s));
            assert!((g.x - q[0]).abs() < 1e-6 && (g.y - q[1]).abs() < 1e-6, "s {s}");
        }
        let r = p.reversed();
        let a = p.frame(25.0);
        let b = r.frame(p.length() - 25.0);
        assert!((a.x - b.x).abs() < EXACT && (a.y - b.y).abs() < EXACT);
        assert!((a.curvature + b.curvature).abs() < EXACT);
    }

    /// Arc length on the offset path that corresponds to `s` on the base path (pieces scale).
    fn offset_arc_length(p: &Path, o: &Path, s: f64) -> f64 {
        for (i, (a, b)) in p.pieces().iter().zip(o.pieces()).enumerate() {
            if s <= p.starts[i] + a.length {
                return o.starts[i] + (s - p.starts[i]) * b.length / a.length;
            }
        }
        o.length()
    }
}
