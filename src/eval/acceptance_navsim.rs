//! One test per rule in which this evaluator used to differ from NAVSIM v1.1 (issue 10), each on
//! a hand-built scene whose expected value the test derives from NAVSIM's rule (through
//! `navsim_ref` or plain kinematics), not from the evaluator's output.

use std::f64::consts::FRAC_PI_2;

use super::fixtures::*;
use super::interpolate::reference_poses;
use super::metrics::areas::ego_areas;
use super::metrics::comfort::{MAX_ABS_YAW_RATE, MIN_LON_ACCEL, comfort_violations};
use super::metrics::is_behind;
use super::metrics::nc::{CollisionType, collision_type};
use super::navsim_ref;
use super::observation::TRACK_STOPPED_SPEED;
use super::observation::{Track, TrackBox};
use super::path::Path;
use super::pdm_closed::score_plan;
use super::pdm_closed::{self, forecast};
use super::profile::{JERK_PENALTY, SpeedFit, fit_speed_and_curvature};
use super::score::{PlanScore, evaluate, finish, simulate_plan};
use super::tracker::{SimState, simulate_with};
use super::{DT, EvalScene, NUM_STATES};
use crate::geometry::{Obb, ego_footprint, obb_overlap, segment_intersects_obb};
use crate::scene::sample::*;

/// CIS/TIS sit on the 0.1 s grid over 4 s; the tracker shifts contact times by a step or so.
const TIME_FRACTION_TOL: f64 = 0.05;

fn score(sample: &Sample, plan: &[Pose; PLAN_STEPS]) -> PlanScore {
    let scene = EvalScene::new(sample).expect("fixture is valid");
    score_plan(&scene, &pdm_closed::build(&scene), plan)
}

fn unwrapped_headings(states: &[SimState]) -> Vec<f64> {
    let mut out = vec![states[0].pose.heading];
    for w in states.windows(2) {
        let last = *out.last().unwrap();
        out.push(last + super::interpolate::wrap_angle(w[1].pose.heading - w[0].pose.heading));
    }
    out
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Straight on at 4 m/s for 1 s, a 90° left turn taking `secs`, straight on again.
fn turn_plan(secs: f64) -> [Pose; PLAN_STEPS] {
    let (v, t0) = (4.0, 1.0);
    let r = v * secs / FRAC_PI_2;
    plan_from(|t| {
        if t <= t0 {
            Pose::new(v * t, 0.0, 0.0)
        } else if t <= t0 + secs {
            let th = FRAC_PI_2 * (t - t0) / secs;
            Pose::new(v * t0 + r * th.sin(), r * (1.0 - th.cos()), th)
        } else {
            Pose::new(v * t0 + r, r + v * (t - t0 - secs), FRAC_PI_2)
        }
    })
}

#[test]
fn a_sharp_turn_fails_the_window_5_yaw_rate_that_a_global_fit_smooths_away() {
    // NAVSIM: `_extract_ego_yaw_rate` drops its window, so the yaw rate is the window-5
    // quadratic Savitzky–Golay derivative of the unwrapped heading.
    let scene = EvalScene::new(&straight_road(4.0, 15.0)).unwrap();
    for secs in [1.2, 1.4, 1.6] {
        let states = simulate_plan(&scene, &turn_plan(secs));
        let h = unwrapped_headings(&states);
        let navsim = max_abs(&navsim_ref::savgol(&h, 5, 2, 1, DT));
        let global = max_abs(&navsim_ref::savgol(&h, NUM_STATES, 2, 1, DT));
        assert!(navsim >= MAX_ABS_YAW_RATE && global < MAX_ABS_YAW_RATE, "{secs} s: {navsim} vs {global}");
        let v = comfort_violations(&states);
        assert!(v.contains(&"yaw_rate"), "{secs} s turn: {v:?}");
        assert_eq!(super::metrics::comfort::comfort(&states), 0.0);
    }
}

/// From 10 m/s, braking at 5.5 m/s² to a stop (1.82 s), then standing.
fn braking_plan() -> [Pose; PLAN_STEPS] {
    let stop = 10.0 / 5.5;
    plan_from(|t| {
        let t = t.min(stop);
        Pose::new(10.0 * t - 2.75 * t * t, 0.0, 0.0)
    })
}

#[test]
fn navsims_speed_fit_is_reproduced_and_keeps_a_5_5_braking_plan_comfortable() {
    let reference = reference_poses(Pose::default(), &braking_plan());
    // The fit against a dense reconstruction of NAVSIM's matrices (the banded matrix with its
    // overwritten superdiagonal).
    let (speed, _) = fit_speed_and_curvature(&reference, DT, SpeedFit::Navsim);
    let dense = navsim_ref::navsim_speed_profile(&reference, DT, JERK_PENALTY);
    let worst = speed.iter().zip(&dense).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(worst < 1e-9, "speed profiles differ by {worst}");
    // NAVSIM penalises acceleration size: the reference decelerates gently; the intended jerk
    // penalty follows the braking closely and the tracked ego brakes past NAVSIM's bound.
    let init = SimState { speed: 10.0, ..Default::default() };
    let navsim = simulate_with(&reference, init, SpeedFit::Navsim);
    let jerk = simulate_with(&reference, init, SpeedFit::Jerk);
    let lon = |s: &[SimState; NUM_STATES]| {
        let ax: Vec<f64> = s.iter().map(|x| x.accel).collect();
        navsim_ref::savgol(&ax, NUM_STATES, 2, 0, DT).into_iter().fold(f64::INFINITY, f64::min)
    };
    assert!(lon(&navsim) > MIN_LON_ACCEL && lon(&jerk) < MIN_LON_ACCEL, "{} {}", lon(&navsim), lon(&jerk));
    assert!(comfort_violations(&navsim).is_empty(), "{:?}", comfort_violations(&navsim));
    assert!(comfort_violations(&jerk).contains(&"lon_accel"));
}

#[test]
fn ttc_sees_a_collision_that_only_the_fifth_second_of_agent_future_shows() {
    // Ego at 10 m/s, a car 24 m ahead at 5 m/s: the 0.9 s projection of state k reaches the car
    // when 5 (t + 0.9) ≥ 24, i.e. from t = 3.9 s, at frame k + 9 = 48 (4.8 s); contact itself
    // (4.8 s) is past the horizon.
    let mut s = straight_road(10.0, 15.0);
    add_car_ahead(&mut s, 24.0, 0.0, 5.0);
    let r = score(&s, &constant_speed_plan(10.0));
    assert_eq!((r.nc, r.ttc), (1.0, 0.0), "{r:?}");
    assert!((r.tis - 3.9 / 4.0).abs() < TIME_FRACTION_TOL, "{r:?}");
    // A set written before agents carried 5 s: the last second is absent, nothing to see.
    let mut short = s.clone();
    short.agents[0].states.truncate(NUM_FRAMES);
    assert_eq!(score(&short, &constant_speed_plan(10.0)).ttc, 1.0);
}

#[test]
fn a_track_overlapping_the_ego_at_t0_is_a_collision_and_pdm_closed_drives_on() {
    // A parked car over the ego's front-left corner at t = 0. NAVSIM's scoring observation
    // ignores nothing: the ego (moving) meets a stopped track, at fault, NC 0 at state 0.
    let mut s = straight_road(8.0, 15.0);
    add_track(&mut s, AgentClass::Vehicle, Pose::new(ego::REAR_AXLE_TO_FRONT + 1.5, 1.5, 0.3), 0.0, 4.5, 1.9);
    let scene = EvalScene::new(&s).unwrap();
    let first = Obb::centered(s.agents[0].states[T0].pose, 4.5, 1.9);
    assert!(obb_overlap(&first, &ego_footprint(Pose::default())));
    let r = score(&s, &constant_speed_plan(8.0));
    assert_eq!((r.nc, r.cis), (0.0, 0.0), "{r:?}");
    // PDM-Closed's own observation ignores what the ego starts on (its "collided" tracks): no
    // leader, so its fastest policy drives on at the speed limit.
    let (obs, _) = forecast::forecast(&scene);
    assert!(obs.tracks[0].ignored);
    let reference = pdm_closed::build(&scene);
    assert!(reference.metrics.progress > 8.0 * 4.0 * 0.9, "{:?}", reference.metrics);
}

/// The first state whose footprint meets `track`'s box, with that box.
fn first_contact(states: &[SimState; NUM_STATES], track: &Agent) -> Option<(usize, Obb)> {
    (0..NUM_STATES).find_map(|k| {
        let st = track.at(T0 + k)?;
        let b = Obb::centered(st.pose, track.length, track.width);
        obb_overlap(&ego_footprint(states[k].pose), &b).then_some((k, b))
    })
}

#[test]
fn a_car_standing_at_t0_that_rear_ends_the_ego_is_a_stopped_track() {
    // Ego at 2 m/s; a car standing 3 m behind its rear bumper starts at 3 m/s² and runs into it.
    let mut s = straight_road(2.0, 15.0);
    let x0 = -ego::REAR_AXLE_TO_REAR - 3.0 - 2.25;
    add_trajectory(&mut s, AgentClass::Vehicle, 4.5, 1.9, |t| {
        let tt = t.max(0.0);
        AgentState { present: true, pose: Pose::new(x0 + 1.5 * tt * tt, 0.0, 0.0), vx: 3.0 * tt, vy: 0.0 }
    });
    let scene = EvalScene::new(&s).unwrap();
    let plan = constant_speed_plan(2.0);
    let states = simulate_plan(&scene, &plan);
    let (k, b) = first_contact(&states, &s.agents[0]).expect("the car catches the ego");
    // NAVSIM's typing: the ego moves, the track was stopped when it first appeared (t = 0):
    // STOPPED_TRACK, at fault, NC 0 from state k.
    assert!(states[k].speed_magnitude() > 0.05 && s.agents[0].states[T0].vx <= TRACK_STOPPED_SPEED);
    assert!(is_behind(states[k].pose, [b.cx, b.cy]), "it hits from behind");
    let r = score(&s, &plan);
    assert_eq!(r.nc, 0.0, "{r:?}");
    assert!((r.cis - k as f64 * DT / 4.0).abs() < 1e-9, "{r:?} vs contact at state {k}");
}

#[test]
fn a_moving_car_that_has_stopped_when_grazed_is_not_a_stopped_track() {
    // Ego at 8 m/s in its lane. A car in the left lane, level with it at 8 m/s, brakes at
    // 8 m/s² while drifting right, and stops at t = 1 s with 5 cm over the ego's side.
    let mut s = straight_road(8.0, 15.0);
    add_trajectory(&mut s, AgentClass::Vehicle, 4.5, 1.9, |t| {
        let tt = t.clamp(0.0, 1.0);
        let (x, vx) = (3.0 + 8.0 * tt - 4.0 * tt * tt, 8.0 - 8.0 * tt);
        let (y, vy) = (LANE_WIDTH - 1.45 * tt, if (0.0..1.0).contains(&t) { -1.45 } else { 0.0 });
        let x = if t < 0.0 { 3.0 + 8.0 * t } else { x };
        AgentState { present: true, pose: Pose::new(x, y, 0.0), vx: if t < 0.0 { 8.0 } else { vx }, vy }
    });
    let scene = EvalScene::new(&s).unwrap();
    let plan = constant_speed_plan(8.0);
    let states = simulate_plan(&scene, &plan);
    let (k, b) = first_contact(&states, &s.agents[0]).expect("the car's side meets the ego's");
    let st = s.agents[0].at(T0 + k).unwrap();
    assert!(st.vx.hypot(st.vy) <= TRACK_STOPPED_SPEED, "stopped when grazed");
    // NAVSIM's typing: not stopped (8 m/s at its first appearance), not behind, not on the
    // front bumper: lateral, and the ego is in one lane and on the road: not at fault.
    let fp = ego_footprint(states[k].pose);
    let c = fp.corners();
    let centre = [b.cx, b.cy];
    assert!(!is_behind(states[k].pose, centre) && !segment_intersects_obb(c[0], c[1], &b));
    let r = score(&s, &plan);
    assert_eq!(r.nc, 1.0, "{r:?}");
}

#[test]
fn pdm_closed_ranks_against_the_constant_velocity_forecast_not_the_logged_future() {
    // A leader 20 m ahead at 10 m/s at t = 0 that brakes to a stop by t = 2 s. Forecast at
    // constant velocity, it never slows; in the log it stops in the ego's lane.
    let mut s = straight_road(10.0, 12.0);
    let x0 = ego::REAR_AXLE_TO_FRONT + 20.0 + 2.25;
    let leader = |t: f64| {
        let tt = t.clamp(0.0, 2.0);
        let x = if t < 0.0 { x0 + 10.0 * t } else { x0 + 10.0 * tt - 2.5 * tt * tt };
        let vx = if t < 0.0 { 10.0 } else { 10.0 - 5.0 * tt };
        AgentState { present: true, pose: Pose::new(x, 0.0, 0.0), vx, vy: 0.0 }
    };
    add_trajectory(&mut s, AgentClass::Vehicle, 4.5, 1.9, leader);
    let scene = EvalScene::new(&s).unwrap();
    let reference = pdm_closed::build(&scene);
    // NAVSIM's rule, derived on a rewritten sample: every agent moves on from its t = 0 state
    // at constant velocity along its heading, held over 0.2 s, and the proposals are ranked by
    // their PDMS against that.
    let mut cv = s.clone();
    for a in &mut cv.agents {
        let s0 = a.states[T0];
        for (f, st) in a.states.iter_mut().enumerate() {
            let t = if f >= T0 { 0.2 * ((f - T0) / 2) as f64 } else { 0.0 };
            let speed = s0.vx.hypot(s0.vy);
            let (sin, cos) = s0.pose.heading.sin_cos();
            *st = AgentState {
                pose: Pose { x: s0.pose.x + cos * speed * t, y: s0.pose.y + sin * speed * t, ..s0.pose },
                ..s0
            };
        }
    }
    let rank = |sample: &Sample| {
        let sc = EvalScene::new(sample).unwrap();
        let (obs, ignored) = forecast::forecast(&scene);
        let metrics: Vec<_> = pdm_closed::proposals(&scene, &obs, &ignored)
            .iter()
            .map(|p| evaluate(&sc, &simulate_with(p, scene.init, SpeedFit::Navsim)))
            .collect();
        let best = metrics.iter().map(|m| m.weighted_progress()).fold(0.0, f64::max);
        let scores: Vec<f64> = metrics.iter().map(|m| finish(m, best).pdms).collect();
        (0..scores.len()).fold(0, |b, i| if scores[i] > scores[b] { i } else { b })
    };
    assert_eq!(reference.proposal, rank(&cv), "NAVSIM's choice");
    assert_ne!(rank(&cv), rank(&s), "the logged future would choose another proposal");
}

#[test]
fn intersections_come_from_the_maps_polygons_not_lane_flags() {
    // NAVSIM asks `is_in_layer(rear axle, INTERSECTION)`: the map's intersection polygons. A
    // lane flagged as a connector without a polygon is no intersection; with a polygon over
    // x in [10, 20], exactly the states whose rear axle is inside it are.
    let mut s = straight_road(10.0, 15.0);
    s.map.lanes[0].in_intersection = true;
    let plan = constant_speed_plan(10.0);
    let scene = EvalScene::new(&s).unwrap();
    let states = simulate_plan(&scene, &plan);
    let fp = std::array::from_fn(|k| ego_footprint(states[k].pose));
    assert!(ego_areas(&scene, &states, &fp).iter().all(|a| !a.in_intersection));
    let (lo, hi) = (10.05, 19.95);
    s.map.intersections.push(Polygon { exterior: vec![[lo, -5.0], [hi, -5.0], [hi, 5.0], [lo, 5.0]], holes: vec![] });
    let scene = EvalScene::new(&s).unwrap();
    let areas = ego_areas(&scene, &states, &fp);
    for k in 0..NUM_STATES {
        let x = states[k].pose.x;
        assert_eq!(areas[k].in_intersection, x > lo && x < hi, "state {k} at x = {x}");
    }
}

#[test]
fn the_logged_lateral_velocity_and_acceleration_enter_speed_and_jerk_at_t0() {
    // Standing longitudinally but sliding sideways at 0.1 m/s: NAVSIM's ego speed is
    // hypot(v_x, v_y) = 0.1 > 0.05, so meeting a stopped car is a stopped-track collision (at
    // fault), not a stopped-ego one.
    let mut s = straight_road(0.0, 15.0);
    s.ego[T0].lateral_velocity = 0.1;
    let init = SimState::from_log(&s.ego[T0]);
    assert!((init.speed_magnitude() - 0.1).abs() < 1e-12 && init.speed == 0.0);
    let parked = Track { id: 1, is_agent: true, stopped: true, heading: 0.0, vx: 0.0, vy: 0.0, ignored: false };
    let b = TrackBox { track: 0, obb: Obb::centered(Pose::new(3.0, 1.5, 0.0), 4.5, 1.9) };
    let fp = ego_footprint(init.pose);
    assert_eq!(collision_type(&init, &fp, &parked, &b), CollisionType::StoppedTrack);
    let still = SimState { lateral_velocity: 0.0, ..init };
    assert_eq!(collision_type(&still, &fp, &parked, &b), CollisionType::StoppedEgo);
    // A lateral acceleration at t = 0 alone (the plan drives straight): NAVSIM's jerk filters
    // |a| = hypot(a_x, a_y) with window 8, then differentiates the global quadratic. A single
    // state moves that derivative little, so it takes 45 m/s² to break the 8.37 m/s³ bound.
    let mut states = [SimState { speed: 5.0, ..Default::default() }; NUM_STATES];
    states[0].lateral_accel = 45.0;
    let mag: Vec<f64> = states.iter().map(|x| x.accel.hypot(x.lateral_accel)).collect();
    let jerk = navsim_ref::savgol(&navsim_ref::savgol(&mag, 8, 2, 0, DT), NUM_STATES, 2, 1, DT);
    assert!(max_abs(&jerk) >= super::metrics::comfort::MAX_ABS_JERK, "{}", max_abs(&jerk));
    assert!(comfort_violations(&states).contains(&"jerk"));
    states[0].lateral_accel = 0.0;
    assert!(comfort_violations(&states).is_empty());
}

/// `straight_road` with its route replaced by two joined lanes (issue 17): A from (0, 0) to
/// (10, 0) and on to (20, 10), B from (20, 10) to (20, 20), no neighbours (so that the route's
/// roadblocks hold A and B alone and the search of issue 24 starts on A).
fn bent_route() -> EvalScene {
    let mut s = straight_road(5.0, 15.0);
    let lane = |id: u64, pts: Vec<Point>| Lane {
        id,
        left_boundary: pts.iter().map(|p| [p[0], p[1] + LANE_WIDTH / 2.0]).collect(),
        right_boundary: pts.iter().map(|p| [p[0], p[1] - LANE_WIDTH / 2.0]).collect(),
        centerline: pts,
        left_neighbor: None,
        right_neighbor: None,
        ..s.map.lanes[0].clone()
    };
    let (mut a, mut b) =
        (lane(10, vec![[0.0, 0.0], [10.0, 0.0], [20.0, 10.0]]), lane(11, vec![[20.0, 10.0], [20.0, 20.0]]));
    (a.successors, b.predecessors) = (vec![11], vec![10]);
    s.map.lanes.extend([a, b]);
    s.map.route = vec![10, 11];
    EvalScene::new(&s).expect("fixture is valid")
}

fn assert_pose(p: Pose, x: f64, y: f64, heading: f64, what: &str) {
    let close = (p.x - x).abs() < 1e-9 && (p.y - y).abs() < 1e-9;
    assert!(close && super::interpolate::wrap_angle(p.heading - heading).abs() < 1e-9, "{what}: {p:?}");
}

#[test]
fn path_headings_are_vertex_headings_interpolated_along_the_path() {
    // NAVSIM concatenates each lane's discrete path (issue 24): A's (0, 0), (10, 0), (20, 10)
    // then B's (20, 10), (20, 20), the join twice, at arc lengths 0, 10, 10 + 10√2 (twice),
    // 20 + 10√2. Within a lane each vertex has its outgoing segment's heading, the last the one
    // before (nuPlan's `compute_linestring_heading`): 0, π/4, π/4, then B's π/2, π/2.
    // `PDMPath.interpolate` clips s to [1e-5, length] and interpolates x, y and the unwrapped
    // heading linearly in s, so the heading at s on a segment is h_i + (s - s_i)/len (h_i+1 - h_i).
    use std::f64::consts::{FRAC_PI_4, FRAC_PI_8, PI};
    let route = bent_route().route;
    let join = 10.0 + 10.0 * 2f64.sqrt();
    assert_eq!(route.headings.len(), 5, "each lane's points, the join's twice");
    // Halfway along the first segment: halfway from 0 to π/4 (a heading per segment said 0).
    assert_pose(route.pose_at_clamped(5.0), 5.0, 0.0, FRAC_PI_8, "s 5");
    // A's last segment keeps π/4 to its end (joined as one line, the join's π/2 bent it).
    assert_pose(route.pose_at_clamped(10.0 + 5.0 * 2f64.sqrt()), 15.0, 5.0, FRAC_PI_4, "mid A");
    let r = std::f64::consts::FRAC_1_SQRT_2;
    assert_pose(route.pose_at_clamped(join - 1.0), 20.0 - r, 10.0 - r, FRAC_PI_4, "1 m before the join");
    assert_pose(route.pose_at_clamped(join + 5.0), 20.0, 15.0, FRAC_PI_2, "on B");
    assert_pose(route.pose_at_clamped(-3.0), 1e-5, 0.0, FRAC_PI_4 * 1e-6, "clipped to 1e-5");
    assert_pose(route.pose_at_clamped(100.0), 20.0, 20.0, FRAC_PI_2, "clipped to the end");
    // Headings π - 0.1 then -π + 0.1 at the vertices: unwrapped, halfway is π, not 0.
    let (a, b) = (PI - 0.1, 0.1 - PI);
    let p1 = [10.0 * a.cos(), 10.0 * a.sin()];
    let u = Path::new([[0.0, 0.0], p1, [p1[0] + 10.0 * b.cos(), p1[1] + 10.0 * b.sin()]]).unwrap();
    assert_pose(u.pose_at_clamped(5.0), 5.0 * a.cos(), 5.0 * a.sin(), PI, "across ±π");
}

#[test]
fn offset_paths_move_each_vertex_along_its_headings_normal_and_keep_the_heading() {
    // NAVSIM's `parallel_discrete_path`: (x, y, θ) → (x + d cos(θ + π/2), y + d sin(θ + π/2), θ).
    // With d = 1 on `bent_route` (headings 0, π/4, π/4, π/2, π/2; r = √2/2): (0, 1), (10 - r, r),
    // (20 - r, 10 + r), (19, 10), (19, 20). The bisector rule put (10, 0) at (10 - sin π/8,
    // cos π/8) = (9.617, 0.924).
    use std::f64::consts::FRAC_PI_4;
    let offset = bent_route().route.offset(1.0);
    let r = std::f64::consts::FRAC_1_SQRT_2;
    let want = [[0.0, 1.0], [10.0 - r, r], [20.0 - r, 10.0 + r], [19.0, 10.0], [19.0, 20.0]];
    assert_eq!(offset.points.len(), want.len());
    for (p, w) in offset.points.iter().zip(want) {
        assert!((p[0] - w[0]).abs() < 1e-12 && (p[1] - w[1]).abs() < 1e-12, "{p:?} against {w:?}");
    }
    let headings = [0.0, FRAC_PI_4, FRAC_PI_4, FRAC_PI_2, FRAC_PI_2];
    assert!(offset.headings.iter().zip(headings).all(|(h, w)| (h - w).abs() < 1e-12), "{:?}", offset.headings);
    // The offset path's own arc lengths (Python: math.dist of consecutive points above):
    // 9.297507774339097, then 10√2. Halfway along the first the heading is halfway between its
    // vertices' (π/8); along the second both vertices hold π/4.
    let mid = |a: Point, b: Point| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
    let [x, y] = mid(want[0], want[1]);
    assert_pose(offset.pose_at_clamped(9.297507774339097 / 2.0), x, y, std::f64::consts::FRAC_PI_8, "first segment");
    let [x, y] = mid(want[1], want[2]);
    assert_pose(offset.pose_at_clamped(9.297507774339097 + 5.0 * 2f64.sqrt()), x, y, FRAC_PI_4, "second segment");
    // To the right, (10, 0) moves to (10 + r, -r).
    let right = bent_route().route.offset(-1.0);
    assert!((right.points[1][0] - 10.0 - r).abs() < 1e-12 && (right.points[1][1] + r).abs() < 1e-12);
}
