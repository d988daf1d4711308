//! `feasibleflow score` end to end on a small hand-built set: the three planners run and
//! write their rows, and a bad trajectories CSV fails with its line and leaves no output.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use feasibleflow::eval::csv::{EPDMS_HEADER, TRAJECTORY_HEADER};
use feasibleflow::eval::fixtures::{add_car_ahead, straight_road};
use feasibleflow::scene::io::SceneWriter;
use feasibleflow::scene::sample::LogTime;

fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-score-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Three scenes: free road, a slow leader, a leader at our speed.
fn write_set(dir: &Path) -> PathBuf {
    let path = dir.join("set.mcap");
    let mut w = SceneWriter::create(&path, &BTreeMap::new()).unwrap();
    for (i, leader) in [None, Some(3.0), Some(10.0)].into_iter().enumerate() {
        let mut s = straight_road(10.0, 12.0);
        s.token = format!("scene-{i}");
        if let Some(v) = leader {
            add_car_ahead(&mut s, 15.0, 0.0, v);
        }
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    path
}

fn score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_feasibleflow")).arg("score").args(args).output().unwrap()
}

fn csv_rows(scene: &str, speed: f64, skip: Option<usize>) -> String {
    (1..=8).filter(|s| Some(*s) != skip).map(|s| format!("{scene},{s},{},0,0\n", speed * 0.5 * s as f64)).collect()
}

#[test]
fn planners_score_every_scene_and_write_rows() {
    let dir = workdir("planners");
    let set = write_set(&dir);
    for planner in ["log", "constant-velocity", "pdm-closed"] {
        let out = dir.join(format!("{planner}.csv"));
        let r = score(&["--scenes", set.to_str().unwrap(), "--planner", planner, "--out", out.to_str().unwrap()]);
        assert!(r.status.success(), "{planner}: {}", String::from_utf8_lossy(&r.stderr));
        let table = String::from_utf8_lossy(&r.stdout);
        assert!(table.contains("PDMS") && table.contains("3 scenes"), "{table}");
        let rows = std::fs::read_to_string(&out).unwrap();
        assert_eq!(rows.lines().count(), 4, "{rows}");
        assert!(rows.lines().nth(1).unwrap().starts_with("0,scene-0,"));
    }
    // Constant velocity runs into the slow leader: scene-1 gets NC 0.
    let cv = std::fs::read_to_string(dir.join("constant-velocity.csv")).unwrap();
    assert!(cv.lines().nth(2).unwrap().starts_with("1,scene-1,0,"), "{cv}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_trajectory_files_name_their_line_and_write_nothing() {
    let dir = workdir("bad");
    let set = write_set(&dir);
    let good: String = (0..3).map(|i| csv_rows(&i.to_string(), 10.0, None)).collect();
    let cases = [
        ("missing", format!("{TRAJECTORY_HEADER}\n{}{}", good, csv_rows("9", 1.0, Some(5))), "missing.csv:26:"),
        (
            "number",
            format!("{TRAJECTORY_HEADER}\n{}0,1,1e,0,0\n", good.replacen("0,1,5,0,0\n", "", 1)),
            "number.csv:25:",
        ),
        ("unknown", format!("{TRAJECTORY_HEADER}\n{}{}", good, csv_rows("3", 1.0, None)), "unknown.csv:26:"),
    ];
    for (name, text, line) in cases {
        let t = dir.join(format!("{name}.csv"));
        std::fs::write(&t, text).unwrap();
        let out = dir.join(format!("{name}-scores.csv"));
        let r = score(&[
            "--scenes",
            set.to_str().unwrap(),
            "--trajectories",
            t.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{name}: {err}");
        assert!(err.contains(line) && err.lines().filter(|l| l.starts_with("error:")).count() == 1, "{name}: {err}");
        assert!(!out.exists(), "{name}: output written");
    }
    let t = dir.join("good.csv");
    std::fs::write(&t, format!("{TRAJECTORY_HEADER}\n{good}")).unwrap();
    let r = score(&["--scenes", set.to_str().unwrap(), "--trajectories", t.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn epdms_scores_every_scene_and_extended_comfort_pairs_consecutive_frames() {
    // Scenes 0 and 1 are frames 0.5 s apart of one log; scene 2 is of another log.
    let dir = workdir("epdms");
    let path = dir.join("set.mcap");
    let mut w = SceneWriter::create(&path, &BTreeMap::new()).unwrap();
    for (i, (log, time)) in [("drive", 1.0), ("drive", 1.5), ("other", 1.5)].into_iter().enumerate() {
        let mut s = straight_road(10.0, 12.0);
        s.token = format!("scene-{i}");
        s.source = Some(LogTime { log: log.into(), time, failed_checks: vec![] });
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    let out = dir.join("epdms.csv");
    let r = score(&[
        "--scenes",
        path.to_str().unwrap(),
        "--planner",
        "log",
        "--metric",
        "epdms",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let table = String::from_utf8_lossy(&r.stdout);
    assert!(table.contains("EPDMS") && table.contains("EC over 1 scene with a previous frame"), "{table}");
    let rows = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = rows.lines().collect();
    assert_eq!(lines[0], EPDMS_HEADER);
    let ec = |i: usize| lines[i + 1].split(',').nth(10).unwrap().to_owned();
    // The log replays are identical plans 0.5 s apart: their overlap agrees, EC 1.
    assert_eq!((ec(0), ec(1), ec(2)), (String::new(), "1".to_owned(), String::new()), "{rows}");
    let bad = score(&["--scenes", path.to_str().unwrap(), "--planner", "log", "--metric", "v3"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("pdms"));
    std::fs::remove_dir_all(&dir).unwrap();
}
