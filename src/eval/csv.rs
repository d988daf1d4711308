//! Plans in, scores out. `t.csv` is the pose table of `util::csv` (header
//! `scene,step,x,y,heading`, scene = 0-based sample index in the set, as for `label`), with
//! steps 1..=8 once each per scene. Every error names its file and line.
//! Scores: one row per scene with every sub-score, CIS, TIS and raw progress.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use super::epdms::EpdmsScore;
use super::score::PlanScore;
use crate::scene::sample::{PLAN_STEPS, Pose};
pub use crate::util::csv::{CsvError, MAX_ABS_COORDINATE, POSE_HEADER as TRAJECTORY_HEADER};
use crate::util::csv::{PoseRow, parse_pose_rows, read_table};
pub const SCORE_HEADER: &str = "scene,token,nc,dac,ttc,comfort,ep,pdms,cis,tis,progress";
/// `score --metric epdms` rows; `ec` is empty where the sample has no previous frame.
pub const EPDMS_HEADER: &str = "scene,token,nc,dac,ddc,tlc,ep,ttc,lk,hc,ec,epdms,progress";

/// One scene's plan and the line where its first row is.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvPlan {
    pub plan: [Pose; PLAN_STEPS],
    pub line: usize,
}

/// Reads a trajectory table into plans keyed by scene index, for a set of `scenes` scenes.
pub fn read_trajectories(path: &Path, scenes: usize) -> Result<BTreeMap<u32, CsvPlan>, CsvError> {
    parse_trajectories(&path.display().to_string(), &read_table(path)?, scenes)
}

/// `read_trajectories` on the text of a file named `file`.
pub fn parse_trajectories(file: &str, text: &str, scenes: usize) -> Result<BTreeMap<u32, CsvPlan>, CsvError> {
    let err = |line: usize, msg: String| CsvError { file: file.to_owned(), line, msg };
    let rows: Vec<PoseRow> =
        parse_pose_rows(text, 1..=PLAN_STEPS as u8, scenes).map_err(|(line, msg)| err(line, msg))?;
    let mut partial: BTreeMap<u32, (usize, [Option<Pose>; PLAN_STEPS])> = BTreeMap::new();
    for r in &rows {
        let entry = partial.entry(r.scene).or_insert((r.line, [None; PLAN_STEPS]));
        if entry.1[r.step as usize - 1].replace(Pose::new(r.x, r.y, r.heading)).is_some() {
            return Err(err(r.line, format!("scene {} has step {} twice", r.scene, r.step)));
        }
    }
    partial
        .into_iter()
        .map(|(scene, (line, steps))| {
            if let Some(missing) = steps.iter().position(Option::is_none) {
                return Err(err(line, format!("scene {scene} (first row here) has no step {}", missing + 1)));
            }
            Ok((scene, CsvPlan { plan: std::array::from_fn(|i| steps[i].expect("checked above")), line }))
        })
        .collect()
}

/// Writes the per-scene score rows: (scene index, token, score).
/// Plans as the table `score --trajectories` reads: scene i's poses at steps 1..8, in order.
pub fn write_plans(w: &mut impl Write, plans: impl Iterator<Item = [Pose; PLAN_STEPS]>) -> std::io::Result<()> {
    writeln!(w, "{TRAJECTORY_HEADER}")?;
    for (i, plan) in plans.enumerate() {
        for (k, p) in plan.iter().enumerate() {
            writeln!(w, "{i},{},{:.4},{:.4},{:.5}", k + 1, p.x, p.y, p.heading)?;
        }
    }
    Ok(())
}

/// Every scene's candidates (plans, imitation scores, the index selected) as
/// `scene,mode,step,x,y,heading,score,selected`.
pub fn write_candidates<'a>(
    w: &mut impl Write,
    slates: impl Iterator<Item = (&'a [[Pose; PLAN_STEPS]], &'a [f32], usize)>,
) -> std::io::Result<()> {
    writeln!(w, "scene,mode,step,x,y,heading,score,selected")?;
    for (i, (plans, scores, chosen)) in slates.enumerate() {
        for (m, plan) in plans.iter().enumerate() {
            for (k, p) in plan.iter().enumerate() {
                let (step, sel) = (k + 1, (m == chosen) as u8);
                writeln!(w, "{i},{m},{step},{:.4},{:.4},{:.5},{:.5},{sel}", p.x, p.y, p.heading, scores[m])?;
            }
        }
    }
    Ok(())
}

pub fn write_scores<'a>(
    out: &mut impl Write,
    rows: impl IntoIterator<Item = (usize, &'a str, &'a PlanScore)>,
) -> std::io::Result<()> {
    writeln!(out, "{SCORE_HEADER}")?;
    for (index, token, s) in rows {
        writeln!(
            out,
            "{index},{token},{},{},{},{},{:.6},{:.6},{:.4},{:.4},{:.4}",
            s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms, s.cis, s.tis, s.progress
        )?;
    }
    Ok(())
}

/// Writes the per-scene EPDMS rows: (scene index, token, score).
pub fn write_epdms_scores<'a>(
    out: &mut impl Write,
    rows: impl IntoIterator<Item = (usize, &'a str, &'a EpdmsScore)>,
) -> std::io::Result<()> {
    writeln!(out, "{EPDMS_HEADER}")?;
    for (index, token, s) in rows {
        let ec = s.ec.map_or(String::new(), |e| e.to_string());
        writeln!(
            out,
            "{index},{token},{},{},{},{},{:.6},{},{},{},{ec},{:.6},{:.4}",
            s.nc, s.dac, s.ddc, s.tlc, s.ep, s.ttc, s.lk, s.hc, s.epdms, s.progress
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(scene: u32, skip: Option<usize>) -> String {
        (1..=PLAN_STEPS).filter(|s| Some(*s) != skip).map(|s| format!("{scene},{s},{}.0,0.0,0.0\n", 5 * s)).collect()
    }

    fn parse(text: &str) -> Result<BTreeMap<u32, CsvPlan>, CsvError> {
        parse_trajectories("t.csv", text, 8)
    }

    #[test]
    fn reads_plans_in_any_row_order() {
        let mut text = format!("{TRAJECTORY_HEADER}\n");
        let b = rows(1, None);
        let mut lines: Vec<&str> = b.lines().collect();
        lines.reverse();
        text += &lines.join("\n");
        text += "\n";
        text += &rows(0, None);
        let plans = parse(&text).unwrap();
        assert_eq!(plans.len(), 2);
        assert_eq!(plans[&1].plan[7], Pose::new(40.0, 0.0, 0.0));
        assert_eq!(plans[&0].line, 10);
    }

    #[test]
    fn unknown_scene_names_its_first_line_before_its_missing_steps() {
        let text = format!("{TRAJECTORY_HEADER}\n{}{}", rows(0, None), rows(7, Some(1)));
        let e = parse_trajectories("t.csv", &text, 1).unwrap_err();
        assert_eq!(e.to_string(), "t.csv:10: scene 7 is out of range: the scene set has 1 scenes");
        assert!(parse_trajectories("t.csv", &format!("{TRAJECTORY_HEADER}\n{}", rows(7, None)), 8).is_ok());
    }

    #[test]
    fn missing_step_bad_number_and_bad_header_name_their_line() {
        let text = format!("{TRAJECTORY_HEADER}\n{}{}", rows(0, None), rows(1, Some(4)));
        let e = parse(&text).unwrap_err();
        assert_eq!((e.line, e.msg.contains("no step 4")), (10, true), "{e}");
        let text = format!("{TRAJECTORY_HEADER}\n{}1,1,1.0,zero,0.0\n", rows(0, None));
        let e = parse(&text).unwrap_err();
        assert_eq!(e.line, 10);
        assert!(e.to_string().starts_with("t.csv:10: y 'zero' is not a number"), "{e}");
        let e = parse(&format!("{TRAJECTORY_HEADER}\n0,1,NaN,0,0\n")).unwrap_err();
        assert_eq!(e.line, 2);
        assert_eq!(parse("scene,x\n").unwrap_err().line, 1);
        let e = parse(&format!("{TRAJECTORY_HEADER}\n0,1,0,1e300,0\n")).unwrap_err();
        assert!(e.line == 2 && e.msg.contains("from the ego"), "{e}");
        let e = parse(&format!("{TRAJECTORY_HEADER}\n{}0,3,1,1,1\n", rows(0, None))).unwrap_err();
        assert!(e.line == 10 && e.msg.contains("twice"), "{e}");
        let e = parse(&format!("{TRAJECTORY_HEADER}\n0,0,1,1,1\n")).unwrap_err();
        assert!(e.line == 2 && e.msg.contains("step '0'"), "{e}");
    }
}
