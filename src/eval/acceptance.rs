//! One test per metric on hand-built scenes (`fixtures`): each builds a situation, scores a
//! plan end to end (interpolation, tracking, metrics, PDM-Closed normalisation) and checks the
//! sub-score the situation is about.

use super::fixtures::*;
use super::pdm_closed::build;
use super::pdm_closed::score_plan;
use super::score::{PlanScore, simulate_plan};
use super::{EvalScene, metrics::comfort::comfort_violations};
use crate::scene::sample::{AgentClass, PLAN_STEPS, Pose, Sample};

/// CIS/TIS are on a 0.1 s grid over 4 s, and the tracker smooths contact times a little.
const TIME_FRACTION_TOL: f64 = 0.05;

fn score(sample: &Sample, plan: &[Pose; PLAN_STEPS]) -> PlanScore {
    let scene = EvalScene::new(sample).expect("fixture is valid");
    let reference = build(&scene);
    score_plan(&scene, &reference, plan)
}

#[test]
fn rear_ending_a_moving_car_is_an_at_fault_collision() {
    let mut s = straight_road(15.0, 15.0);
    add_car_ahead(&mut s, 18.0, 0.0, 5.0);
    let r = score(&s, &constant_speed_plan(15.0));
    assert_eq!(r.nc, 0.0, "{r:?}");
    assert_eq!(r.pdms, 0.0);
    // Contact when 10 m/s of closing eat the 18 m gap: t = 1.8 s.
    assert!((r.cis - 1.8 / 4.0).abs() < TIME_FRACTION_TOL, "{r:?}");
}

#[test]
fn hitting_a_parked_static_object_costs_half() {
    let mut s = straight_road(10.0, 15.0);
    add_track(&mut s, AgentClass::StaticObject, Pose::new(ego_front_plus(25.0) + 0.5, 0.0, 0.0), 0.0, 1.0, 1.0);
    let r = score(&s, &constant_speed_plan(10.0));
    assert_eq!(r.nc, 0.5, "{r:?}");
    assert_eq!(r.dac, 1.0);
    assert!(r.pdms > 0.0 && r.pdms <= 0.5);
}

fn ego_front_plus(gap: f64) -> f64 {
    crate::scene::sample::ego::REAR_AXLE_TO_FRONT + gap
}

#[test]
fn a_car_rear_ending_a_stopped_ego_is_not_the_ego_fault() {
    let mut s = straight_road(0.0, 15.0);
    add_track(&mut s, AgentClass::Vehicle, Pose::new(-20.0, 0.0, 0.0), 8.0, 4.5, 1.9);
    let r = score(&s, &[Pose::default(); PLAN_STEPS]);
    assert_eq!(r.nc, 1.0, "{r:?}");
}

#[test]
fn leaving_the_road_fails_drivable_area_compliance() {
    let s = straight_road(10.0, 15.0);
    let veer = plan_from(|t| Pose::new(10.0 * t, -0.4 * t * t, -0.08 * t));
    let r = score(&s, &veer);
    assert_eq!(r.dac, 0.0, "{r:?}");
    assert_eq!(r.pdms, 0.0);
    let stay = score(&s, &constant_speed_plan(10.0));
    assert_eq!(stay.dac, 1.0);
}

#[test]
fn a_harsh_stop_is_uncomfortable() {
    let s = straight_road(15.0, 15.0);
    let stop = plan_from(|t| {
        let t = t.min(1.5);
        Pose::new(15.0 * t - 5.0 * t * t, 0.0, 0.0)
    });
    let scene = EvalScene::new(&s).unwrap();
    let v = comfort_violations(&simulate_plan(&scene, &stop));
    assert!(!v.is_empty());
    assert_eq!(score(&s, &stop).comfort, 0.0, "violations {v:?}");
    assert_eq!(score(&s, &constant_speed_plan(15.0)).comfort, 1.0);
}

#[test]
fn closing_fast_on_a_leader_fails_ttc_before_the_collision() {
    let mut s = straight_road(15.0, 15.0);
    add_car_ahead(&mut s, 30.0, 0.0, 5.0);
    let r = score(&s, &constant_speed_plan(15.0));
    assert_eq!(r.ttc, 0.0, "{r:?}");
    // The 0.9 s projection closes 9 m of the 30 m gap early: infraction at 2.1 s, contact 3 s.
    assert!((r.tis - 2.1 / 4.0).abs() < TIME_FRACTION_TOL, "{r:?}");
    assert!(r.tis < r.cis);
    // The same leader at our speed is no threat.
    let mut calm = straight_road(15.0, 15.0);
    add_car_ahead(&mut calm, 30.0, 0.0, 15.0);
    assert_eq!(score(&calm, &constant_speed_plan(15.0)).ttc, 1.0);
}

#[test]
fn standing_still_while_pdm_closed_drives_makes_no_progress() {
    let s = straight_road(0.0, 15.0);
    let scene = EvalScene::new(&s).unwrap();
    let reference = build(&scene);
    assert!(reference.metrics.progress > 5.0, "{:?}", reference.metrics);
    let r = score_plan(&scene, &reference, &[Pose::default(); PLAN_STEPS]);
    assert_eq!(r.ep, 0.0, "{r:?}");
    assert_eq!((r.nc, r.dac, r.ttc, r.comfort), (1.0, 1.0, 1.0, 1.0));
    assert!((r.pdms - 7.0 / 12.0).abs() < 1e-12);
}

#[test]
fn log_replay_of_a_clean_scene_scores_one_everywhere() {
    let mut s = straight_road(10.0, 10.0);
    add_car_ahead(&mut s, 40.0, 0.0, 10.0);
    add_car_ahead(&mut s, -2.0, LANE_WIDTH, 9.0);
    let r = score(&s, &s.expert_plan());
    assert_eq!((r.nc, r.dac, r.ttc, r.comfort, r.cis, r.tis), (1.0, 1.0, 1.0, 1.0, 1.0, 1.0), "{r:?}");
    assert!(r.ep > 1.0 - 1e-6 && r.pdms > 1.0 - 1e-6, "{r:?}");
}

/// A car alongside in the left lane, drifting right into the ego's lane at `vy` m/s.
fn drifting_neighbour(vy: f64) -> Sample {
    let mut s = straight_road(10.0, 10.0);
    add_track(&mut s, AgentClass::Vehicle, Pose::new(-0.5, LANE_WIDTH, 0.0), 10.0, 4.5, 1.9);
    for (f, st) in s.agents[0].states.iter_mut().enumerate() {
        st.pose.y = LANE_WIDTH + vy * time_of(f);
        st.vy = vy;
    }
    s
}

#[test]
fn a_side_swipe_is_the_ego_fault_only_while_it_straddles_lanes() {
    // Staying in lane: the neighbour hits the ego's side, not its front: not at fault.
    let r = score(&drifting_neighbour(-0.5), &constant_speed_plan(10.0));
    assert_eq!(r.nc, 1.0, "{r:?}");
    // Drifting left across the lane line into the same neighbour: at fault.
    let drift = plan_from(|t| Pose::new(10.0 * t, (0.6 * t).min(1.2), 0.0));
    let r = score(&drifting_neighbour(-0.3), &drift);
    assert_eq!(r.nc, 0.0, "{r:?}");
}
