//! Time to collision within bound: at each state the footprint is pushed ahead at constant
//! speed and heading by 0, 0.3, 0.6 and 0.9 s and tested against the tracks at that later
//! frame. A hit counts when the track is ahead (within 30°), or is not behind while the ego
//! straddles lanes, is off-road or is in an intersection; other hits ignore that track from
//! then on. Standing ego states (below 5e-3 m/s) never count.

use super::areas::EgoArea;
use super::{centre, is_ahead, is_behind};
use crate::eval::scene::EvalScene;
use crate::eval::tracker::SimState;
use crate::eval::{DT, NUM_STATES};
use crate::geometry::{Obb, obb_overlap};

/// Look-ahead offsets in states (0, 0.3, 0.6, 0.9 s).
pub const PROJECTION_STEPS: [usize; 4] = [0, 3, 6, 9];
/// Below this speed the ego is standing and cannot be closing in.
pub const TTC_STOPPED_SPEED: f64 = 5e-3;

/// The TTC score and the first state index of an infraction.
pub fn time_to_collision(
    scene: &EvalScene,
    states: &[SimState; NUM_STATES],
    footprints: &[Obb; NUM_STATES],
    areas: &[EgoArea; NUM_STATES],
) -> (f64, Option<usize>) {
    let mut skip: Vec<bool> = scene.tracks.iter().map(|t| t.ignored).collect();
    let (mut score, mut first) = (1.0f64, None);
    for k in 0..NUM_STATES {
        let s = &states[k];
        let speed = s.speed.abs();
        if speed < TTC_STOPPED_SPEED {
            continue;
        }
        let (sin, cos) = s.pose.heading.sin_cos();
        let exposed = areas[k].exposed() || areas[k].in_intersection;
        for &ahead in &PROJECTION_STEPS {
            let kk = k + ahead;
            if kk >= NUM_STATES {
                break;
            }
            let shift = speed * DT * ahead as f64;
            let projected =
                Obb { cx: footprints[k].cx + cos * shift, cy: footprints[k].cy + sin * shift, ..footprints[k] };
            for b in &scene.boxes[kk] {
                if skip[b.track] || !obb_overlap(&projected, &b.obb) {
                    continue;
                }
                let c = centre(&b.obb);
                if is_ahead(s.pose, c) || (exposed && !is_behind(s.pose, c)) {
                    score = 0.0;
                    first.get_or_insert(k);
                } else {
                    skip[b.track] = true;
                }
            }
        }
    }
    (score, first)
}
