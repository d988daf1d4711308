//! `--shard I/N` and `merge`: three shards of `gen`, `import`, `label`, `render` and `score`,
//! merged in order, are byte for byte the single run's output; out-of-order or foreign shards
//! are refused.

use std::path::{Path, PathBuf};
use std::process::Command;

const N: usize = 3;

fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-shards-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary with `args`; panics with its stderr on failure.
fn ok(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_feasibleflow")).args(args).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

/// `command` run whole into `out`, and as N shards merged into `merged`.
fn single_and_merged(d: &Path, command: &[&str], name: &str, ext: &str) -> (PathBuf, PathBuf) {
    let whole = d.join(format!("{name}{ext}"));
    let mut a = command.to_vec();
    a.extend(["--out", whole.to_str().unwrap()]);
    ok(&a);
    let parts: Vec<String> = (0..N).map(|i| d.join(format!("{name}-{i}{ext}")).to_str().unwrap().to_owned()).collect();
    for (i, part) in parts.iter().enumerate() {
        let shard = format!("{i}/{N}");
        let mut a = command.to_vec();
        a.extend(["--shard", &shard, "--out", part]);
        ok(&a);
    }
    let merged = d.join(format!("{name}-merged{ext}"));
    let mut a = vec!["merge", "--out", merged.to_str().unwrap()];
    a.extend(parts.iter().map(String::as_str));
    ok(&a);
    (whole, merged)
}

fn same_bytes(a: &Path, b: &Path) {
    assert!(std::fs::read(a).unwrap() == std::fs::read(b).unwrap(), "{} and {} differ", a.display(), b.display());
}

fn same_tree(a: &Path, b: &Path) {
    let names = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name()).collect();
        v.sort();
        v
    };
    assert_eq!(names(a), names(b));
    for n in names(a) {
        same_bytes(&a.join(&n), &b.join(&n));
    }
}

#[test]
fn three_shards_merged_are_the_single_run_byte_for_byte() {
    let d = workdir("merge");
    // An odd count, so the shards differ in size (3, 3, 4 of 10 scenes).
    let (set, merged) = single_and_merged(&d, &["gen", "--scenes", "10", "--seed", "7"], "set", ".mcap");
    same_bytes(&set, &merged);
    let set = set.to_str().unwrap();

    let mut rng = feasibleflow::util::Rng::new(3);
    let mut q = String::from("scene,step,x,y,heading\n");
    for _ in 0..101 {
        let (scene, step) = (rng.below(10), rng.below(9));
        q += &format!(
            "{scene},{step},{:.3},{:.3},{:.3}\n",
            rng.range(-10.0, 60.0),
            rng.range(-6.0, 6.0),
            rng.range(-3.0, 3.0)
        );
    }
    let qp = d.join("q.csv");
    std::fs::write(&qp, q).unwrap();
    let (a, b) =
        single_and_merged(&d, &["label", "--scenes", set, "--queries", qp.to_str().unwrap()], "labels", ".csv");
    same_bytes(&a, &b);

    let (a, b) = single_and_merged(&d, &["score", "--scenes", set, "--planner", "pdm-closed"], "scores", ".csv");
    same_bytes(&a, &b);

    let (a, b) =
        single_and_merged(&d, &["render", "--scenes", set, "--resolution", "24", "--steps", "0,3,8"], "img", "");
    same_tree(&a, &b);
    assert_eq!(std::fs::read_dir(&a).unwrap().count(), 10 * 3 + 1);

    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad");
    let files: Vec<String> = ["minimal_2018a.xml", "minimal_2018b.xml", "minimal_2020a.xml"]
        .map(|f| fixtures.join(f).to_str().unwrap().to_owned())
        .into();
    let mut import = vec!["import", "commonroad"];
    import.extend(files.iter().map(String::as_str));
    let (a, b) = single_and_merged(&d, &import, "cr", ".mcap");
    same_bytes(&a, &b);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn more_shards_than_scenes_leave_empty_slices_that_still_merge() {
    let d = workdir("empty");
    // Two scenes in three shards: shard 0 is empty.
    let (set, merged) = single_and_merged(&d, &["gen", "--scenes", "2", "--seed", "5"], "set", ".mcap");
    same_bytes(&set, &merged);
    let set = set.to_str().unwrap();
    let (a, b) = single_and_merged(&d, &["score", "--scenes", set, "--planner", "log"], "scores", ".csv");
    same_bytes(&a, &b);
    let (a, b) = single_and_merged(&d, &["render", "--scenes", set, "--resolution", "16", "--steps", "4"], "img", "");
    same_tree(&a, &b);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn shards_out_of_order_or_of_another_job_are_refused() {
    let d = workdir("order");
    let p = |n: &str| d.join(n).to_str().unwrap().to_owned();
    for i in 0..2 {
        ok(&["gen", "--scenes", "4", "--seed", "1", "--shard", &format!("{i}/2"), "--out", &p(&format!("a{i}.mcap"))]);
        ok(&["gen", "--scenes", "4", "--seed", "2", "--shard", &format!("{i}/2"), "--out", &p(&format!("b{i}.mcap"))]);
    }
    for (inputs, expect) in [
        (vec![p("a1.mcap"), p("a0.mcap")], "shard 1/2, given as input 0"),
        (vec![p("a0.mcap")], "shard 0/2, given as input 0 of 1"),
        (vec![p("a0.mcap"), p("b1.mcap")], "'seed' differs"),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_feasibleflow"))
            .args(["merge", "--out", &p("m.mcap")])
            .args(&inputs)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(1) && err.contains(expect), "{inputs:?}: {err}");
        assert!(!d.join("m.mcap").exists());
    }
    std::fs::remove_dir_all(&d).unwrap();
}
