//! The printed tables of mean scores (x100): NAVSIM v1.1's PDMS columns and NAVSIM v2's
//! extended ones.

use super::epdms::EpdmsScore;
use super::score::PlanScore;

/// NC, DAC, TTC, Comf., EP and PDMS (means x100): header, rule, one row.
pub fn pdms_table(scores: &[PlanScore]) -> String {
    let m = PlanScore::means(scores);
    format!(
        "| {:>5} | {:>5} | {:>5} | {:>5} | {:>5} | {:>5} |\n|-------|-------|-------|-------|-------|-------|\n\
         | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} |\n",
        "NC", "DAC", "TTC", "Comf.", "EP", "PDMS", m[0], m[1], m[2], m[3], m[4], m[5]
    )
}

/// The extended score of `what` (means x100; EC over the scenes with a previous frame), with
/// its title line.
pub fn epdms_table(what: &str, scores: &[EpdmsScore]) -> String {
    let n = scores.len() as f64;
    let mean = |f: fn(&EpdmsScore) -> f64| 100.0 * scores.iter().map(f).sum::<f64>() / n;
    let ecs: Vec<f64> = scores.iter().filter_map(|s| s.ec).collect();
    let ec = if ecs.is_empty() {
        "    -".to_owned()
    } else {
        format!("{:>5.1}", 100.0 * ecs.iter().sum::<f64>() / ecs.len() as f64)
    };
    let count = crate::util::count;
    let mut t = format!(
        "Extended PDM score of {what} on {} (NAVSIM v2, x100; EC over {} with a previous frame)\n",
        count(scores.len(), "scene", "scenes"),
        count(ecs.len(), "scene", "scenes")
    );
    t += "|    NC |   DAC |   DDC |   TLC |    EP |   TTC |    LK |    HC |    EC | EPDMS |\n";
    t += "|-------|-------|-------|-------|-------|-------|-------|-------|-------|-------|\n";
    t += &format!(
        "| {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {ec} | {:>5.1} |\n",
        mean(|s| s.nc),
        mean(|s| s.dac),
        mean(|s| s.ddc),
        mean(|s| s.tlc),
        mean(|s| s.ep),
        mean(|s| s.ttc),
        mean(|s| s.lk),
        mean(|s| s.hc),
        mean(|s| s.epdms)
    );
    t
}
