//! Plans in, scores out. `t.csv`: header `scene,step,x,y,heading`, one row per plan pose,
//! steps 1..=8 per scene, ego frame. Every error names the line it was found on.
//! Scores: one row per scene with every sub-score, CIS, TIS and raw progress.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};

use super::score::PlanScore;
use crate::scene::model::{PLAN_STEPS, Pose};

pub const TRAJECTORY_HEADER: &str = "scene,step,x,y,heading";
/// Plan coordinates beyond this many metres from the ego are rejected as malformed: a 4 s plan
/// cannot reach them, and the tracker's fits are only well conditioned on sane inputs.
pub const MAX_ABS_COORDINATE: f64 = 1000.0;
pub const SCORE_HEADER: &str = "scene,nc,dac,ttc,comfort,ep,pdms,cis,tis,progress";

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{path}: line {line}: {msg}")]
pub struct CsvError {
    pub path: String,
    pub line: usize,
    pub msg: String,
}

/// One scene's plan and the line where its first row is.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvPlan {
    pub plan: [Pose; PLAN_STEPS],
    pub line: usize,
}

/// Parses plans keyed by scene token.
pub fn read_trajectories(path: &str, input: impl BufRead) -> Result<BTreeMap<String, CsvPlan>, CsvError> {
    let err = |line: usize, msg: String| CsvError { path: path.to_owned(), line, msg };
    let mut partial: BTreeMap<String, (usize, [Option<Pose>; PLAN_STEPS])> = BTreeMap::new();
    let mut last_line = 0;
    for (i, text) in input.lines().enumerate() {
        let line = i + 1;
        last_line = line;
        let text = text.map_err(|e| err(line, e.to_string()))?;
        let text = text.trim_end_matches('\r');
        if line == 1 {
            if text.trim() != TRAJECTORY_HEADER {
                return Err(err(line, format!("expected header '{TRAJECTORY_HEADER}', found '{text}'")));
            }
            continue;
        }
        if text.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = text.split(',').map(str::trim).collect();
        if fields.len() != 5 {
            return Err(err(line, format!("expected 5 fields, found {}", fields.len())));
        }
        let step: usize =
            fields[1].parse().map_err(|_| err(line, format!("step '{}' is not an integer", fields[1])))?;
        if !(1..=PLAN_STEPS).contains(&step) {
            return Err(err(line, format!("step {step} is outside 1..={PLAN_STEPS}")));
        }
        let num = |k: usize, name: &str| -> Result<f64, CsvError> {
            let v: f64 = fields[k].parse().map_err(|_| err(line, format!("{name} '{}' is not a number", fields[k])))?;
            if v.is_finite() { Ok(v) } else { Err(err(line, format!("{name} '{}' is not finite", fields[k]))) }
        };
        let (x, y) = (num(2, "x")?, num(3, "y")?);
        if x.abs().max(y.abs()) > MAX_ABS_COORDINATE {
            return Err(err(line, format!("({x}, {y}) is more than {MAX_ABS_COORDINATE} m from the ego")));
        }
        let pose = Pose::new(x, y, num(4, "heading")?);
        let entry = partial.entry(fields[0].to_owned()).or_insert((line, [None; PLAN_STEPS]));
        if entry.1[step - 1].replace(pose).is_some() {
            return Err(err(line, format!("scene '{}' has step {step} twice", fields[0])));
        }
    }
    if last_line == 0 {
        return Err(err(1, format!("empty file, expected header '{TRAJECTORY_HEADER}'")));
    }
    partial
        .into_iter()
        .map(|(scene, (line, steps))| {
            if let Some(missing) = steps.iter().position(Option::is_none) {
                return Err(err(line, format!("scene '{scene}' (first row here) has no step {}", missing + 1)));
            }
            let plan = std::array::from_fn(|i| steps[i].expect("checked above"));
            Ok((scene, CsvPlan { plan, line }))
        })
        .collect()
}

/// Fails on the first plan (in line order) whose scene is not in `known`.
pub fn check_scenes_known(
    path: &str,
    plans: &BTreeMap<String, CsvPlan>,
    known: &std::collections::HashSet<String>,
) -> Result<(), CsvError> {
    let mut unknown: Vec<(&String, &CsvPlan)> = plans.iter().filter(|(k, _)| !known.contains(*k)).collect();
    unknown.sort_by_key(|(_, p)| p.line);
    match unknown.first() {
        Some((scene, p)) => Err(CsvError {
            path: path.to_owned(),
            line: p.line,
            msg: format!("scene '{scene}' is not in the scene set"),
        }),
        None => Ok(()),
    }
}

/// Writes the per-scene score rows.
pub fn write_scores<'a>(
    out: &mut impl Write,
    rows: impl IntoIterator<Item = (&'a str, &'a PlanScore)>,
) -> std::io::Result<()> {
    writeln!(out, "{SCORE_HEADER}")?;
    for (scene, s) in rows {
        writeln!(
            out,
            "{scene},{},{},{},{},{:.6},{:.6},{:.4},{:.4},{:.4}",
            s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms, s.cis, s.tis, s.progress
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(scene: &str, skip: Option<usize>) -> String {
        (1..=PLAN_STEPS).filter(|s| Some(*s) != skip).map(|s| format!("{scene},{s},{}.0,0.0,0.0\n", 5 * s)).collect()
    }

    fn parse(text: &str) -> Result<BTreeMap<String, CsvPlan>, CsvError> {
        read_trajectories("t.csv", std::io::Cursor::new(text))
    }

    #[test]
    fn reads_plans_in_any_row_order() {
        let mut text = format!("{TRAJECTORY_HEADER}\n");
        let b = rows("b", None);
        let mut lines: Vec<&str> = b.lines().collect();
        lines.reverse();
        text += &lines.join("\n");
        text += "\n";
        text += &rows("a", None);
        let plans = parse(&text).unwrap();
        assert_eq!(plans.len(), 2);
        assert_eq!(plans["b"].plan[7], Pose::new(40.0, 0.0, 0.0));
        assert_eq!(plans["a"].line, 10);
    }

    #[test]
    fn unknown_scene_names_its_first_line() {
        let text = format!("{TRAJECTORY_HEADER}\n{}{}", rows("a", None), rows("zz", None));
        let plans = parse(&text).unwrap();
        let known = ["a".to_string()].into_iter().collect();
        let e = check_scenes_known("t.csv", &plans, &known).unwrap_err();
        assert_eq!(e.to_string(), "t.csv: line 10: scene 'zz' is not in the scene set");
        let both = ["a".to_string(), "zz".to_string()].into_iter().collect();
        assert!(check_scenes_known("t.csv", &plans, &both).is_ok());
    }

    #[test]
    fn missing_step_bad_number_and_bad_header_name_their_line() {
        let text = format!("{TRAJECTORY_HEADER}\n{}{}", rows("a", None), rows("b", Some(4)));
        let e = parse(&text).unwrap_err();
        assert_eq!((e.line, e.msg.contains("no step 4")), (10, true), "{e}");
        let text = format!("{TRAJECTORY_HEADER}\n{}b,1,1.0,zero,0.0\n", rows("a", None));
        let e = parse(&text).unwrap_err();
        assert_eq!(e.line, 10);
        assert!(e.to_string().starts_with("t.csv: line 10: y 'zero' is not a number"), "{e}");
        let e = parse(&format!("{TRAJECTORY_HEADER}\na,1,NaN,0,0\n")).unwrap_err();
        assert_eq!(e.line, 2);
        assert_eq!(parse("scene,x\n").unwrap_err().line, 1);
        let e = parse(&format!("{TRAJECTORY_HEADER}\na,1,0,1e300,0\n")).unwrap_err();
        assert!(e.line == 2 && e.msg.contains("from the ego"), "{e}");
        let e = parse(&format!("{TRAJECTORY_HEADER}\n{}a,3,1,1,1\n", rows("a", None))).unwrap_err();
        assert!(e.line == 10 && e.msg.contains("twice"), "{e}");
    }
}
