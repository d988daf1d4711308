//! The drivable region: the union of the lanelet polygons, welded, and its crop around an ego.
//!
//! Neighbouring lanelets share bounds only up to rounding, so a plain union leaves slivers and
//! hairline gaps whose edges would count as road boundaries. The union is therefore closed
//! morphologically: every polygon is dilated by `WELD`, the dilations are unioned, and the
//! result is eroded by `WELD` again (mitred joins both ways, so corners come back sharp), and
//! the plain union is added back (the erosion's mitres are not exact: see `union`). Gaps
//! narrower than 2·`WELD` close; the outer boundary moves by less than `BOUNDARY_TOL`. Boolean work is i_overlay's, in OGC mode
//! so that exteriors are CCW, holes CW, and no two polygons share an edge.

use i_overlay::core::fill_rule::FillRule;
use i_overlay::core::overlay_rule::OverlayRule;
use i_overlay::core::solver::Solver;
use i_overlay::float::overlay::{FloatOverlay, OverlayOptions};
use i_overlay::mesh::float::outline::offset::OutlineOffset;
use i_overlay::mesh::float::style::{LineJoin, OutlineStyle};

use crate::geometry::Region;
use crate::geometry::region::signed_area;
use crate::scene::sample::{Point, Polygon};

/// Half the widest gap between lanelets that is welded shut, m. Lanelet bounds in the files
/// agree to the centimetre where they are meant to meet; 5 cm also closes a real 10 cm gap,
/// which no vehicle could use.
pub const WELD: f64 = 0.05;
/// How far the welded region's boundary may lie inside the plain union's, m: the boolean
/// engine's integer grid (slivers up to 2.5e-7 m thick on the shared maps).
pub const BOUNDARY_TOL: f64 = 1e-5;
/// Rings below this area are numerical debris, m².
pub const MIN_AREA: f64 = 0.01;
/// Holes smaller than this are filled, m²: they are the gaps left where an intersection's
/// connector lanelets do not quite tile it (0.03-0.6 m² on Lankershim), far smaller than any
/// traffic island, and as boundaries they would be obstacles in the middle of the road.
pub const MIN_HOLE_AREA: f64 = 1.0;
/// Mitres are clipped only at corners sharper than this, rad (about 10°).
const MITER_MIN_ANGLE: f64 = 0.17;

type Shapes = Vec<Vec<Vec<Point>>>;

fn options() -> OverlayOptions<f64> {
    let mut o = OverlayOptions::ogc();
    o.min_output_area = MIN_AREA;
    o
}

fn overlay_subject(shapes: &[Vec<Point>]) -> Shapes {
    FloatOverlay::<Point>::from_subj_custom(&shapes.to_vec(), options(), Solver::default())
        .overlay(OverlayRule::Subject, FillRule::NonZero)
}

fn to_polygons(shapes: Shapes) -> Vec<Polygon> {
    shapes
        .into_iter()
        .filter(|s| !s.is_empty())
        .map(|mut s| {
            let exterior = s.remove(0);
            Polygon { exterior, holes: s }
        })
        .collect()
}

fn to_shapes(polys: &[Polygon]) -> Shapes {
    polys.iter().map(|p| std::iter::once(p.exterior.clone()).chain(p.holes.iter().cloned()).collect()).collect()
}

/// The plain union of simple rings (any orientation), before welding: what the welded region
/// must contain.
pub fn plain_union(rings: &[Vec<Point>]) -> Vec<Polygon> {
    to_polygons(plain(rings))
}

fn plain(rings: &[Vec<Point>]) -> Shapes {
    let ccw: Vec<Vec<Point>> = rings
        .iter()
        .filter(|r| r.len() >= 3)
        .map(|r| {
            let mut r = r.clone();
            if signed_area(&r) < 0.0 {
                r.reverse();
            }
            r
        })
        .collect();
    overlay_subject(&ccw)
}

/// The parts of `a` outside `b` (both OGC polygon sets).
/// Keeps every piece, however small (`MIN_AREA` does not apply).
pub fn difference(a: &[Polygon], b: &[Polygon]) -> Vec<Polygon> {
    let mut o = options();
    o.min_output_area = 0.0;
    let out = FloatOverlay::<Point>::from_subj_and_clip_custom(&to_shapes(a), &to_shapes(b), o, Solver::default())
        .overlay(OverlayRule::Difference, FillRule::NonZero);
    to_polygons(out)
}

/// The welded union of simple rings (lanelet outlines; any orientation, self-touching allowed).
pub fn union(rings: &[Vec<Point>]) -> Vec<Polygon> {
    let clean = plain(rings);
    let join = || LineJoin::Miter(MITER_MIN_ANGLE);
    let grown = clean.outline(&OutlineStyle::new(WELD).line_join(join()));
    let closed = grown.outline(&OutlineStyle::new(-WELD).line_join(join()));
    // A closing only adds area, but i_overlay's negative mitred outline can carve a 2·WELD-wide
    // slot at a vertex where the boundary turns by a hair (0.0002° on US101-10): the plain
    // union joins the closed one, so every lanelet's area stays drivable by construction.
    let rings: Vec<Vec<Point>> = closed.into_iter().chain(clean).flatten().collect();
    let mut polys = to_polygons(overlay_subject(&rings));
    // A hole is filled only when no other polygon sits inside it.
    let firsts: Vec<Point> = polys.iter().map(|p| p.exterior[0]).collect();
    for p in &mut polys {
        p.holes.retain(|h| {
            -signed_area(h) >= MIN_HOLE_AREA || firsts.iter().any(|q| Region { rings: vec![h.clone()] }.contains(*q))
        });
    }
    polys
}

/// The region moved by `to_local` (a rigid motion) and clipped to the square |x|, |y| ≤ `half`.
pub fn crop(world: &[Polygon], to_local: impl Fn(Point) -> Point, half: f64) -> Vec<Polygon> {
    let moved: Shapes = to_shapes(world)
        .into_iter()
        .map(|s| s.into_iter().map(|r| r.into_iter().map(&to_local).collect()).collect())
        .collect();
    let window = vec![[-half, -half], [half, -half], [half, half], [-half, half]];
    let out = FloatOverlay::<Point>::from_subj_and_clip_custom(&moved, &window, options(), Solver::default())
        .overlay(OverlayRule::Intersect, FillRule::NonZero);
    to_polygons(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Area agreement for shapes the weld should leave alone, m² (mitre rounding at the grid).
    const AREA_TOL: f64 = 1e-3;

    fn area(p: &[Polygon]) -> f64 {
        p.iter().map(|q| signed_area(&q.exterior) + q.holes.iter().map(|h| signed_area(h)).sum::<f64>()).sum()
    }

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<Point> {
        vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    }

    #[test]
    fn adjacent_lanelets_with_a_hairline_gap_become_one_polygon() {
        // Two 3.5 m lanes, 50 m long, 1e-6 m apart, the lower one written clockwise.
        let mut low = rect(0.0, -3.5, 50.0, -1e-6);
        low.reverse();
        let high = rect(0.0, 0.0, 50.0, 3.5);
        let u = union(&[low, high]);
        assert_eq!(u.len(), 1, "{u:?}");
        assert!(u[0].holes.is_empty());
        assert!((area(&u) - 50.0 * 7.0).abs() < AREA_TOL, "area {}", area(&u));
        assert!(signed_area(&u[0].exterior) > 0.0);
        // The seam is inside: no boundary edge runs along y = 0.
        let r = Region::new(&u);
        assert!(r.contains([25.0, -5e-7]));
        assert!(r.segments().all(|(a, b)| a[1].abs() > 1.0 || b[1].abs() > 1.0));
    }

    #[test]
    fn a_successor_with_a_small_offset_and_a_ring_road_keep_their_shape() {
        // A lane and its successor that starts 2 cm behind the lane's end (an overlap), plus a
        // square ring whose hole must survive as a clockwise hole.
        let a = rect(0.0, 0.0, 30.0, 3.5);
        let b = rect(29.98, 0.0, 60.0, 3.5);
        let ring = [
            rect(100.0, 0.0, 140.0, 10.0),
            rect(100.0, 30.0, 140.0, 40.0),
            rect(100.0, 0.0, 110.0, 40.0),
            rect(130.0, 0.0, 140.0, 40.0),
        ];
        let mut all = vec![a, b];
        all.extend(ring);
        let u = union(&all);
        assert_eq!(u.len(), 2, "{u:?}");
        let expect = 60.0 * 3.5 + (40.0 * 40.0 - 20.0 * 20.0);
        assert!((area(&u) - expect).abs() < AREA_TOL, "area {} vs {expect}", area(&u));
        let with_hole = u.iter().find(|p| !p.holes.is_empty()).expect("the ring keeps its hole");
        assert!(signed_area(&with_hole.holes[0]) < 0.0);
    }

    #[test]
    fn gaps_inside_an_intersection_are_filled_but_islands_kept() {
        // Four lanes framing a 0.5 m square gap, and four framing a 3 m island with a small
        // separate plot (a polygon) inside it.
        let frame = |x: f64, gap: f64| {
            let (w, top) = (x + 20.0 + gap, 10.0 + gap);
            let (a, b) = (x + 10.0, x + 10.0 + gap);
            vec![rect(x, 0.0, w, 10.0), rect(x, top, w, 20.0 + gap), rect(x, 10.0, a, top), rect(b, 10.0, w, top)]
        };
        let mut all = frame(0.0, 0.5);
        all.extend(frame(100.0, 3.0));
        all.push(rect(111.0, 11.0, 112.0, 12.0));
        let u = union(&all);
        assert_eq!(u.len(), 3, "{u:?}");
        let holes: Vec<f64> = u.iter().flat_map(|p| p.holes.iter().map(|h| signed_area(h))).collect();
        assert_eq!(holes.len(), 1, "{holes:?}");
        assert!((holes[0] + 9.0).abs() < AREA_TOL, "{holes:?}");
        assert!(Region::new(&u).contains([10.25, 10.25]));
    }

    #[test]
    fn crop_clips_to_the_window_in_the_local_frame() {
        let road = union(&[rect(-500.0, -2.0, 500.0, 2.0)]);
        // Local frame shifted by +100 m in x: the window covers world x in [-150, 50].
        let c = crop(&road, |p| [p[0] - 100.0, p[1]], 50.0);
        assert_eq!(c.len(), 1);
        assert!((area(&c) - 100.0 * 4.0).abs() < AREA_TOL);
        let r = Region::new(&c);
        let (lo, hi) = r.bounds().unwrap();
        assert!((lo[0] + 50.0).abs() < 1e-6 && (hi[0] - 50.0).abs() < 1e-6);
    }
}
