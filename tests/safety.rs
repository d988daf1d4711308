//! Nothing lost, nothing silently wrong (issue 17): one test per defect, numbered as there, and
//! the defaults of items 13 and 16. Each failed on the code before its fix; every refusal is one
//! `error:` line, exit 1, and leaves the disk as it was.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[macro_use]
mod cli_common;
use cli_common::*;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad").join(name)
}

fn gen_seed(path: &Path, scenes: usize, seed: u64) {
    let o = run(&args!["gen", "--scenes", scenes.to_string(), "--seed", seed.to_string(), "--out", path]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Every entry below `dir` by relative name, with a regular file's bytes (nothing is opened
/// that is not one: a FIFO would block): a whole output to compare.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = |p: PathBuf| match std::fs::symlink_metadata(&p) {
        Ok(m) if m.is_file() => std::fs::read(p).unwrap(),
        _ => vec![],
    };
    listing(dir).into_iter().map(|n| (n.clone(), bytes(dir.join(&n)))).collect()
}

// 1. `<out>.tmp` is someone's file.
#[test]
fn d1_a_file_named_like_a_temporary_is_never_opened_or_removed() {
    let d = workdir("tmpnames");
    let set = d.join("s.mcap.tmp");
    gen_set(&set, 10);
    let q = d.join("q.csv.tmp");
    queries(&q, &[(0, 1, 1.0, 0.0, 0.0), (3, 2, 4.0, 1.0, 0.1)]);
    let fields_tmp = d.join("fields.tmp");
    std::fs::create_dir(&fields_tmp).unwrap();
    std::fs::write(fields_tmp.join("notes"), "x\n").unwrap();
    std::fs::copy(&set, fields_tmp.join("set.mcap")).unwrap();
    let before: Vec<(PathBuf, Vec<u8>)> = [&set, &q, &fields_tmp.join("notes"), &fields_tmp.join("set.mcap")]
        .map(|p| (p.clone(), std::fs::read(p).unwrap()))
        .into();
    for a in [
        args!["score", "--scenes", set, "--planner", "log", "--out", d.join("s.mcap")],
        args!["label", "--scenes", set, "--queries", q, "--out", d.join("q.csv")],
        args!["render", "--scenes", set, "--out", d.join("fields"), "--resolution", "16", "--limit", "2"],
        args![
            "render",
            "--scenes",
            fields_tmp.join("set.mcap"),
            "--out",
            d.join("fields"),
            "--resolution",
            "16",
            "--limit",
            "2"
        ],
    ] {
        let o = run(&a);
        assert!(o.status.success(), "{a:?}: {}", stderr(&o));
    }
    for (p, bytes) in &before {
        assert_eq!(&std::fs::read(p).unwrap(), bytes, "{} changed", p.display());
    }
    let left: Vec<String> = listing(&d).into_iter().filter(|n| !n.starts_with("fields/")).collect();
    assert_eq!(
        left,
        [
            "fields",
            "fields.tmp",
            "fields.tmp/notes",
            "fields.tmp/set.mcap",
            "q.csv",
            "q.csv.tmp",
            "s.mcap",
            "s.mcap.tmp"
        ]
    );
    std::fs::remove_dir_all(&d).unwrap();
}

// 2. A symlink or device `--out` is replaced by a regular file.
#[cfg(unix)]
#[test]
fn d2_a_link_or_a_fifo_as_the_output_is_refused_and_left_as_it_is() {
    let (d, set) = with_set("special", 2);
    let target = d.join("target.csv");
    std::fs::write(&target, "mine\n").unwrap();
    let link = d.join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let fifo = d.join("fifo");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let img = d.join("img");
    assert!(run(&args!["render", "--scenes", set, "--out", img, "--resolution", "16"]).status.success());
    let img_link = d.join("img-link");
    std::os::unix::fs::symlink(&img, &img_link).unwrap();
    let q = d.join("q.csv");
    queries(&q, &[(0, 1, 1.0, 0.0, 0.0)]);
    let before = tree(&d);
    for (a, expect) in [
        (args!["score", "--scenes", set, "--planner", "log", "--out", link], "link.csv: is a symbolic link"),
        (args!["label", "--scenes", set, "--queries", q, "--out", link], "link.csv: is a symbolic link"),
        (args!["gen", "--scenes", "2", "--out", link], "link.csv: is a symbolic link"),
        (args!["gen", "--scenes", "2", "--out", fifo], "fifo: is a FIFO"),
        (args!["import", "commonroad", fixture("minimal_2020a.xml"), "--out", fifo], "fifo: is a FIFO"),
        (args!["merge", "--out", fifo, q], "fifo: is a FIFO"),
        (args!["render", "--scenes", set, "--out", img_link, "--resolution", "16"], "img-link: is a symbolic link"),
    ] {
        assert_refused(&run(&a), expect);
        assert_eq!(tree(&d), before, "{a:?} changed something");
    }
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    std::fs::remove_dir_all(&d).unwrap();
}

/// Runs two commands at once (started together), returning both outputs.
fn at_once(a: &[String], b: &[String]) -> (Output, Output) {
    let start = |args: &[String]| {
        bin().args(args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap()
    };
    let (x, y) = (start(a), start(b));
    (x.wait_with_output().unwrap(), y.wait_with_output().unwrap())
}

// 3. Two writers, one output.
#[test]
fn d3_two_writers_of_one_output_each_publish_a_whole_output_or_fail() {
    let d = workdir("writers");
    let (ra, rb, same) = (d.join("a.mcap"), d.join("b.mcap"), d.join("same.mcap"));
    gen_seed(&ra, 400, 1);
    gen_seed(&rb, 400, 2);
    let (a, b) = (std::fs::read(&ra).unwrap(), std::fs::read(&rb).unwrap());
    let generate = |seed: &str| args!["gen", "--scenes", "400", "--seed", seed, "--threads", "1", "--out", same];
    for _ in 0..3 {
        let (x, y) = at_once(&generate("1"), &generate("2"));
        assert!(x.status.success() || y.status.success(), "{} / {}", stderr(&x), stderr(&y));
        let got = std::fs::read(&same).unwrap();
        // Whole: one writer's file, byte for byte, and readable.
        assert!(got == a || got == b, "the survivor is neither writer's whole output");
        assert_eq!(feasibleflow::scene::io::read_all(&same).unwrap().len(), 400);
        assert_eq!(listing(&d), ["a.mcap", "b.mcap", "same.mcap"]);
    }
    // Two renders of different sets into one directory: the survivor is one run's, whole.
    let (sa, sb) = (d.join("sa.mcap"), d.join("sb.mcap"));
    gen_seed(&sa, 6, 3);
    gen_seed(&sb, 6, 4);
    let render = |set: &Path, out: &Path| args!["render", "--scenes", set, "--out", out, "--resolution", "32"];
    for (set, out) in [(&sa, "ra"), (&sb, "rb")] {
        assert!(run(&render(set, &d.join(out))).status.success());
    }
    let (ta, tb) = (tree(&d.join("ra")), tree(&d.join("rb")));
    let rc = d.join("rc");
    for _ in 0..3 {
        let (x, y) = at_once(&render(&sa, &rc), &render(&sb, &rc));
        assert!(x.status.success() || y.status.success(), "{} / {}", stderr(&x), stderr(&y));
        let got = tree(&rc);
        assert!(got == ta || got == tb, "the directory mixes the two runs or lacks files: {:?}", listing(&rc));
    }
    let top: Vec<String> = listing(&d).into_iter().filter(|n| !n.contains('/')).collect();
    assert_eq!(top, ["a.mcap", "b.mcap", "ra", "rb", "rc", "sa.mcap", "same.mcap", "sb.mcap"]);
    std::fs::remove_dir_all(&d).unwrap();
}

// 4. A bad coordinate kills import.
#[cfg(unix)]
#[test]
fn d4_a_coordinate_far_out_is_refused_with_its_line_in_bounded_memory() {
    let d = workdir("far");
    for v in ["1e308", "1e12", "1e9"] {
        let file = fixture(&format!("bad/far_{v}.xml"));
        // 1 GiB of address space: the refusal must come before any geometry is built.
        let o = Command::new("sh")
            .arg("-c")
            .arg("ulimit -v 1048576; exec \"$0\" \"$@\"")
            .arg(env!("CARGO_BIN_EXE_feasibleflow"))
            .args(args!["import", "commonroad", file, "--out", d.join("o.mcap")])
            .output()
            .unwrap();
        assert_refused(&o, &format!("far_{v}.xml:15: <x>: '{v}' is outside ±100000 m, the bound on coordinates"));
        assert!(listing(&d).is_empty(), "{:?}", listing(&d));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `command` with `--shard I/N --out OUT-I.EXT` for I = 0..N, returning the N outputs.
fn shards(d: &Path, command: &[String], name: &str, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let out = d.join(format!("{name}{i}"));
            let mut a = command.to_vec();
            a.extend(args!["--shard", format!("{i}/{n}"), "--out", out]);
            let o = run(&a);
            assert!(o.status.success(), "{a:?}: {}", stderr(&o));
            out
        })
        .collect()
}

// 5. `merge` checks only sharded scene sets.
#[test]
fn d5_merge_refuses_what_is_not_the_shards_of_one_job_in_order() {
    let (d, set) = with_set("merge", 6);
    let other = d.join("other.mcap");
    gen_seed(&other, 6, 9);
    let q = d.join("q.csv");
    queries(&q, &[(0, 1, 1.0, 0.0, 0.0), (2, 2, 3.0, 0.5, 0.1), (4, 3, 6.0, -0.5, 0.0), (5, 8, 12.0, 0.0, 0.0)]);
    let q2 = d.join("q2.csv");
    queries(&q2, &[(1, 1, 1.0, 0.0, 0.0), (3, 2, 3.0, 0.5, 0.1), (4, 4, 6.0, -0.5, 0.0), (5, 8, 2.0, 0.0, 0.0)]);
    let s = shards(&d, &args!["score", "--scenes", set, "--planner", "log"], "s", 2);
    let l = shards(&d, &args!["label", "--scenes", set, "--queries", q, "--cpu"], "l", 2);
    let l2 = shards(&d, &args!["label", "--scenes", set, "--queries", q2, "--cpu"], "k", 2);
    let r = shards(&d, &args!["render", "--scenes", set, "--resolution", "16", "--steps", "4"], "r", 2);
    let r24 = shards(&d, &args!["render", "--scenes", set, "--resolution", "24", "--steps", "4"], "w", 2);
    let ro = shards(&d, &args!["render", "--scenes", other, "--resolution", "16", "--steps", "4"], "o", 2);
    let whole = d.join("whole.csv");
    assert!(run(&args!["score", "--scenes", set, "--planner", "log", "--out", whole]).status.success());
    let out = d.join("m");
    let before = listing(&d);
    for (inputs, expect) in [
        (vec![&s[1], &s[0]], "shard 1/2, given as input 0 of 2"),
        (vec![&s[0], &s[0]], "shard 0/2, given as input 1 of 2"),
        (vec![&l[0], &l2[1]], "a shard of job"),
        (vec![&r[0], &r24[1]], "a shard of job"),
        (vec![&r[0], &ro[1]], "a shard of job"),
        (vec![&whole, &whole], "not the output of a --shard I/N run"),
        (vec![&set, &set], "not the output of a --shard I/N run"),
    ] {
        let mut a = args!["merge", "--out", out];
        a.extend(inputs.iter().map(|p| p.arg()));
        assert_refused(&run(&a), expect);
        assert_eq!(listing(&d), before, "{a:?} left something");
    }
    // The shards of one job still merge into the single run's output.
    let o = run(&args!["merge", "--out", out, s[0], s[1]]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&whole).unwrap());
    std::fs::remove_dir_all(&d).unwrap();
}

// 7. Heading 1e30 is accepted and reduced wrongly.
#[test]
fn d7_a_heading_beyond_the_bound_is_refused_by_label_and_score() {
    let (d, set) = with_set("heading", 2);
    let q = d.join("q.csv");
    std::fs::write(&q, "scene,step,x,y,heading\n0,1,1,0,0\n1,4,2,0,1e30\n").unwrap();
    assert_refused(
        &run(&args!["label", "--scenes", set, "--queries", q, "--out", d.join("l.csv")]),
        "q.csv:3: heading 1e30 is beyond ±1000000 rad",
    );
    let t = d.join("t.csv");
    let mut plan = String::from("scene,step,x,y,heading\n");
    for s in 0..2 {
        for k in 1..=8 {
            plan += &format!("{s},{k},{},0,{}\n", 2 * k, if s == 1 && k == 3 { "-1e30" } else { "0" });
        }
    }
    std::fs::write(&t, plan).unwrap();
    assert_refused(&run(&args!["score", "--scenes", set, "--trajectories", t]), "t.csv:12: heading -1e30 is beyond");
    std::fs::remove_dir_all(&d).unwrap();
}

/// Overwrites the first f32 of tensor `name` (and of its EMA copy) in a safetensors file.
fn poison(path: &Path, name: &str, value: f32) {
    let mut bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    for key in [name.to_owned(), format!("ema.{name}")] {
        if let Some(t) = header.get(&key) {
            let at = 8 + n + t["data_offsets"][0].as_u64().unwrap() as usize;
            bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

// 8. A NaN weight in a checkpoint makes `plan` write NaN plans with exit 0.
#[test]
fn d8_a_non_finite_weight_is_refused_on_load_naming_the_tensor() {
    let (d, set) = with_set("nan", 12);
    let model = d.join("run");
    let o = run(&args!["train", "--scenes", set, "--out", model, "--preset", "tiny", "--variant", "m0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = model.join("checkpoint.safetensors");
    let bytes = std::fs::read(&ckpt).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let name = header
        .as_object()
        .unwrap()
        .keys()
        .find(|k| k.ends_with(".weight") && !["ema.", "adam.", "extra."].iter().any(|p| k.starts_with(p)))
        .unwrap()
        .clone();
    poison(&ckpt, &name, f32::NAN);
    let plans = d.join("plans.csv");
    let before = listing(&d);
    assert_refused(
        &run(&args!["plan", "--model", model, "--scenes", set, "--out", plans]),
        &format!("tensor {name}: element 0 is NaN, not finite"),
    );
    assert_refused(&run(&args!["eval", "--model", model, "--scenes", set]), &format!("tensor {name}"));
    assert_eq!(listing(&d), before);
    std::fs::remove_dir_all(&d).unwrap();
}

// 6. `train --resume` with another scene set of the same size trained on it silently.
#[test]
fn d6_resume_refuses_another_scene_set_and_says_where_it_continues() {
    let (d, set) = with_set("resume", 12);
    let other = d.join("other.mcap");
    gen_seed(&other, 12, 99);
    let model = d.join("run");
    let train = |scenes: &Path, extra: &[&str]| {
        let mut a = args!["train", "--scenes", scenes, "--out", model, "--preset", "tiny", "--variant", "m0"];
        a.extend(extra.iter().map(|x| x.to_string()));
        run(&a)
    };
    let o = train(&set, &["--stop-after", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = tree(&model);
    assert_refused(&train(&other, &["--resume"]), "is not the scene set");
    assert_eq!(tree(&model), before, "a refused resume changed the run");
    let o = train(&set, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("resuming after epoch 1 of 2 (step "), "{}", stderr(&o));
    // A finished run says so rather than "trained N steps in 0.1 s".
    let o = train(&set, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("resuming: the run is complete (2 of 2 epochs); nothing to train"), "{err}");
    assert!(!err.contains("trained "), "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}

// 9. A failed `train` left RUN/config.toml, so the retry said "not empty".
#[test]
fn d9_a_run_that_fails_before_its_first_checkpoint_leaves_nothing() {
    let (d, set) = with_set("failed", 12);
    let one = d.join("one.mcap");
    gen_seed(&one, 1, 5);
    let before = listing(&d);
    let fresh = d.join("run");
    let train = |scenes: &Path, out: &Path, variant: &str| {
        run(&args!["train", "--scenes", scenes, "--out", out, "--preset", "tiny", "--variant", variant])
    };
    assert_refused(&train(&one, &fresh, "m0"), "need at least the batch");
    assert_refused(&train(&set, &fresh, "m3"), "posttrain");
    assert_eq!(listing(&d), before, "a failed run left files");
    // A directory the user made stays, empty.
    std::fs::create_dir(&fresh).unwrap();
    assert_refused(&train(&one, &fresh, "m0"), "need at least the batch");
    assert!(listing(&fresh).is_empty(), "{:?}", listing(&fresh));
    // The retry with good options trains into it.
    let o = train(&set, &fresh, "m0");
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

// 13. `plan` and `eval` selected by imitation for every variant.
#[test]
fn d13_plan_and_eval_select_with_the_variants_own_selector_and_say_which() {
    let (d, set) = with_set("select", 12);
    let model = d.join("m2");
    let o = run(&args!["train", "--scenes", set, "--out", model, "--preset", "tiny", "--variant", "m2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let plan = |out: &Path, select: &[&str]| {
        let mut a = args!["plan", "--model", model, "--scenes", set, "--out", out];
        a.extend(select.iter().map(|x| x.to_string()));
        run(&a)
    };
    let (own, arr, imi) = (d.join("own.csv"), d.join("arr.csv"), d.join("imi.csv"));
    let o = plan(&own, &[]);
    assert!(stderr(&o).contains("ARR selection"), "{}", stderr(&o));
    let o = plan(&arr, &["--select", "arr"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = plan(&imi, &["--select", "imitation"]);
    assert!(stderr(&o).contains("imitation selection"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&own).unwrap(), std::fs::read(&arr).unwrap());
    let o = run(&args!["eval", "--model", model, "--scenes", set]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("(m2, ARR selection"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    // An m0 run keeps imitation.
    let m0 = d.join("m0");
    let o = run(&args!["train", "--scenes", set, "--out", m0, "--preset", "tiny", "--variant", "m0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&args!["eval", "--model", m0, "--scenes", set]);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("(m0, imitation selection"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    std::fs::remove_dir_all(&d).unwrap();
}

// 10. A corrupt MCAP summary gives a 10-line error with ANSI codes and a backtrace box.
#[test]
fn d10_a_corrupt_summary_is_one_plain_line() {
    let (d, set) = with_set("summary", 5);
    let mut bytes = std::fs::read(&set).unwrap();
    // The footer's summary_start: 28 bytes before the end (then summary offset, CRC, magic).
    let at = bytes.len() - 28;
    let summary_start = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
    bytes[summary_start + 20..summary_start + 28].fill(0xff);
    let bad = d.join("bad.mcap");
    // Since issue 24 the summary's CRC refuses the damage first; with the CRC zeroed (MCAP's
    // "not computed") the damaged record itself is the one line.
    let mut uncrc = bytes.clone();
    let n = uncrc.len();
    uncrc[n - 12..n - 8].fill(0);
    for (bytes, expect) in [
        (bytes, "bad.mcap: not a readable MCAP scene set (corrupt: the summary's CRC"),
        (uncrc, "bad.mcap: not a readable MCAP scene set (Record parse failed"),
    ] {
        std::fs::write(&bad, bytes).unwrap();
        for a in [
            args!["score", "--scenes", bad, "--planner", "log"],
            args!["render", "--scenes", bad, "--out", d.join("img")],
            args!["merge", "--out", d.join("m.mcap"), bad],
        ] {
            let o = run(&a);
            assert_refused(&o, expect);
            let err = stderr(&o);
            assert_eq!(err.lines().count(), 1, "{err}");
            assert!(!err.contains('\u{1b}') && !err.contains("Backtrace") && !err.contains(".rs:"), "{err}");
        }
    }
    // Corrupt bytes anywhere (a record length among them once asked for 7.5e18 bytes and
    // aborted): a clean failure of one line, or a read that the checksums let through.
    let whole = std::fs::read(&set).unwrap();
    for k in 0..24 {
        let mut bytes = whole.clone();
        let at = 8 + k * (whole.len() - 80) / 24;
        bytes[at..at + 64].iter_mut().for_each(|b| *b ^= 0x5a);
        std::fs::write(&bad, &bytes).unwrap();
        let o = run(&args!["score", "--scenes", bad, "--planner", "log"]);
        let err = stderr(&o);
        assert!(o.status.code() == Some(0) || o.status.code() == Some(1), "bytes {at}..: {err}");
        if !o.status.success() {
            assert_refused(&o, "bad.mcap");
            assert_eq!(err.lines().count(), 1, "bytes {at}..: {err}");
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

// 12. Say what a score cannot mean.
#[test]
fn d12_score_warns_when_the_map_lacks_where_the_log_drives() {
    let (d, set) = with_set("offmap", 8);
    let samples = feasibleflow::scene::io::read_all(&set).unwrap();
    let cut = d.join("cut.mcap");
    let mut w = feasibleflow::scene::SceneWriter::create(&cut, &Default::default()).unwrap();
    for (i, mut s) in samples.clone().into_iter().enumerate() {
        // A quarter of the scenes keep only a patch of road 300 m away: the log leaves the map.
        if i % 4 == 0 {
            let patch = vec![[300.0, -2.0], [310.0, -2.0], [310.0, 2.0], [300.0, 2.0]];
            s.map.drivable = vec![feasibleflow::scene::Polygon { exterior: patch, holes: vec![] }];
        }
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    let o = run(&args!["score", "--scenes", cut, "--planner", "log"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let warnings: Vec<String> = stderr(&o).lines().filter(|l| l.starts_with("warning:")).map(String::from).collect();
    assert_eq!(warnings.len(), 1, "{}", stderr(&o));
    assert!(
        warnings[0].contains("2 scenes of 8 (25.0%) have an expert pose whose centre is off the drivable region"),
        "{warnings:?}"
    );
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(table.starts_with("PDM score of log on 8 scenes (NAVSIM v1.1, x100)"), "{table}");
    let o = run(&args!["score", "--scenes", set, "--planner", "pdm-closed"]);
    assert!(o.status.success() && !stderr(&o).contains("warning:"), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("PDM score of pdm-closed on 8 scenes"));
    std::fs::remove_dir_all(&d).unwrap();
}

// 14. Progress only shows when stderr is a terminal.
#[test]
fn d14_without_a_terminal_progress_is_a_plain_line_every_few_seconds() {
    let d = workdir("progress");
    let o = bin()
        .args(args!["gen", "--scenes", "400", "--threads", "1", "--out", d.join("s.mcap")])
        .env("FEASIBLEFLOW_PROGRESS_SECONDS", "0.05")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<String> = stderr(&o).lines().filter(|l| l.starts_with("progress: ")).map(String::from).collect();
    assert!(!lines.is_empty(), "{}", stderr(&o));
    for l in &lines {
        let (count, rest) = l["progress: scenes ".len()..].split_once(' ').unwrap();
        let (pos, len) = count.split_once('/').unwrap();
        assert!(pos.parse::<u64>().unwrap() <= 400 && len == "400" && rest.contains("/s, "), "{l}");
    }
    // Work shorter than the interval (5 s by default) prints none.
    let o = run(&args!["gen", "--scenes", "1", "--out", d.join("one.mcap")]);
    assert!(!stderr(&o).contains("progress:"), "{}", stderr(&o));
    assert!(stderr(&o).starts_with("wrote 1 scene to "), "{}", stderr(&o));
    // Training prints its step line at the first step, then every interval and at the last.
    let o = bin()
        .args(args![
            "train",
            "--scenes",
            d.join("s.mcap"),
            "--out",
            d.join("run"),
            "--preset",
            "tiny",
            "--variant",
            "m0"
        ])
        .env("FEASIBLEFLOW_PROGRESS_SECONDS", "1000")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let steps: Vec<&str> =
        err.lines().filter(|l| l.starts_with("step ")).map(|l| l.split(':').next().unwrap()).collect();
    assert_eq!(steps.len(), 2, "{err}");
    let total = steps[1].split('/').nth(1).unwrap();
    assert_eq!(steps, [format!("step 1/{total}"), format!("step {total}/{total}")], "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}

// 15. Argument errors: exit 2 (the Unix convention for usage errors), the error and the usage.
#[test]
fn d15_a_usage_error_exits_2_with_the_error_and_the_usage_line() {
    for (a, expect) in [
        (args!["gen", "--bogus"], "error: unexpected argument '--bogus' found"),
        (args!["gen"], "error: the following required arguments were not provided: --out <FILE>"),
        (
            args!["render", "--scenes", "x", "--out", "y", "--resolution", "abc"],
            "error: invalid value 'abc' for '--resolution",
        ),
        (
            args!["gen", "--sceens", "3", "--out", "x"],
            "error: unexpected argument '--sceens' found; tip: a similar argument exists: '--scenes'",
        ),
        (args!["no-such-command"], "error: unrecognized subcommand 'no-such-command'"),
    ] {
        let o = run(&a);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
        let lines: Vec<&str> = err.lines().collect();
        assert!(!lines.is_empty() && lines.len() <= 2, "{a:?}: {err}");
        assert!(lines[0].starts_with(expect), "{a:?}: {err}");
        assert!(lines.get(1).is_none_or(|u| u.starts_with("Usage: feasibleflow ")), "{a:?}: {err}");
    }
    // Help and version are not errors.
    for a in [args!["gen", "--help"], args!["--version"]] {
        let o = run(&a);
        assert!(o.status.success() && o.stderr.is_empty(), "{a:?}");
    }
    let help = String::from_utf8_lossy(&run(&args!["train", "--help"]).stdout).into_owned();
    assert!(help.contains("m2 (m1 with the outcome ranker"), "{help}");
}
