//! The study layer (`feasibleflow ablate`): which jobs a `--shard I/N` does (a case written out
//! by hand), the tables from small outputs alone (a hand-written fixture with hand-computed
//! figures, and the committed results/seed-sweep-val/), shards with a collecting run against
//! one run, and every refusal of a run of another identity, with `--force` retraining it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use feasibleflow::model::Variant;
use feasibleflow::scene::SceneWriter;
use feasibleflow::scene::synth::generate_set;
use feasibleflow::study::{Job, jobs, of_shard};
use feasibleflow::util::shard::Shard;

fn cli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_feasibleflow")).args(args).output().unwrap()
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmp(what: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-study-{what}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stdout(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr_ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The one `error:` line of a refused command (exit 1, no panic).
fn refusal(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "stdout {} stderr {err}", String::from_utf8_lossy(&o.stdout));
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    lines[0].to_owned()
}

/// Every file under `dir` (relative path -> bytes).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn copy_dir(from: &Path, to: &Path) {
    for (rel, bytes) in files(from) {
        let p = to.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

#[test]
fn shards_deal_the_jobs_round_in_the_documented_order() {
    let v = [Variant::M0, Variant::M1, Variant::M2, Variant::M3];
    let all = jobs(&v, 2);
    // Variant by variant in --variants order, then seed; m3 rides in its m2's job.
    let job = |runs: &[Variant], seed| Job { seed, runs: runs.to_vec() };
    let m23 = [Variant::M2, Variant::M3];
    let want = vec![
        job(&[Variant::M0], 0),
        job(&[Variant::M0], 1),
        job(&[Variant::M1], 0),
        job(&[Variant::M1], 1),
        job(&m23, 0),
        job(&m23, 1),
    ];
    assert_eq!(all, want);
    assert_eq!(all[4].name(), "m2-s0 + m3-s0");
    // Shard I/N takes the jobs j with j mod N = I: 1/3 gets jobs 1 and 4.
    let numbers =
        |i, n| -> Vec<usize> { of_shard(all.clone(), Shard { index: i, count: n }).iter().map(|j| j.0).collect() };
    assert_eq!(numbers(0, 3), [0, 3]);
    assert_eq!(numbers(1, 3), [1, 4]);
    assert_eq!(numbers(2, 3), [2, 5]);
    assert_eq!(of_shard(all.clone(), Shard { index: 1, count: 3 })[1].1, job(&m23, 0));
    assert_eq!(numbers(0, 1), [0, 1, 2, 3, 4, 5]);
    assert_eq!(numbers(0, 2), [0, 2, 4], "with N = the seed count, each shard gets one seed of every variant");
    assert!(numbers(7, 8).is_empty(), "more shards than jobs: the last ones have none");
    // m3e rides with m2e, wherever the list puts it after its source.
    let e = jobs(&[Variant::M2e, Variant::M0, Variant::M3e], 1);
    assert_eq!(e, vec![job(&[Variant::M2e, Variant::M3e], 0), job(&[Variant::M0], 0)]);
}

#[test]
fn a_bad_shard_is_one_line_and_writes_nothing() {
    let d = tmp("shard-args");
    let out = d.join("abl");
    for bad in ["2/2", "0/0", "x", "1", "-1/2", "1/2/3"] {
        let shard = format!("--shard={bad}");
        let o = cli(&["ablate", "--train", "no.mcap", "--test", "no2.mcap", "--out", out.to_str().unwrap(), &shard]);
        let e = refusal(&o);
        assert!(e.contains(&format!("--shard '{bad}'")) && e.contains("0 ≤ I < N (I counts from 0)"), "{e}");
        assert!(!out.exists());
    }
    let o = cli(&["ablate", "--tabulate-only", "--out", out.to_str().unwrap(), "--shard", "0/2"]);
    assert_eq!(o.status.code(), Some(2), "--shard with --tabulate-only is a usage error");
    std::fs::remove_dir_all(d).unwrap();
}

/// tests/fixtures/ablation/: m0 and m1, seeds 0..2, two test scenes (all of NC, DAC, TTC and
/// comfort 1, EP = PDMS), source seeds 0 and 1.
#[test]
fn tabulation_from_a_committed_fixture_by_hand() {
    let dir = root().join("tests/fixtures/ablation");
    let before = files(&dir);
    let t = stdout(&cli(&["ablate", "--tabulate-only", "--out", dir.to_str().unwrap()]));
    assert_eq!(files(&dir), before, "--tabulate-only writes nothing");
    // The title from the runs' identities; the scenes from eval.csv.
    assert!(
        t.starts_with(
            "Test set: fixture.mcap (2 scenes). Mean ± sample standard deviation over training seeds 0..2; each seed's \
             figure is the mean over source seeds 0, 1;"
        ),
        "{t}"
    );
    // m0's PDMS per seed is the mean of its two scenes x100: (0.8 + 0.9) / 2 = 85, (0.7 + 0.8) / 2 = 75,
    // (0.9 + 1.0) / 2 = 95: mean 85, sd sqrt((0 + 100 + 100) / 2) = 10.
    let all = "100.0 ± 0.0 | 100.0 ± 0.0 | 100.0 ± 0.0 | 100.0 ± 0.0";
    // m1: 90, 80, 95: mean 88.33, sd sqrt((1.667² + 8.333² + 6.667²) / 2) = sqrt(58.33) = 7.64.
    // m1 − m0 by seed: +5, +5, 0: mean 3.33, sd 5/sqrt(3) = 2.887; t(2) = 4.303, half-width
    // 4.303 · 2.887 / sqrt(3) = 7.172: [-3.84, +10.51].
    // Selectors (mean over the source seeds, then over seeds): m0 imitation (84, 86), (74, 76),
    // (94, 96) -> 85, 75, 95; nearest (80, 82) -> 81 each; oracle 96.
    // Field (m1): reconstructed accuracy 0.7, 0.6, 0.8 -> 0.700 ± 0.100, AUC 0.9 each;
    // predicted accuracy 0.5, 0.6, 0.7 -> 0.600 ± 0.100, AUC 0.80, 0.85, 0.90 -> 0.850 ± 0.050.
    // The baselines are baselines.csv's (its test digest is the runs'): 95.04 -> 95.0.
    for row in [
        format!("| m0 | 3 | {all} | 85.0 ± 10.0 | 85.0 ± 10.0 |"),
        format!("| m1 | 3 | {all} | 88.3 ± 7.6 | 88.3 ± 7.6 |"),
        "| log replay | - | 100.0 | 100.0 | 100.0 | 100.0 | 90.0 | 95.0 |".into(),
        "| constant velocity | - | 80.0 | 80.0 | 80.0 | 100.0 | 50.0 | 47.3 |".into(),
        "| m1 − m0 | s0 +5.0, s1 +5.0, s2 +0.0 | +3.33 | [-3.8, +10.5] |".into(),
        "| m0 | 3 | 85.0 ± 10.0 | - | 81.0 ± 0.0 | 96.0 ± 0.0 |".into(),
        "| m1 | 3 | 88.3 ± 7.6 | - | 80.0 ± 0.0 | 98.0 ± 0.0 |".into(),
        "| m1 | 3 | 0.700 ± 0.100 | 0.900 ± 0.000 | 0.600 ± 0.100 | 0.850 ± 0.050 |".into(),
        "| m0 | s0 10.5 s (load 0.5..0.7); s1 11.5 s (load 0.5..0.7); s2 12.5 s (load 0.5..0.7) |".into(),
        "- m0: s0 85.0, s1 75.0, s2 95.0\n- m1: s0 90.0, s1 80.0, s2 95.0\n".into(),
    ] {
        assert!(t.contains(&row), "{row}\nnot in\n{t}");
    }
    // Runs that were not tested alike do not tabulate together; an empty folder has no runs.
    let d = tmp("mixed");
    copy_dir(&dir, &d);
    std::fs::remove_file(d.join("m1-s1/identity.toml")).unwrap();
    let e = refusal(&cli(&["ablate", "--tabulate-only", "--out", d.to_str().unwrap()]));
    assert!(e.contains("runs m0-s0 and m1-s1 differ: one has an identity.toml, the other predates them"), "{e}");
    let id = std::fs::read_to_string(dir.join("m1-s1/identity.toml")).unwrap();
    std::fs::write(d.join("m1-s1/identity.toml"), id.replace("00000000000000aa", "00000000000000ab")).unwrap();
    let e = refusal(&cli(&["ablate", "--tabulate-only", "--out", d.to_str().unwrap()]));
    assert!(e.contains("runs m0-s0 and m1-s1 were tested on different test sets"), "{e}");
    let empty = d.join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = refusal(&cli(&["ablate", "--tabulate-only", "--out", empty.to_str().unwrap()]));
    assert!(e.contains("no tested run"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
    // --seeds 2 and --variants m0 tabulate only those runs (one pair fewer: no interval).
    let t = stdout(&cli(&[
        "ablate",
        "--tabulate-only",
        "--out",
        dir.to_str().unwrap(),
        "--seeds",
        "2",
        "--variants",
        "m0",
    ]));
    assert!(t.contains("training seeds 0..1") && t.contains("| m0 | 2 | ") && !t.contains("| m1 |"), "{t}");
    assert!(t.contains("- m0: s0 85.0, s1 75.0\n"), "{t}");
}

/// results/seed-sweep-val/ holds the small outputs of an 8-seed sweep made before identities
/// (no identity.toml, no baselines.csv, no checkpoints) and the results.md written then: the
/// tabulation gives every figure of it again, without the baselines (they need the test set).
#[test]
fn tabulation_from_the_committed_seed_sweep_gives_its_results_again() {
    let dir = root().join("results/seed-sweep-val");
    let committed = std::fs::read_to_string(dir.join("results.md")).unwrap();
    let t = stdout(&cli(&["ablate", "--tabulate-only", "--out", dir.to_str().unwrap()]));
    let (title, body) = t.split_once('\n').unwrap();
    assert!(title.starts_with("Test set: (not recorded) (500 scenes).") && title.contains("No baselines"), "{title}");
    assert!(title.contains("training seeds 0..7; each seed's figure is the mean over source seeds 0;"), "{title}");
    let baseline =
        |l: &&str| ["| log replay |", "| constant velocity |", "| PDM-Closed |"].iter().any(|b| l.starts_with(b));
    let want: Vec<&str> = committed.lines().skip(1).filter(|l| !baseline(l)).collect();
    assert_eq!(body.lines().collect::<Vec<_>>(), want);
    assert!(body.contains("| m1 − m0 | s0 +0.4, s1 -18.7,") && body.contains("| +1.88 | [-8.9, +12.7] |"), "{body}");
}

fn write_set(dir: &Path, name: &str, seed: u64, n: usize) -> String {
    let p = dir.join(name);
    let mut w = SceneWriter::create(&p, &Default::default()).unwrap();
    for s in generate_set(seed, n) {
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    p.to_str().unwrap().to_owned()
}

/// results.md without its one table of wall times.
fn without_timing(results: &str) -> String {
    let start = results.find("\nTraining wall time").expect("a timing table");
    let end = start + results[start..].find("\nPDMS per training seed").unwrap();
    format!("{}{}", &results[..start], &results[end..])
}

/// The tiny study every end-to-end test here runs: m0, m2 and m3 with two training seeds
/// (jobs: 0 m0-s0, 1 m0-s1, 2 m2-s0 + m3-s0, 3 m2-s1 + m3-s1).
fn study<'a>(train: &'a str, test: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "ablate",
        "--train",
        train,
        "--test",
        test,
        "--out",
        out,
        "--preset",
        "tiny",
        "--seeds",
        "2",
        "--variants",
        "m0,m2,m3",
        "--source-seeds",
        "0,1",
        "--set",
        "train.epochs=1",
        "--set",
        "post.epochs=1",
    ];
    a.extend_from_slice(extra);
    a
}

fn dirs(out: &Path) -> Vec<String> {
    let mut d: Vec<String> =
        std::fs::read_dir(out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    d.sort();
    d
}

#[test]
fn shards_and_a_collecting_run_tabulate_as_one_run_and_other_identities_are_refused() {
    let d = tmp("e2e");
    let (tr, te) = (write_set(&d, "train.mcap", 26, 24), write_set(&d, "test.mcap", 27, 6));
    let (tr2, te2) = (write_set(&d, "train2.mcap", 28, 24), write_set(&d, "test2.mcap", 29, 5));
    let (sharded, single) = (d.join("sharded"), d.join("single"));
    let (sh, si) = (sharded.to_str().unwrap(), single.to_str().unwrap());

    // Shard 0/3 does jobs 0 and 3, 1/3 job 1, 2/3 job 2; none writes the tables.
    let e = stderr_ok(&cli(&study(&tr, &te, sh, &["--shard", "0/3"])));
    assert!(e.contains("shard 0/3: jobs 0 (m0-s0), 3 (m2-s1 + m3-s1) of 4; 3 of 3 runs to do"), "{e}");
    assert_eq!(dirs(&sharded), ["ablation.toml", "m0-s0", "m2-s1", "m3-s1"]);
    stderr_ok(&cli(&study(&tr, &te, sh, &["--shard", "1/3"])));
    assert_eq!(dirs(&sharded), ["ablation.toml", "m0-s0", "m0-s1", "m2-s1", "m3-s1"]);
    let o = cli(&study(&tr, &te, sh, &["--shard", "2/3"]));
    assert!(stdout(&o).is_empty(), "a shard prints no table");
    assert!(!sharded.join("results.md").exists() && !sharded.join("baselines.csv").exists());
    for run in ["m0-s0", "m2-s1", "m3-s1"] {
        let names = dirs(&sharded.join(run));
        for f in ["config.toml", "metrics.csv", "eval.csv", "selectors.csv", "timing.csv", "identity.toml"] {
            assert!(names.iter().any(|n| n == f), "{run}: {names:?}");
        }
    }
    // The collecting run trains nothing and tabulates all six runs.
    let e = stderr_ok(&cli(&study(&tr, &te, sh, &[])));
    assert!(e.contains("0 of 6 runs to do"), "{e}");
    // One run of the whole study gives the same tables and the same run outputs.
    let table = stdout(&cli(&study(&tr, &te, si, &[])));
    let results = std::fs::read_to_string(single.join("results.md")).unwrap();
    assert_eq!(table, results);
    assert_eq!(without_timing(&std::fs::read_to_string(sharded.join("results.md")).unwrap()), without_timing(&results));
    let (a, b) = (files(&sharded), files(&single));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        let timed = name.ends_with("timing.csv") || name.ends_with("metrics.csv") || name.ends_with("results.md");
        if !timed && !name.ends_with(".png") && !name.ends_with(".safetensors") {
            assert!(*bytes == b[name], "{name} differs");
        }
    }
    // --tabulate-only reads back exactly what the collecting run wrote.
    assert_eq!(stdout(&cli(&["ablate", "--tabulate-only", "--out", si, "--variants", "m0,m2,m3"])), results);

    refusals(&d, &single, [&tr, &te, &tr2, &te2]);
    std::fs::remove_dir_all(d).unwrap();
}

/// Every way a run under --out is not its job's, on the finished study `single`.
fn refusals(d: &Path, single: &Path, [tr, te, tr2, te2]: [&String; 4]) {
    let si = single.to_str().unwrap();
    let untouched = files(single);
    let refuse = |args: Vec<&str>, want: &[&str]| {
        let e = refusal(&cli(&args));
        for w in want {
            assert!(e.contains(w), "{w} not in {e}");
        }
        assert!(files(single) == untouched, "{args:?} changed the folder");
    };
    refuse(
        study(tr2, te, si, &[]),
        &[
            "ablate: run m0-s0 was trained on another training set (digest ",
            "train2.mcap",
            "use --force",
            "(5 more runs",
        ],
    );
    refuse(
        study(tr, te, si, &["--set", "train.lr=0.002"]),
        &[
            "run m0-s0 was trained with another configuration (its config.toml has [train] `lr = 0.001` where the job's has `lr = 0.002`)",
        ],
    );
    refuse(
        study(tr, te, si, &["--set", "m3:post.sigma0=0.1"]),
        &[
            "run m3-s0 was trained with another configuration (its config.toml has [post] `sigma0 = 0.05` where the job's has `sigma0 = 0.1`)",
            "(1 more run is refused too)",
        ],
    );

    // Another test set with only the small outputs (no checkpoints): refused, not mixed.
    let small = d.join("small");
    copy_dir(single, &small);
    for run in ["m0-s0", "m0-s1", "m2-s0", "m2-s1", "m3-s0", "m3-s1"] {
        std::fs::remove_file(small.join(run).join("checkpoint.safetensors")).unwrap();
    }
    let sm = small.to_str().unwrap();
    let e = refusal(&cli(&study(tr, te2, sm, &[])));
    assert!(
        e.contains("run m0-s0 was tested on another test set") && e.contains("no checkpoint to retest from"),
        "{e}"
    );
    let mut one_seed = study(tr, te, sm, &[]);
    *one_seed.iter_mut().find(|a| **a == "0,1").unwrap() = "0";
    let e = refusal(&cli(&one_seed));
    assert!(e.contains("was tested with source seeds 0, 1 (this job's: 0)"), "{e}");
    // The small outputs alone still tabulate, and m3 cannot be post-trained without m2's checkpoint.
    assert!(stderr_ok(&cli(&study(tr, te, sm, &[]))).contains("0 of 6 runs to do"));
    std::fs::remove_dir_all(small.join("m3-s1")).unwrap();
    let e = refusal(&cli(&study(tr, te, sm, &[])));
    assert!(e.contains("run m3-s1 is post-trained from m2-s1, whose checkpoint is not under --out"), "{e}");

    // A folder that is not an ablation's is refused, even with --force, and left as it was.
    for (name, file) in [("notes", "notes.txt"), ("mine", "results.md")] {
        let f = d.join(name);
        std::fs::create_dir_all(&f).unwrap();
        std::fs::write(f.join(file), "mine\n").unwrap();
        for force in [&[][..], &["--force"][..]] {
            let e = refusal(&cli(&study(tr, te, f.to_str().unwrap(), force)));
            assert!(e.contains(&format!("is not an ablation folder: it holds {file} and no ablation.toml")), "{e}");
            assert_eq!(dirs(&f), [file]);
            assert_eq!(std::fs::read_to_string(f.join(file)).unwrap(), "mine\n");
        }
    }

    // A run from before identities: refused; --force retrains it (and only it).
    let old = d.join("old");
    copy_dir(single, &old);
    std::fs::remove_file(old.join("m0-s1/identity.toml")).unwrap();
    let o = old.to_str().unwrap();
    let e = refusal(&cli(&study(tr, te, o, &[])));
    assert!(
        e.contains("run m0-s1 predates run identities (it has no identity.toml)") && !e.contains("more run"),
        "{e}"
    );
    // While another process holds the run (here: this test), it is not touched.
    let held = std::fs::File::open(old.join("m0-s1")).unwrap();
    held.try_lock().unwrap();
    let e = refusal(&cli(&study(tr, te, o, &["--force"])));
    assert!(e.contains("m0-s1: another process is training or testing this run now"), "{e}");
    drop(held);
    let e = stderr_ok(&cli(&study(tr, te, o, &["--force"])));
    assert!(
        e.contains("1 of 6 runs to do")
            && e.contains("m0-s1: predates run identities")
            && e.contains("retraining it (--force)"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(old.join("m0-s1/identity.toml")).unwrap(),
        std::fs::read(single.join("m0-s1/identity.toml")).unwrap()
    );

    // Another test set with the checkpoints there: every run is retested from its checkpoint,
    // and the baselines are scored on that set too.
    let e = stderr_ok(&cli(&study(tr, te2, o, &[])));
    assert!(e.contains("6 of 6 runs to do") && e.matches("retesting it from its checkpoint").count() == 6, "{e}");
    assert!(e.contains("trained 0 steps"), "{e}");
    let r = std::fs::read_to_string(old.join("results.md")).unwrap();
    assert!(r.starts_with(&format!("Test set: {te2} (5 scenes).")), "{r}");
    assert_eq!(std::fs::read_to_string(old.join("m2-s0/eval.csv")).unwrap().lines().count(), 1 + 5);
    let b = std::fs::read_to_string(old.join("baselines.csv")).unwrap();
    let digest = std::fs::read_to_string(old.join("m2-s0/identity.toml")).unwrap();
    let test_set = digest.lines().find_map(|l| l.strip_prefix("test_set = ")).unwrap().trim_matches('"').to_owned();
    assert!(b.lines().skip(1).all(|l| l.starts_with(&format!("{test_set},"))), "{b}\n{digest}");

    // --force retrains the runs of another configuration in place.
    let e = stderr_ok(&cli(&study(tr, te2, o, &["--set", "m0:train.lr=0.002", "--force"])));
    assert!(e.contains("2 of 6 runs to do") && e.matches("retraining it (--force)").count() == 2, "{e}");
    assert!(std::fs::read_to_string(old.join("m0-s0/config.toml")).unwrap().contains("lr = 0.002"));
    assert!(stderr_ok(&cli(&study(tr, te2, o, &["--set", "m0:train.lr=0.002"]))).contains("0 of 6 runs to do"));
}
