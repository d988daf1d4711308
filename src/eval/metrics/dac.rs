//! Drivable-area compliance: 0 when any footprint corner leaves the drivable region at any
//! of the 41 states, else 1.

use super::areas::EgoArea;

pub fn drivable_area_compliance(areas: &[EgoArea]) -> f64 {
    if areas.iter().any(|a| a.off_road) { 0.0 } else { 1.0 }
}
