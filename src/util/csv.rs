//! Pose tables `scene,step,x,y,heading`, the query and trajectory format of `label` and
//! `score`. Every error names its file and line.

use std::path::Path;

pub const POSE_HEADER: &str = "scene,step,x,y,heading";

/// One parsed row; `text` keeps the row's own spelling of x, y and heading for echoing.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseRow {
    /// 1-based line number in the file.
    pub line: usize,
    pub scene: u32,
    pub step: u8,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{file}:{line}: {msg}")]
pub struct CsvError {
    pub file: String,
    pub line: usize,
    pub msg: String,
}

/// Reads a pose table; `steps` is the accepted step range (inclusive).
pub fn read_pose_rows(path: &Path, steps: std::ops::RangeInclusive<u8>) -> Result<Vec<PoseRow>, CsvError> {
    let file = path.display().to_string();
    let err = |line: usize, msg: String| CsvError { file: file.clone(), line, msg };
    let text = std::fs::read_to_string(path).map_err(|e| err(0, format!("cannot read: {e}")))?;
    parse_pose_rows(&text, steps).map_err(|(line, msg)| err(line, msg))
}

/// Parses the text of a pose table (see `read_pose_rows`); errors are (line, message).
pub fn parse_pose_rows(text: &str, steps: std::ops::RangeInclusive<u8>) -> Result<Vec<PoseRow>, (usize, String)> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
    match lines.next() {
        Some((_, h)) if h.replace(' ', "") == POSE_HEADER => {}
        Some((n, h)) => return Err((n, format!("expected header '{POSE_HEADER}', found '{h}'"))),
        None => return Err((1, format!("empty file: expected header '{POSE_HEADER}'"))),
    }
    let mut rows = Vec::new();
    for (n, l) in lines {
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() != 5 {
            return Err((n, format!("expected 5 fields (scene,step,x,y,heading), found {}", f.len())));
        }
        let scene = f[0].parse::<u32>().map_err(|_| (n, format!("scene '{}' is not a non-negative integer", f[0])))?;
        let step =
            f[1].parse::<u8>().ok().filter(|s| steps.contains(s)).ok_or_else(|| {
                (n, format!("step '{}' is not an integer in {}..={}", f[1], steps.start(), steps.end()))
            })?;
        let num = |i: usize, name: &str| -> Result<f64, (usize, String)> {
            let v: f64 = f[i].parse().map_err(|_| (n, format!("{name} '{}' is not a number", f[i])))?;
            if v.is_finite() { Ok(v) } else { Err((n, format!("{name} is not finite ({})", f[i]))) }
        };
        rows.push(PoseRow { line: n, scene, step, x: num(2, "x")?, y: num(3, "y")?, heading: num(4, "heading")? });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_parse_and_bad_rows_name_their_line() {
        let ok = parse_pose_rows("scene,step,x,y,heading\n0,3,1.5,-2,0.1\n\n2,8,0,0,0\n", 0..=8).unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!((ok[1].line, ok[1].scene, ok[1].step), (4, 2, 8));
        let bad = |t: &str| parse_pose_rows(t, 0..=8).unwrap_err();
        assert_eq!(bad("scene,step,x,y,heading\n0,1,1,1,1\n0,1,nan,1,1\n").0, 3);
        assert_eq!(bad("scene,step,x,y,heading\n0,9,1,1,1\n").0, 2);
        assert_eq!(bad("scene,step,x,y,heading\n-1,1,1,1,1\n").0, 2);
        assert_eq!(bad("scene,step,x,y,heading\n0,1,1,1\n").0, 2);
        assert_eq!(bad("scene,step,x,y,heading\n0,1,1,abc,1\n").0, 2);
        assert_eq!(bad("x,y\n").0, 1);
        assert_eq!(bad("").0, 1);
        assert!(bad("scene,step,x,y,heading\n0,1,inf,1,1\n").1.contains("not finite"));
    }
}
