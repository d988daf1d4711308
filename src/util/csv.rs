//! Pose tables `scene,step,x,y,heading`, the query and trajectory format of `label` and
//! `score`. Every error names its file and line. A UTF-8 byte-order mark before the header is
//! ignored; headings are bounded (`MAX_ABS_HEADING`) and reduced to (−π, π] as read, so every
//! consumer sees the same angle, and each row keeps its fields as written.

use std::path::Path;

pub const POSE_HEADER: &str = "scene,step,x,y,heading";
/// Coordinates beyond this many metres from the ego are rejected as malformed: no scene reaches
/// that far (imported crops stop at 200 m), a 4 s plan cannot, and f32 on the device has lost
/// its centimetres long before.
pub const MAX_ABS_COORDINATE: f64 = 1000.0;

/// Headings beyond this many radians (about 159 000 turns) are rejected as malformed: a pose's
/// heading is an angle of a few turns at most, and within it `reduce_heading` is exact to about
/// an ulp (beyond, an f64 angle no longer holds its fraction of a turn to the precision the
/// labels need, and at 1e30 not at all).
pub const MAX_ABS_HEADING: f64 = 1e6;

/// `h` reduced to (−π, π]; unchanged when it is in [−π, π] as an f64 already. Subtracts n·2π
/// with 2π as `TAU` plus its remainder `TAU_LO` in fused multiply-adds, so for |h| ≤
/// `MAX_ABS_HEADING` (n < 2^18) the result is within about an ulp of the true remainder (plain
/// `rem_euclid(TAU)` is off by n·2.4e-16, and by a whole angle at 1e30).
pub fn reduce_heading(h: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    /// 2π − TAU, rounded to f64.
    const TAU_LO: f64 = 2.449_293_598_294_706_4e-16;
    if h.abs() <= PI {
        return h;
    }
    let n = (h / TAU).round();
    let r = (-n).mul_add(TAU_LO, (-n).mul_add(TAU, h));
    if r > PI {
        r - TAU
    } else if r <= -PI {
        r + TAU
    } else {
        r
    }
}

/// One parsed row.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseRow {
    /// 1-based line number in the file.
    pub line: usize,
    pub scene: u32,
    pub step: u8,
    pub x: f64,
    pub y: f64,
    /// Reduced to (−π, π].
    pub heading: f64,
    /// The row's five fields as written (trimmed), for outputs that repeat the query.
    pub given: String,
}

/// `file:line: msg`, or `file: msg` for the file as a whole (line 0).
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{file}{}: {msg}", if *line > 0 { format!(":{line}") } else { String::new() })]
pub struct CsvError {
    pub file: String,
    pub line: usize,
    pub msg: String,
}

/// The largest table a command reads, bytes (some 50 million query rows).
pub const MAX_TABLE_BYTES: u64 = 4 << 30;
/// The longest line of a table, bytes: a row is a few dozen.
pub const MAX_LINE_BYTES: usize = 1 << 16;

/// The text of a table file, or an error naming it (line 0: the file as a whole): a regular file
/// of at most `MAX_TABLE_BYTES` whose lines are at most `MAX_LINE_BYTES` (a device such as
/// /dev/zero, or one endless line, is refused before it fills the memory).
pub fn read_table(path: &Path) -> Result<String, CsvError> {
    let err = |line: usize, msg: String| CsvError { file: path.display().to_string(), line, msg };
    let bytes = super::read_bounded(path, MAX_TABLE_BYTES).map_err(|e| err(0, format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|_| err(0, "cannot read: not UTF-8 text".into()))?;
    if let Some(n) = text.split('\n').position(|l| l.len() > MAX_LINE_BYTES) {
        return Err(err(n + 1, format!("a line longer than {MAX_LINE_BYTES} bytes: not a table")));
    }
    Ok(text)
}

/// Reads a pose table; `steps` is the accepted step range (inclusive), `scenes` the number of
/// scenes of the set the rows index.
pub fn read_pose_rows(
    path: &Path,
    steps: std::ops::RangeInclusive<u8>,
    scenes: usize,
) -> Result<Vec<PoseRow>, CsvError> {
    let text = read_table(path)?;
    parse_pose_rows(&text, steps, scenes).map_err(|(line, msg)| CsvError {
        file: path.display().to_string(),
        line,
        msg,
    })
}

/// Parses the text of a pose table (see `read_pose_rows`); errors are (line, message).
pub fn parse_pose_rows(
    text: &str,
    steps: std::ops::RangeInclusive<u8>,
    scenes: usize,
) -> Result<Vec<PoseRow>, (usize, String)> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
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
        if scene as usize >= scenes {
            return Err((n, format!("scene {scene} is out of range: the scene set has {scenes} scenes")));
        }
        let step =
            f[1].parse::<u8>().ok().filter(|s| steps.contains(s)).ok_or_else(|| {
                (n, format!("step '{}' is not an integer in {}..={}", f[1], steps.start(), steps.end()))
            })?;
        let num = |i: usize, name: &str| -> Result<f64, (usize, String)> {
            let v: f64 = f[i].parse().map_err(|_| (n, format!("{name} '{}' is not a number", f[i])))?;
            if v.is_finite() { Ok(v) } else { Err((n, format!("{name} is not finite ({})", f[i]))) }
        };
        let (x, y) = (num(2, "x")?, num(3, "y")?);
        if x.abs().max(y.abs()) > MAX_ABS_COORDINATE {
            return Err((n, format!("({}, {}) is more than {MAX_ABS_COORDINATE} m from the ego", f[2], f[3])));
        }
        let heading = num(4, "heading")?;
        if heading.abs() > MAX_ABS_HEADING {
            return Err((n, format!("heading {} is beyond ±{MAX_ABS_HEADING} rad", f[4])));
        }
        let given = f.join(",");
        rows.push(PoseRow { line: n, scene, step, x, y, heading: reduce_heading(heading), given });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_parse_and_bad_rows_name_their_line() {
        let ok = parse_pose_rows("scene,step,x,y,heading\n0,3,1.5,-2,0.1\n\n2,8,0,0,0\n", 0..=8, 3).unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!((ok[1].line, ok[1].scene, ok[1].step), (4, 2, 8));
        let bad = |t: &str| parse_pose_rows(t, 0..=8, 3).unwrap_err();
        assert_eq!(bad("scene,step,x,y,heading\n0,1,1,1,1\n0,1,nan,1,1\n").0, 3);
        assert_eq!(bad("scene,step,x,y,heading\n0,9,1,1,1\n").0, 2);
        assert_eq!(bad("scene,step,x,y,heading\n-1,1,1,1,1\n").0, 2);
        assert_eq!(bad("scene,step,x,y,heading\n0,1,1,1\n").0, 2);
        assert_eq!(bad("scene,step,x,y,heading\n0,1,1,abc,1\n").0, 2);
        assert_eq!(bad("x,y\n").0, 1);
        assert_eq!(bad("").0, 1);
        assert!(bad("scene,step,x,y,heading\n0,1,inf,1,1\n").1.contains("not finite"));
        assert_eq!(
            bad("scene,step,x,y,heading\n0,1,1,1,1\n3,1,1,1,1\n"),
            (3, "scene 3 is out of range: the scene set has 3 scenes".into())
        );
        assert!(bad("scene,step,x,y,heading\n0,1,1e300,1,1\n").1.contains("more than 1000 m"));
        assert!(bad("scene,step,x,y,heading\n0,1,1,-1000.5,1\n").1.contains("more than 1000 m"));
    }

    #[test]
    fn a_byte_order_mark_is_ignored_fields_are_kept_as_written_and_headings_reduced() {
        let rows = parse_pose_rows(
            "\u{feff}scene,step,x,y,heading\r\n0,1, 1.50 ,1,1000.3\r\n0,2,1,1,-3.141592653589793\r\n",
            0..=8,
            1,
        )
        .unwrap();
        assert_eq!(rows[0].given, "0,1,1.50,1,1000.3");
        assert_eq!(rows[0].heading, reduce_heading(1000.3));
        assert_eq!(rows[1].heading, -std::f64::consts::PI, "within [-π, π] as an f64: unchanged");
        let e = parse_pose_rows("scene,step,x,y,heading\n0,1,1,1,1e30\n", 0..=8, 1).unwrap_err();
        assert_eq!(e, (2, "heading 1e30 is beyond ±1000000 rad".into()));
        assert!(parse_pose_rows("scene,step,x,y,heading\n0,1,1,1,-1000000\n", 0..=8, 1).is_ok());
    }

    #[test]
    fn headings_reduce_to_the_true_remainder_within_an_ulp() {
        // (h, h − 2π·round(h/2π) in (−π, π], computed with 100-digit decimals from Machin's
        // formula for π and rounded to f64).
        let reference = [
            (1000.3, 1.2735361584457048),
            (-30001.7, 0.5098417825246997),
            (700002.9, -0.4918875705265247),
            (-999999.5, 0.857564167085735),
            (1e6, -0.357564167085735),
            (4.0, -2.2831853071795867),
            (-3.5, 2.7831853071795867),
            (6.283185307179586, -2.4492935982947064e-16),
            (9.42477796076938, 3.1415926535897927),
        ];
        for (h, want) in reference {
            let got = reduce_heading(h);
            assert!((got - want).abs() <= 4.5e-16, "{h}: {got} vs {want}");
            assert!(got > -std::f64::consts::PI && got <= std::f64::consts::PI);
        }
        // What `rem_euclid(TAU)` gives at 1e6 is 3.9e-11 off: the test tells the two apart.
        let naive = 1e6f64.rem_euclid(std::f64::consts::TAU) - std::f64::consts::TAU;
        assert!((naive - -0.357564167085735).abs() > 1e-11);
    }
}
