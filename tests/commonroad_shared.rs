//! The 42 NGSIM scenarios of the CommonRoad project (not part of the repository; found through
//! tests/skip): every file parses, its welded drivable region covers every lanelet, and every
//! sample it gives is valid. Skips, saying so, where the data is absent.

use std::path::PathBuf;

use feasibleflow::geometry::Region;
use feasibleflow::geometry::region::signed_area;
use feasibleflow::scene::commonroad::{self, Options, drivable, extract, lanes::LaneMap, parse};

mod skip;

fn files(test: &str) -> Option<Vec<PathBuf>> {
    let dir = match skip::shared_commonroad() {
        Ok(d) => d,
        Err(why) => {
            skip::report(test, &why);
            return None;
        }
    };
    let mut f: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "xml"))
        .collect();
    f.sort();
    Some(f)
}

/// Inside test of one lanelet outline, away from its edges by this much, m (points closer
/// to an edge may fall either way of the weld's integer grid).
const EDGE_MARGIN: f64 = 0.01;

fn distance_to_ring(ring: &[[f64; 2]], p: [f64; 2]) -> f64 {
    (0..ring.len())
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l2 = dx * dx + dy * dy;
            let t = if l2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
            (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
        })
        .fold(f64::MAX, f64::min)
}

#[test]
fn every_shared_file_parses_welds_and_gives_valid_samples() {
    let Some(files) = files("every_shared_file_parses_welds_and_gives_valid_samples") else { return };
    assert_eq!(files.len(), 42, "the shared set has 42 scenarios");
    let mut total = 0;
    for path in &files {
        let doc = parse(&std::fs::read_to_string(path).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let map = LaneMap::new(&doc);
        for p in &map.drivable {
            assert!(signed_area(&p.exterior) > 0.0, "{}: exterior not CCW", path.display());
            assert!(p.holes.iter().all(|h| signed_area(h) < 0.0), "{}: hole not CW", path.display());
        }
        // Obstacle positions inside a lanelet (clear of its edges) are inside the union.
        let region = Region::new(&map.drivable);
        for ob in doc.obstacles.iter().step_by(3) {
            for s in ob.states.iter().step_by(10) {
                let p = [s.x, s.y];
                let on_lane = map.outlines.iter().any(|o| {
                    feasibleflow::geometry::Region { rings: vec![o.clone()] }.contains(p)
                        && distance_to_ring(o, p) > EDGE_MARGIN
                });
                assert!(!on_lane || region.contains(p), "{}: {p:?} is on a lanelet but not drivable", path.display());
            }
        }
        let n = extract::extract(&doc, &map, &Options::default(), |s| s.validate().map_err(|e| e.to_string()))
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .samples;
        total += n;
    }
    assert!(total > 1000, "only {total} samples");
}

/// Every shared file passes the import's consistency checks by default (docs/COMMONROAD.md
/// gives the values measured on them, against each check's tolerance), so all 42 still import.
#[test]
fn every_shared_file_passes_the_consistency_checks() {
    let Some(files) = files("every_shared_file_passes_the_consistency_checks") else { return };
    for path in &files {
        let r = commonroad::import_file(path, &Options::default(), |_| Ok::<_, String>(()))
            .unwrap_or_else(|e| panic!("refused by default: {e}"));
        assert_eq!(r.checks.len(), 4);
        for c in &r.checks {
            assert!(!matches!(c.result, Some(Err(_))), "{}: {:?}", path.display(), c);
        }
        // Speed, heading and the states are measured on every file (each has moving vehicles).
        let measured = [0, 1, 3].iter().all(|&k| r.checks[k].result.is_some());
        assert!(measured, "{}: {:?}", path.display(), r.checks);
    }
}

/// The weld only adds: what the plain lanelet union has and the welded region lacks is at most
/// slivers thinner than `drivable::BOUNDARY_TOL` (no notch into the road at any vertex).
#[test]
fn welded_region_contains_the_plain_lanelet_union() {
    let Some(files) = files("welded_region_contains_the_plain_lanelet_union") else { return };
    let tol = drivable::BOUNDARY_TOL;
    for path in &files {
        let doc = parse(&std::fs::read_to_string(path).unwrap()).unwrap();
        let map = LaneMap::new(&doc);
        let region = Region::new(&map.drivable);
        for piece in drivable::difference(&drivable::plain_union(&map.outlines), &map.drivable) {
            let ring = &piece.exterior;
            let depth = ring.iter().map(|&v| distance_to_rings(&region.rings, v)).fold(0.0, f64::max);
            let perimeter: f64 = (0..ring.len()).map(|i| dist(ring[i], ring[(i + 1) % ring.len()])).sum();
            let area = signed_area(ring).abs();
            assert!(
                depth <= tol && area <= tol * perimeter / 2.0,
                "{}: the welded region lacks {area:.2e} m² of lanelet, {depth:.3} m deep, at {:?}",
                path.display(),
                ring[0]
            );
        }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn distance_to_rings(rings: &[Vec<[f64; 2]>], p: [f64; 2]) -> f64 {
    rings.iter().map(|r| distance_to_ring(r, p)).fold(f64::MAX, f64::min)
}
