//! Clearance labels: the WGSL kernel against the parry2d reference on awkward random scenes,
//! and hand-built edge cases on both.

mod common;

use common::*;
use feasibleflow::feasibility::cpu::{self, CpuScene};
use feasibleflow::feasibility::gpu::{ClearanceKernel, Window};
use feasibleflow::feasibility::grid::PackedScenes;
use feasibleflow::feasibility::{CLEARANCE_CAP, Query, SceneGeometry, class_of, threshold_margin};
use feasibleflow::scene::*;
use feasibleflow::util::Rng;

/// Acceptance bound on |GPU − CPU| clearance: f32 on both sides at ≤ 200 m from the origin
/// rounds at ~1e-5 m, so 1e-3 m leaves two orders of margin.
const CLEARANCE_TOL: f32 = 1e-3;
/// "Touching" in f32: contact computed through rotations and sums of f32 values.
const TOUCH_TOL: f32 = 1e-5;

struct Both {
    cpu: Vec<f32>,
    gpu: Vec<f32>,
}

fn run_both(samples: &[Sample], queries: &[Query]) -> Both {
    let ctx = ctx();
    let mut packed = PackedScenes::default();
    let mut scenes = Vec::new();
    for s in samples {
        let g = SceneGeometry::new(s);
        packed.push(&g);
        scenes.push(CpuScene::new(g));
    }
    let gpu = ClearanceKernel::new(ctx).clearances(ctx, &packed, queries, CLEARANCE_CAP).expect("gpu run");
    let cpu = cpu::clearances(&scenes, queries);
    Both { cpu, gpu }
}

fn q(scene: u32, step: u8, x: f32, y: f32, heading: f32) -> Query {
    Query { scene, step, x, y, heading }
}

fn one(s: Sample, query: Query) -> (f32, f32) {
    let b = run_both(&[s], &[query]);
    (b.cpu[0], b.gpu[0])
}

#[test]
fn gpu_matches_parry_reference_on_random_scenes() {
    let mut rng = Rng::new(20261213);
    // 13 scenes and 12_347 queries: neither a multiple of the workgroup size.
    let samples: Vec<Sample> = (0..13).map(|i| random_sample(&mut rng, [0, 1, 7, 23][i % 4])).collect();
    let mut queries = Vec::new();
    for i in 0..12_347 {
        let scene = rng.below(samples.len()) as u32;
        queries.push(q(
            scene,
            rng.below(LABEL_STEPS) as u8,
            rng.range(-45.0, 165.0) as f32,
            rng.range(-16.0, 16.0) as f32,
            // Every tenth query heads exactly along x: axis-aligned edges are the awkward case.
            if i % 10 == 0 { 0.0 } else { rng.range(-3.2, 3.2) as f32 },
        ));
    }
    let b = run_both(&samples, &queries);
    let mut worst = (0usize, 0.0f32);
    let mut by_class = [0usize; 5];
    for (i, (c, g)) in b.cpu.iter().zip(&b.gpu).enumerate() {
        let diff = (c - g).abs();
        if diff > worst.1 {
            worst = (i, diff);
        }
        if threshold_margin(*c) > CLEARANCE_TOL {
            assert_eq!(class_of(*c), class_of(*g), "query {i} {:?}: cpu {c} gpu {g}", queries[i]);
        }
        by_class[class_of(*c) as usize] += 1;
    }
    let (i, diff) = worst;
    assert!(diff <= CLEARANCE_TOL, "query {i} {:?}: cpu {} gpu {} (|diff| {diff})", queries[i], b.cpu[i], b.gpu[i]);
    // The sample must exercise every class, or it proves little.
    assert!(by_class.iter().all(|&n| n > 100), "class counts {by_class:?}");
}

/// A square kilometre of drivable area (more cells than a scene may have at the default cell
/// size, so the grid coarsens) with islands and parked boxes; queries inside, on and beyond it.
#[test]
fn a_large_scene_gets_coarser_cells_and_still_matches() {
    let mut rng = Rng::new(7);
    let holes: Vec<Vec<Point>> = (0..30)
        .map(|i| {
            let (x, y) = (-450.0 + 30.0 * i as f64, rng.range(-400.0, 400.0));
            let mut h = rect(x, y, x + rng.range(2.0, 20.0), y + rng.range(2.0, 20.0));
            h.reverse();
            h
        })
        .collect();
    let agents: Vec<Agent> = (0..40)
        .map(|i| {
            let pose = Pose { x: rng.range(-500.0, 500.0), y: rng.range(-500.0, 500.0), heading: rng.range(-3.0, 3.0) };
            static_agent(i, pose, rng.range(1.0, 6.0), rng.range(0.5, 2.5))
        })
        .collect();
    let s = sample(vec![Polygon { exterior: rect(-520.0, -520.0, 520.0, 520.0), holes }], agents);
    let mut packed = PackedScenes::default();
    packed.push(&SceneGeometry::new(&s));
    assert!(packed.scenes[0].cell_size > 6.0, "cell {}", packed.scenes[0].cell_size);
    let mut queries: Vec<Query> = (0..5_001)
        .map(|_| {
            q(
                0,
                rng.below(LABEL_STEPS) as u8,
                rng.range(-530.0, 530.0) as f32,
                rng.range(-530.0, 530.0) as f32,
                rng.range(-3.2, 3.2) as f32,
            )
        })
        .collect();
    // Next to every box and island, where the lists matter.
    for a in &s.agents {
        let p = a.states[0].pose;
        queries.push(q(
            0,
            4,
            (p.x + rng.range(-6.0, 6.0)) as f32,
            (p.y + rng.range(-6.0, 6.0)) as f32,
            rng.range(-3.2, 3.2) as f32,
        ));
    }
    let b = run_both(&[s], &queries);
    let mut positive = 0;
    for (i, (c, g)) in b.cpu.iter().zip(&b.gpu).enumerate() {
        assert!((c - g).abs() <= CLEARANCE_TOL, "query {i} {:?}: cpu {c} gpu {g}", queries[i]);
        positive += (*c > 0.0 && *c < CLEARANCE_CAP) as usize;
    }
    assert!(positive > 40, "only {positive} queries between 0 and the cap");
}

/// The `field` entry point: pixel centres of a window, heading 0 or per pixel, on an odd
/// resolution, against the reference at the same poses (row 0 at the top, +y).
#[test]
fn field_images_match_the_reference_pixel_by_pixel() {
    let mut rng = Rng::new(11);
    let samples: Vec<Sample> = (0..3).map(|i| random_sample(&mut rng, [0, 5, 17][i])).collect();
    let window = Window { resolution: 37, x0: -20.0, y0: -18.5, pixel_size: 1.01 };
    let per_image = 37 * 37;
    let mut packed = PackedScenes::default();
    let mut scenes = Vec::new();
    for s in &samples {
        let g = SceneGeometry::new(s);
        packed.push(&g);
        scenes.push(CpuScene::new(g));
    }
    let images: Vec<(u32, u8)> = vec![(0, 0), (2, 8), (1, 3), (2, 1)];
    let headings: Vec<f32> = (0..samples.len() * per_image).map(|_| rng.range(-3.2, 3.2) as f32).collect();
    let ctx = ctx();
    let kernel = ClearanceKernel::new(ctx);
    for lane in [false, true] {
        let cap = 2.25;
        let got = kernel.fields(ctx, &packed, &images, window, lane.then_some(&headings[..]), cap).expect("field run");
        assert_eq!(got.len(), images.len() * per_image);
        for (i, &(scene, step)) in images.iter().enumerate() {
            for p in 0..per_image {
                let (row, col) = (p / 37, p % 37);
                let x = window.x0 + (col as f32 + 0.5) * window.pixel_size;
                let y = window.y0 + ((36 - row) as f32 + 0.5) * window.pixel_size;
                let heading = if lane { headings[scene as usize * per_image + p] } else { 0.0 };
                let pose = Pose { x: x as f64, y: y as f64, heading: heading as f64 };
                let want = scenes[scene as usize].clearance(step as usize, pose, cap);
                let g = got[i * per_image + p];
                assert!(
                    (want - g).abs() <= CLEARANCE_TOL,
                    "image {i} pixel {p} ({x}, {y}, {heading}): cpu {want} gpu {g}"
                );
            }
        }
    }
}

#[test]
fn zero_agents_measures_distance_to_road_edges() {
    let hw = ego::WIDTH as f32 / 2.0;
    for y in [0.0f32, 1.0, -2.5] {
        let (c, g) = one(sample(vec![road(5.0)], vec![]), q(0, 3, 10.0, y, 0.0));
        let expect = 5.0 - hw - y.abs();
        assert!((c - expect).abs() < CLEARANCE_TOL, "cpu {c} expected {expect}");
        assert!((g - expect).abs() < CLEARANCE_TOL, "gpu {g} expected {expect}");
    }
    // Far from every edge the clearance saturates at the cap, class 4.
    let (c, g) = one(sample(vec![road(20.0)], vec![]), q(0, 0, 10.0, 0.0, 0.3));
    assert_eq!((c, g), (CLEARANCE_CAP, CLEARANCE_CAP));
    assert_eq!(class_of(g), 4);
}

#[test]
fn touching_boxes_have_zero_clearance_and_a_millimetre_gap_does_not() {
    let front = ego::REAR_AXLE_TO_FRONT;
    for (gap, heading) in [(0.0, 0.0), (0.0, std::f64::consts::FRAC_PI_2), (1e-3, 0.0)] {
        // A 2 m box whose rear face is `gap` ahead of the front bumper (box heading varies).
        let a = static_agent(
            1,
            Pose::new(front + gap + 1.0, 0.0, heading),
            if heading == 0.0 { 2.0 } else { 1.0 },
            if heading == 0.0 { 1.0 } else { 2.0 },
        );
        let (c, g) = one(sample(vec![road(10.0)], vec![a]), q(0, 2, 0.0, 0.0, 0.0));
        if gap == 0.0 {
            assert!(c <= TOUCH_TOL && g <= TOUCH_TOL, "touching: cpu {c} gpu {g}");
        } else {
            assert!((c - 1e-3).abs() < 1e-4 && (g - 1e-3).abs() < 1e-4, "1 mm gap: cpu {c} gpu {g}");
            assert_eq!((class_of(c), class_of(g)), (1, 1));
        }
    }
    // Overlapping by 1 cm: exactly zero on both sides, class 0.
    let a = static_agent(1, Pose::new(front + 0.99, 0.3, 0.2), 2.0, 1.0);
    let (c, g) = one(sample(vec![road(10.0)], vec![a]), q(0, 2, 0.0, 0.0, 0.0));
    assert_eq!((c, g), (0.0, 0.0));
}

#[test]
fn footprint_exactly_on_the_road_edge_touches_it() {
    let w = 3.0;
    let y = (w - ego::WIDTH / 2.0) as f32;
    let (c, g) = one(sample(vec![road(w)], vec![]), q(0, 0, 20.0, y, 0.0));
    assert!(c <= TOUCH_TOL && g <= TOUCH_TOL, "cpu {c} gpu {g}");
    // One centimetre further out crosses the edge: zero, class 0.
    let (c, g) = one(sample(vec![road(w)], vec![]), q(0, 0, 20.0, y + 0.01, 0.0));
    assert_eq!((c, g), (0.0, 0.0));
}

#[test]
fn box_straddling_the_road_edge_counts_as_an_obstacle() {
    // A parked box half on the road edge y = 6; the footprint's left side at y = 4 is 1 m from it
    // and 2 m from the edge itself.
    let hw = ego::WIDTH / 2.0;
    let a = static_agent(7, Pose::new(15.0, 6.0, 0.0), 4.0, 2.0);
    let (c, g) = one(sample(vec![road(6.0)], vec![a]), q(0, 5, 12.0, (4.0 - hw) as f32, 0.0));
    assert!((c - 1.0).abs() < CLEARANCE_TOL && (g - 1.0).abs() < CLEARANCE_TOL, "cpu {c} gpu {g}");
}

#[test]
fn footprint_fully_off_the_road_or_inside_a_hole_is_class_zero() {
    let (c, g) = one(sample(vec![road(4.0)], vec![]), q(0, 1, 10.0, 12.0, 0.4));
    assert_eq!((c, g), (0.0, 0.0));
    let mut hole = rect(0.0, -4.0, 20.0, 4.0);
    hole.reverse();
    let island = Polygon { exterior: rect(-50.0, -20.0, 150.0, 20.0), holes: vec![hole] };
    let (c, g) = one(sample(vec![island], vec![]), q(0, 1, 8.0, 0.0, 0.0));
    assert_eq!((c, g), (0.0, 0.0));
    // Just outside the island the clearance is the distance to it.
    let (c, g) = one(
        sample(
            vec![Polygon {
                exterior: rect(-50.0, -20.0, 150.0, 20.0),
                holes: vec![{
                    let mut h = rect(0.0, -4.0, 20.0, 4.0);
                    h.reverse();
                    h
                }],
            }],
            vec![],
        ),
        q(0, 1, 30.0, 0.0, 0.0),
    );
    let expect = 30.0 - ego::REAR_AXLE_TO_REAR as f32 - 20.0;
    assert!(
        (c - expect.min(CLEARANCE_CAP)).abs() < CLEARANCE_TOL && (g - expect.min(CLEARANCE_CAP)).abs() < CLEARANCE_TOL,
        "cpu {c} gpu {g}"
    );
}

#[test]
fn empty_and_degenerate_polygons_are_no_drivable_region() {
    let (c, g) = one(sample(vec![], vec![]), q(0, 0, 0.0, 0.0, 0.0));
    assert_eq!((c, g), (0.0, 0.0));
    let (c, g) = one(sample(vec![Polygon::default()], vec![]), q(0, 0, 0.0, 0.0, 0.0));
    assert_eq!((c, g), (0.0, 0.0));
    // A zero-area sliver beside a real road changes nothing.
    let sliver = Polygon { exterior: vec![[0.0, 2.0], [10.0, 2.0], [20.0, 2.0]], holes: vec![] };
    let with = one(sample(vec![road(5.0), sliver], vec![]), q(0, 0, 5.0, 0.5, 0.1));
    let without = one(sample(vec![road(5.0)], vec![]), q(0, 0, 5.0, 0.5, 0.1));
    assert_eq!(with, without);
    assert!(with.0 > 0.5);
}

#[test]
fn boxes_count_only_at_their_own_step() {
    // A box present only at label step 4 (frame T0 + 20) sits on the query pose.
    let mut a = static_agent(3, Pose::new(2.0, 0.0, 0.0), 4.0, 2.0);
    for (f, s) in a.states.iter_mut().enumerate() {
        s.present = f == frame_of_step(4);
    }
    let s = sample(vec![road(8.0)], vec![a]);
    let b = run_both(&[s], &[q(0, 4, 0.0, 0.0, 0.0), q(0, 3, 0.0, 0.0, 0.0)]);
    assert_eq!(b.cpu[0], 0.0);
    assert_eq!(b.gpu[0], 0.0);
    assert!(b.cpu[1] > 2.0 && b.gpu[1] > 2.0, "{:?} {:?}", b.cpu, b.gpu);
}
