//! NAVSIM v2's EPDMS, a test per metric on hand-built scenes with hand-computed values: the
//! driving direction on a wrong-way segment, a red-light run, lane keeping, history comfort,
//! two-frame extended comfort, v2's EP and TTC horizon, the human penalty filter, and the
//! combination.

use super::epdms::{EpdmsScore, HumanFilter, evaluate_v2, finish_v2, score_plan_epdms};
use super::fixtures::*;
use super::metrics::comfort::two_frame_extended_comfort;
use super::pdm_closed::score_plan;
use super::pdm_closed::{self, Metric};
use super::scene::HISTORY_COMFORT_FROM;
use super::score::{footprints, simulate_plan};
use super::tracker::SimState;
use super::{DT, EvalScene, NUM_STATES};
use crate::geometry::ego_footprint;
use crate::geometry::polygon::ring_intersects_obb;
use crate::scene::sample::*;

fn epdms(sample: &Sample, plan: &[Pose; PLAN_STEPS]) -> EpdmsScore {
    let scene = EvalScene::new(sample).expect("fixture is valid");
    let reference = pdm_closed::build_with(&scene, Metric::Epdms);
    score_plan_epdms(&scene, reference.epdms.as_ref().expect("built"), plan)
}

/// Into the lane on the left over the first second (smoothstep), then straight on, at `v`.
fn swing_left(v: f64) -> [Pose; PLAN_STEPS] {
    plan_from(|t| {
        let u = t.min(1.0);
        Pose::new(v * t, LANE_WIDTH * u * u * (3.0 - 2.0 * u), 0.0)
    })
}

/// States driving straight on at `v` along the oncoming lane (y = `LANE_WIDTH`).
fn wrong_way(v: f64) -> [SimState; NUM_STATES] {
    std::array::from_fn(|k| SimState {
        pose: Pose::new(v * DT * k as f64, LANE_WIDTH, 0.0),
        speed: v,
        ..Default::default()
    })
}

#[test]
fn driving_on_the_oncoming_lane_fails_driving_direction_by_distance_per_second() {
    // With the footprint centre off the route's lanes at every state, each 0.1 s step adds
    // 0.1 v; a 1 s window holds 11 states, i.e. the 10 steps between them and the step into
    // its first: 1.1 v. Below 2 m: 1; below 6 m: 0.5; else 0.
    let scene = EvalScene::new(&two_way_road(10.0, 15.0)).unwrap();
    let mut seen = Vec::new();
    for v in [10.0, 3.0, 1.5] {
        let window = 1.1 * v;
        let expect = if window < 2.0 {
            1.0
        } else if window < 6.0 {
            0.5
        } else {
            0.0
        };
        seen.push(expect);
        assert_eq!(evaluate_v2(&scene, &wrong_way(v)).ddc, expect, "{v} m/s");
    }
    assert_eq!(seen, [0.0, 0.5, 1.0], "the speeds cover the three outcomes");
    // The same states on a road whose left lane is driven our way are compliant.
    let same_way = EvalScene::new(&straight_road(10.0, 15.0)).unwrap();
    assert_eq!(evaluate_v2(&same_way, &wrong_way(10.0)).ddc, 1.0);
    // End to end: a plan swinging into the oncoming lane at 10 m/s, the rule applied to its
    // simulated footprints by hand.
    let plan = swing_left(10.0);
    let states = simulate_plan(&scene, &plan);
    let lane1 = scene.lanes.iter().find(|l| l.id == 1).unwrap();
    let fp = footprints(&states);
    let step: Vec<f64> = (0..NUM_STATES)
        .map(|k| {
            if k > 0 && !lane1.contains([fp[k].cx, fp[k].cy]) {
                (fp[k].cx - fp[k - 1].cx).hypot(fp[k].cy - fp[k - 1].cy)
            } else {
                0.0
            }
        })
        .collect();
    let worst = (0..NUM_STATES).map(|k| step[k.saturating_sub(10)..=k].iter().sum::<f64>()).fold(0.0, f64::max);
    let expect = if worst < 2.0 {
        1.0
    } else if worst < 6.0 {
        0.5
    } else {
        0.0
    };
    assert_eq!(epdms(&two_way_road(10.0, 15.0), &plan).ddc, expect, "worst window {worst} m");
}

#[test]
fn running_a_red_light_fails_traffic_light_compliance() {
    // The connector spans x ∈ [40, 60]; at 10 m/s the front bumper (4.049 m ahead of the rear
    // axle) reaches it at t ≈ 3.6 s. The logged expert stops for it.
    let red = signalled_road(10.0, 15.0, SignalState::Red);
    let run = epdms(&red, &constant_speed_plan(10.0));
    assert_eq!((run.tlc, run.epdms), (0.0, 0.0), "{run:?}");
    // Stopping with the front bumper 3 m short of it (as the log does), or a green light:
    // compliant.
    assert_eq!(epdms(&red, &red.expert_plan()).tlc, 1.0);
    let green = signalled_road(10.0, 15.0, SignalState::Green);
    assert_eq!(epdms(&green, &constant_speed_plan(10.0)).tlc, 1.0);
}

#[test]
fn pdm_closed_stops_for_a_red_light_on_its_route() {
    // NAVSIM's generator treats a red connector of the route as a standing leader.
    let red = signalled_road(10.0, 15.0, SignalState::Red);
    let scene = EvalScene::new(&red).unwrap();
    let r = pdm_closed::build_with(&scene, Metric::Epdms);
    let ring = red.map.lanes.iter().find(|l| l.id == 3).unwrap().ring();
    for states in [&r.states, &r.epdms.as_ref().unwrap().closed.states] {
        assert!(states.iter().all(|s| !ring_intersects_obb(&ring, &ego_footprint(s.pose))));
    }
    let green = EvalScene::new(&signalled_road(10.0, 15.0, SignalState::Green)).unwrap();
    let g = pdm_closed::build(&green);
    assert!(g.metrics.progress > r.metrics.progress + 10.0, "{:?} vs {:?}", g.metrics, r.metrics);
}

/// 0.8 m to the left of the centreline from 0.5 s for `secs`, back by 0.5 s later.
fn offset_plan(secs: f64) -> [Pose; PLAN_STEPS] {
    plan_from(|t| {
        let y = if t < 0.5 || t > 0.5 + secs + 0.5 { 0.0 } else { 0.8 };
        Pose::new(10.0 * t, y, 0.0)
    })
}

/// The longest run of states whose footprint centre is more than 0.5 m off y = 0 (the
/// centreline), skipping states whose centre is in `skip`'s x range.
fn longest_run(states: &[SimState; NUM_STATES], skip: Option<(f64, f64)>) -> usize {
    let (mut run, mut best) = (0, 0);
    for f in footprints(states) {
        if skip.is_some_and(|(a, b)| f.cx > a && f.cx < b) {
            continue;
        }
        run = if f.cy.abs() > 0.5 { run + 1 } else { 0 };
        best = best.max(run);
    }
    best
}

#[test]
fn lane_keeping_fails_two_seconds_off_the_centreline_outside_intersections() {
    let road = straight_road(10.0, 15.0);
    let scene = EvalScene::new(&road).unwrap();
    for secs in [3.0, 1.0] {
        let plan = offset_plan(secs);
        let run = longest_run(&simulate_plan(&scene, &plan), None);
        let expect = if run >= 20 { 0.0 } else { 1.0 };
        assert_eq!(epdms(&road, &plan).lk, expect, "{secs} s off: run of {run} states");
    }
    assert_eq!(epdms(&road, &offset_plan(3.0)).lk, 0.0);
    // An intersection area over x ∈ [5, 25] breaks the run: its states neither count nor reset.
    let mut boxed = road.clone();
    boxed.map.intersections =
        vec![Polygon { exterior: vec![[5.0, -9.0], [25.0, -9.0], [25.0, 9.0], [5.0, 9.0]], holes: vec![] }];
    let plan = offset_plan(3.0);
    let run = longest_run(&simulate_plan(&scene, &plan), Some((5.0, 25.0)));
    assert_eq!(epdms(&boxed, &plan).lk, if run >= 20 { 0.0 } else { 1.0 }, "run {run}");
}

#[test]
fn history_comfort_sees_hard_braking_in_the_logged_past() {
    // The first 8 padded states are the logged ego at -1.5 ..= -0.8 s: braking at 6 m/s² there,
    // the window-8 quadratic through them is -6 everywhere, below -4.05: HC 0. The plan itself
    // (steady) is comfortable by v1's rule.
    let mut s = straight_road(10.0, 15.0);
    for f in T0 - HISTORY_COMFORT_FROM..T0 - HISTORY_COMFORT_FROM + 8 {
        s.ego[f].acceleration = -6.0;
    }
    let plan = constant_speed_plan(10.0);
    let r = epdms(&s, &plan);
    assert_eq!(r.hc, 0.0, "{r:?}");
    let scene = EvalScene::new(&s).unwrap();
    assert_eq!(score_plan(&scene, &pdm_closed::build(&scene), &plan).comfort, 1.0);
    assert_eq!(epdms(&straight_road(10.0, 15.0), &plan).hc, 1.0);
}

#[test]
fn extended_comfort_compares_the_overlap_of_consecutive_plans() {
    // Constant accelerations filter to themselves, their jerk and the yaw features are 0: the
    // RMS difference of |a| is the difference itself. 0.5 ≤ 0.7: comfortable; 3 > 0.7: not.
    let steady = |a: f64| [SimState { speed: 10.0, accel: a, ..Default::default() }; NUM_STATES];
    assert_eq!(two_frame_extended_comfort(&steady(0.0), &steady(-0.5), 5), 1.0);
    assert_eq!(two_frame_extended_comfort(&steady(0.0), &steady(-3.0), 5), 0.0);
    // Heading features are differences: a constant heading offset between the frames is none.
    let mut turned = steady(0.0);
    turned.iter_mut().for_each(|s| s.pose.heading = 0.7);
    assert_eq!(two_frame_extended_comfort(&steady(0.0), &turned, 5), 1.0);
    // Yawing at 0.2 rad/s in one plan only: RMS yaw-rate difference 0.2 > 0.1.
    let mut yawing = steady(0.0);
    yawing.iter_mut().enumerate().for_each(|(k, s)| s.pose.heading = 0.2 * k as f64 * DT);
    assert_eq!(two_frame_extended_comfort(&steady(0.0), &yawing, 5), 0.0);
    // With EC the weights sum to 16.
    let base = EpdmsScore {
        nc: 1.0,
        dac: 1.0,
        ddc: 1.0,
        tlc: 1.0,
        ep: 0.5,
        ttc: 1.0,
        lk: 1.0,
        hc: 1.0,
        ec: None,
        epdms: 0.0,
        progress: 0.0,
    };
    assert!((base.with_extended_comfort(0.0).epdms - (5.0 * 0.5 + 5.0 + 2.0 + 2.0) / 16.0).abs() < 1e-12);
}

#[test]
fn v2_progress_clips_and_ignores_the_multiplier_of_the_plan() {
    // A car 18 m ahead at 5 m/s: constant speed at 15 m/s hits it (NC 0). v1's EP weights its
    // progress by NC (0); v2's takes raw progress over the best weighted progress, clipped.
    let mut s = straight_road(15.0, 15.0);
    add_car_ahead(&mut s, 18.0, 0.0, 5.0);
    let scene = EvalScene::new(&s).unwrap();
    let reference = pdm_closed::build_with(&scene, Metric::Epdms);
    let v2 = reference.epdms.as_ref().unwrap();
    let plan = constant_speed_plan(15.0);
    let m = evaluate_v2(&scene, &simulate_plan(&scene, &plan));
    assert_eq!(m.nc, 0.0);
    let best = v2.closed.metrics.weighted_progress().max(m.weighted_progress());
    let expect = if best > 5.0 { (m.progress / best).clamp(0.0, 1.0) } else { 1.0 };
    let r = score_plan_epdms(&scene, v2, &plan);
    assert!(r.ep > 0.0 && (r.ep - expect).abs() < 1e-12, "{r:?} vs {expect}");
    assert_eq!(score_plan(&scene, &reference, &plan).ep, 0.0);
}

#[test]
fn v2_ttc_stops_at_state_31() {
    // The collision seen only in the fifth second (the first infraction is at state 39): v1
    // flags it, v2 checks states 0..=31 only.
    let mut s = straight_road(10.0, 15.0);
    add_car_ahead(&mut s, 24.0, 0.0, 5.0);
    let scene = EvalScene::new(&s).unwrap();
    let plan = constant_speed_plan(10.0);
    assert_eq!(score_plan(&scene, &pdm_closed::build(&scene), &plan).ttc, 0.0);
    assert_eq!(epdms(&s, &plan).ttc, 1.0);
}

#[test]
fn the_human_filter_forgives_what_the_logged_expert_fails_too() {
    // The logged expert leaves the road to the right (DAC 0); a plan that does the same is not
    // penalised for it: DAC counts 1, and the product is rebuilt with it.
    let mut s = straight_road(10.0, 15.0);
    for f in T0..NUM_FRAMES {
        let t = time_of(f);
        s.ego[f].pose = Pose::new(10.0 * t, -0.5 * t * t, -t * 0.1);
    }
    let scene = EvalScene::new(&s).unwrap();
    let human = HumanFilter::of(&scene);
    assert!(human.zero[1], "the expert leaves the road: {human:?}");
    let plan = s.expert_plan();
    let m = evaluate_v2(&scene, &simulate_plan(&scene, &plan));
    assert_eq!(m.dac, 0.0);
    let filtered = finish_v2(&m, m.weighted_progress().max(1.0), &human);
    assert_eq!(filtered.dac, 1.0);
    let expect = filtered.nc
        * filtered.ddc
        * filtered.tlc
        * (5.0 * filtered.ep + 5.0 * filtered.ttc + 2.0 * filtered.lk + 2.0 * filtered.hc)
        / 14.0;
    assert!(filtered.epdms > 0.0 && (filtered.epdms - expect).abs() < 1e-12, "{filtered:?}");
    // On the clean road the filter has nothing to forgive.
    let clean = EvalScene::new(&straight_road(10.0, 15.0)).unwrap();
    assert_eq!(HumanFilter::of(&clean), HumanFilter::default());
}

#[test]
fn epdms_combines_multipliers_and_the_weighted_sum_over_fourteen() {
    // The 3 m/s wrong-way states: DDC 0.5 and everything else 1 except EP and LK (3.5 m off
    // the centreline the whole time): EPDMS = 0.5 · (5 EP + 5 · 1 + 2 · 0 + 2 · 1) / 14.
    let scene = EvalScene::new(&two_way_road(3.0, 15.0)).unwrap();
    let m = evaluate_v2(&scene, &wrong_way(3.0));
    assert_eq!((m.nc, m.dac, m.ddc, m.tlc, m.ttc, m.lk, m.hc), (1.0, 1.0, 0.5, 1.0, 1.0, 0.0, 1.0), "{m:?}");
    let r = finish_v2(&m, 20.0, &HumanFilter::default());
    let ep = m.progress / 20.0;
    assert!((r.ep - ep).abs() < 1e-12);
    assert!((r.epdms - 0.5 * (5.0 * ep + 5.0 + 2.0) / 14.0).abs() < 1e-12 && r.ec.is_none(), "{r:?}");
}
