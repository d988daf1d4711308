//! Does a file agree with itself? Converted recordings can carry wrong metadata (a
//! `timeStepSize` off by a factor, orientations in another convention, a map that lacks the
//! area the vehicles drive in) and still parse; imported as they are, they give confident,
//! wrong scores. Three checks per file, each with a documented tolerance (docs/COMMONROAD.md,
//! with the values measured on the 42 NGSIM files):
//!
//! - **speed**: the speed implied by consecutive recorded positions against the recorded
//!   velocity, as the median ratio over the moving vehicles' state pairs and its spread;
//! - **heading**: the recorded orientation against the direction of motion of moving vehicles,
//!   as the share of state pairs where they differ by more than `HEADING_ANGLE`;
//! - **drivable**: the share of expert poses (every sample's plan steps) with a footprint
//!   corner off the sample's drivable region (the DAC rule), measured on the samples by
//!   `quality::check`, the very figure the import's summary reports;
//! - **states**: every vehicle state within what a road vehicle can do (speed, acceleration,
//!   heading rate), so that one corrupt state, which the medians above outvote, is caught too.
//!
//! A check with too few pairs to measure passes as not measured.

use super::document::{Document, Role};
use crate::scene::sample::AgentClass;

/// A pair of consecutive states counts when its recorded speed is at least this, m/s: slower,
/// video-tracking noise dominates the displacement.
pub const MOVING_SPEED: f64 = 2.0;
/// Fewer measured pairs than this and a check is not measured.
pub const MIN_PAIRS: usize = 20;
/// The speed check passes when the median ratio (implied / recorded) is within this factor of
/// 1, either way.
pub const SPEED_RATIO_TOL: f64 = 1.25;
/// ... and the spread of the ratios (interquartile range over the median) is at most this.
pub const SPEED_SPREAD_TOL: f64 = 0.25;
/// The direction of motion and the orientation disagree when they differ by more than this, rad
/// (45°).
pub const HEADING_ANGLE: f64 = std::f64::consts::FRAC_PI_4;
/// The heading check passes when at most this share of moving pairs disagree.
pub const HEADING_SHARE_TOL: f64 = 0.1;
/// The drivable check passes when at most this share of expert poses have a footprint corner
/// off the drivable region: the NGSIM files reach 20.8 % (outer lanes and ramps of US-101,
/// where the Pacifica is wider than the recorded cars; docs/COMMONROAD.md), a map that lacks an
/// intersection's interior a third.
pub const DRIVABLE_SHARE_TOL: f64 = 0.25;

/// The states check's bounds, set at about twice what the NGSIM recordings reach through
/// their video-tracking noise (the largest over the 42 files: 33.7 m/s, 41.3 m/s² between
/// consecutive recorded speeds, 6.8 rad/s) and far beyond any road vehicle, so that they pass
/// the real data and catch a corrupt state (one 999 m/s speed changes it 10⁴ m/s² a step):
/// speed, recorded or between consecutive positions, m/s ...
pub const MAX_SPEED: f64 = 70.0;
/// ... longitudinal acceleration, recorded or between consecutive recorded speeds, m/s² ...
pub const MAX_ACCEL: f64 = 100.0;
/// ... and the heading rate of a moving vehicle (at least `MOVING_SPEED`), rad/s (two turns a
/// second).
pub const MAX_YAW_RATE: f64 = 4.0 * std::f64::consts::PI;

/// The speed ratios of a file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedRatio {
    pub pairs: usize,
    pub median: f64,
    /// Interquartile range over the median.
    pub spread: f64,
}

/// Orientation against the direction of motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadingAgreement {
    pub pairs: usize,
    /// Share of pairs differing by more than `HEADING_ANGLE`.
    pub off_share: f64,
    /// Median absolute difference, rad.
    pub median: f64,
}

/// What the two document checks measured (`None`: too few pairs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measured {
    pub speed: Option<SpeedRatio>,
    pub heading: Option<HeadingAgreement>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let at = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    sorted[lo] + (at - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Consecutive states of the moving vehicles that are recorded within 1.5 time steps of each
/// other (a longer interval is a recording gap).
fn pairs(doc: &Document) -> impl Iterator<Item = (&super::document::State, &super::document::State)> {
    let max_dt = super::track::MAX_GAP_STEPS * doc.time_step + 1e-9;
    doc.obstacles
        .iter()
        .filter(|o| o.role == Role::Dynamic && o.class == AgentClass::Vehicle)
        .flat_map(|o| o.states.windows(2))
        .map(|w| (&w[0], &w[1]))
        .filter(move |(a, b)| b.time > a.time && b.time - a.time <= max_dt)
}

pub fn measure(doc: &Document) -> Measured {
    let mut ratios = Vec::new();
    let mut angles = Vec::new();
    for (a, b) in pairs(doc) {
        let dt = b.time - a.time;
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let implied = dx.hypot(dy) / dt;
        if let (Some(va), Some(vb)) = (a.velocity, b.velocity) {
            let recorded = 0.5 * (va.abs() + vb.abs());
            if recorded >= MOVING_SPEED {
                ratios.push(implied / recorded);
            }
        }
        let speed = a.velocity.zip(b.velocity).map_or(implied, |(va, vb)| 0.5 * (va.abs() + vb.abs()));
        if speed >= MOVING_SPEED && implied >= MOVING_SPEED {
            // The mean orientation of the pair, along the shorter arc.
            let h = a.heading + 0.5 * super::track::wrap_angle(b.heading - a.heading);
            angles.push(super::track::wrap_angle(dy.atan2(dx) - h).abs());
        }
    }
    let mut m = Measured::default();
    if ratios.len() >= MIN_PAIRS {
        ratios.sort_by(f64::total_cmp);
        let median = quantile(&ratios, 0.5);
        let spread = (quantile(&ratios, 0.75) - quantile(&ratios, 0.25)) / median;
        m.speed = Some(SpeedRatio { pairs: ratios.len(), median, spread });
    }
    if angles.len() >= MIN_PAIRS {
        let off = angles.iter().filter(|&&d| d > HEADING_ANGLE).count();
        angles.sort_by(f64::total_cmp);
        m.heading = Some(HeadingAgreement {
            pairs: angles.len(),
            off_share: off as f64 / angles.len() as f64,
            median: quantile(&angles, 0.5),
        });
    }
    m
}

/// The checks, in the order the summary lists them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Check {
    Speed,
    Heading,
    Drivable,
    States,
}

impl Check {
    pub fn name(self) -> &'static str {
        match self {
            Check::Speed => "speed",
            Check::Heading => "heading",
            Check::Drivable => "drivable",
            Check::States => "states",
        }
    }
}

/// One check's outcome: `Err` holds what disagrees, by how much, and what would make it agree.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub check: Check,
    /// `None`: not measured (too few pairs or poses).
    pub result: Option<Result<(), String>>,
    /// What was measured, in a few words (empty when not measured).
    pub value: String,
}

/// The speed check. `times_in_steps`: the file's times are time steps (so a time step other
/// than `time_step` would rescale them).
pub fn speed(m: &Measured, time_step: f64, times_in_steps: bool) -> Outcome {
    let result = m.speed.map(|s| {
        let ratio_ok = s.median <= SPEED_RATIO_TOL && s.median >= 1.0 / SPEED_RATIO_TOL;
        if ratio_ok && s.spread <= SPEED_SPREAD_TOL {
            return Ok(());
        }
        let what = format!(
            "positions advance {:.2}× as far per time step as the recorded velocities say (median of {} moving pairs, spread {:.2})",
            s.median, s.pairs, s.spread
        );
        let fix = if !ratio_ok && times_in_steps {
            let t = format!("{:.4}", time_step * s.median);
            let t = t.trim_end_matches('0').trim_end_matches('.');
            format!("a time step of {t} s would make them agree (--time-step {t})")
        } else if !ratio_ok {
            "the times are in seconds, so no time step makes them agree".to_owned()
        } else {
            format!("the ratios scatter beyond the tolerance of {SPEED_SPREAD_TOL}: velocities and positions do not match")
        };
        Err(format!("{what}; {fix}"))
    });
    let value = m.speed.map_or(String::new(), |s| format!("ratio {:.3}, spread {:.3}", s.median, s.spread));
    Outcome { check: Check::Speed, result, value }
}

pub fn heading(m: &Measured) -> Outcome {
    let result = m.heading.map(|h| {
        if h.off_share <= HEADING_SHARE_TOL {
            return Ok(());
        }
        Err(format!(
            "the orientation differs from the direction of motion by more than {:.0}° in {:.0}% of {} moving pairs (median {:.0}°); orientations in another convention (degrees, or measured from north) would explain it",
            HEADING_ANGLE.to_degrees(),
            100.0 * h.off_share,
            h.pairs,
            h.median.to_degrees()
        ))
    });
    let value = m.heading.map_or(String::new(), |h| {
        format!(
            "{:.1}% beyond {:.0}°, median {:.1}°",
            100.0 * h.off_share,
            HEADING_ANGLE.to_degrees(),
            h.median.to_degrees()
        )
    });
    Outcome { check: Check::Heading, result, value }
}

/// The drivable check from the count of expert poses with a footprint corner off the drivable
/// region.
pub fn drivable(off: usize, poses: usize) -> Outcome {
    let result = (poses > 0).then(|| {
        let share = off as f64 / poses as f64;
        if share <= DRIVABLE_SHARE_TOL {
            return Ok(());
        }
        Err(format!(
            "{:.1}% of the expert poses ({off} of {poses}) have a footprint corner off the drivable region; the map lacks where the vehicles drive, so DAC and EP would measure the map, not a planner",
            100.0 * share
        ))
    });
    let value = if poses > 0 { format!("{:.2}% off", 100.0 * off as f64 / poses as f64) } else { String::new() };
    Outcome { check: Check::Drivable, result, value }
}

/// The states check: the first vehicle state (by obstacle, then time) beyond `MAX_SPEED`,
/// `MAX_ACCEL` or `MAX_YAW_RATE`, with how many are; the value gives the largest speed,
/// acceleration and heading rate found.
pub fn states(doc: &Document) -> Outcome {
    let max_dt = super::track::MAX_GAP_STEPS * doc.time_step + 1e-9;
    let (mut first, mut bad, mut checked) = (None::<String>, 0usize, 0usize);
    let mut most = [0f64; 3];
    let mut see = |kind: usize, value: f64, bound: f64, what: &dyn Fn() -> String| {
        most[kind] = most[kind].max(value.abs());
        if !(value.abs() <= bound) {
            bad += 1;
            first.get_or_insert_with(what);
        }
    };
    for o in doc.obstacles.iter().filter(|o| o.role == Role::Dynamic && o.class == AgentClass::Vehicle) {
        let at = |t: f64| format!("obstacle {} at t = {t:.2} s", o.id);
        for st in &o.states {
            checked += 1;
            if let Some(v) = st.velocity {
                let what = || {
                    format!(
                        "{}: recorded speed {v:.1} m/s, beyond the {MAX_SPEED} m/s a road vehicle reaches",
                        at(st.time)
                    )
                };
                see(0, v, MAX_SPEED, &what);
            }
            if let Some(a) = st.acceleration {
                let what = || format!("{}: recorded acceleration {a:.1} m/s², beyond {MAX_ACCEL} m/s²", at(st.time));
                see(1, a, MAX_ACCEL, &what);
            }
        }
        for w in o.states.windows(2).filter(|w| w[1].time > w[0].time && w[1].time - w[0].time <= max_dt) {
            let (a, b) = (&w[0], &w[1]);
            let dt = b.time - a.time;
            let implied = (b.x - a.x).hypot(b.y - a.y) / dt;
            let what = || format!("{}: moves {implied:.1} m/s to its next state, beyond {MAX_SPEED} m/s", at(a.time));
            see(0, implied, MAX_SPEED, &what);
            if let (Some(va), Some(vb)) = (a.velocity, b.velocity) {
                let accel = (vb - va) / dt;
                let what = || {
                    format!(
                        "{}: its speed changes {accel:.1} m/s² to its next state, beyond {MAX_ACCEL} m/s²",
                        at(a.time)
                    )
                };
                see(1, accel, MAX_ACCEL, &what);
            }
            if implied >= MOVING_SPEED {
                let rate = super::track::wrap_angle(b.heading - a.heading) / dt;
                let what =
                    || format!("{}: turns {rate:.2} rad/s to its next state, beyond {MAX_YAW_RATE} rad/s", at(a.time));
                see(2, rate, MAX_YAW_RATE, &what);
            }
        }
    }
    let result = (checked > 0).then(|| match &first {
        None => Ok(()),
        Some(f) => Err(format!("{f} ({bad} such values); a corrupt state gives a sample that no vehicle could drive")),
    });
    let value = if checked > 0 {
        format!("largest {:.1} m/s, {:.1} m/s², {:.2} rad/s", most[0], most[1], most[2])
    } else {
        String::new()
    };
    Outcome { check: Check::States, result, value }
}

/// `speed ok (ratio 1.000, spread 0.050), heading ok (...), drivable not measured` for the
/// summary.
pub fn summary(outcomes: &[Outcome]) -> String {
    let word = |o: &Outcome| match &o.result {
        None => "not measured",
        Some(Ok(())) => "ok",
        Some(Err(_)) => "FAILED",
    };
    let one = |o: &Outcome| match o.value.as_str() {
        "" => format!("{} {}", o.check.name(), word(o)),
        v => format!("{} {} ({v})", o.check.name(), word(o)),
    };
    outcomes.iter().map(one).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::commonroad::document::{Obstacle, State, Version};

    fn doc(step_scale: f64, heading_offset: f64) -> Document {
        // Vehicles at 10 m/s along +x, recorded at 0.1 s; positions advance `step_scale` times
        // as far as the velocity says.
        let obstacles = (0..3)
            .map(|id| Obstacle {
                id,
                role: Role::Dynamic,
                kind: "car".into(),
                class: AgentClass::Vehicle,
                length: 4.0,
                width: 2.0,
                states: (0..20)
                    .map(|k| State {
                        time: k as f64 * 0.1,
                        x: k as f64 * step_scale,
                        y: 4.0 * id as f64,
                        heading: heading_offset,
                        velocity: Some(10.0),
                        acceleration: None,
                    })
                    .collect(),
            })
            .collect();
        Document {
            benchmark_id: "t".into(),
            version: Version::V2020a,
            time_step: 0.1,
            times_in_steps: true,
            lanelets: vec![],
            obstacles,
            traffic_lights: vec![],
            intersections: vec![],
            warnings: vec![],
        }
    }

    #[test]
    fn a_consistent_file_passes_and_a_wrong_time_step_is_named_with_its_fix() {
        let m = measure(&doc(1.0, 0.0));
        let s = m.speed.unwrap();
        assert_eq!(s.pairs, 57);
        assert!((s.median - 1.0).abs() < 1e-12 && s.spread.abs() < 1e-12, "{s:?}");
        assert_eq!(speed(&m, 0.1, true).result, Some(Ok(())));
        assert_eq!(heading(&m).result, Some(Ok(())));
        let m = measure(&doc(2.0, 0.0));
        let e = speed(&m, 0.1, true).result.unwrap().unwrap_err();
        assert!(
            e.contains("2.00×") && e.contains("a time step of 0.2 s would make them agree (--time-step 0.2)"),
            "{e}"
        );
        let e = speed(&m, 0.1, false).result.unwrap().unwrap_err();
        assert!(e.contains("in seconds"), "{e}");
        let m = measure(&doc(1.0, std::f64::consts::FRAC_PI_2));
        assert!(heading(&m).result.unwrap().unwrap_err().contains("100% of 57"));
        assert_eq!(drivable(2, 100).result, Some(Ok(())));
        assert!(drivable(50, 100).result.unwrap().unwrap_err().contains("50.0%"));
        assert_eq!(drivable(0, 0).result, None);
        let out = [speed(&m, 0.1, true), heading(&m), drivable(0, 0)];
        assert_eq!(
            summary(&out),
            "speed ok (ratio 1.000, spread 0.000), heading FAILED (100.0% beyond 45°, median 90.0°), drivable not measured"
        );
    }
}
