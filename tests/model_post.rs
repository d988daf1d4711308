//! Pareto-ReinFlow post-training (variant m3) end to end on the tiny configuration: the online
//! policy starts equal to the behaviour policy (every ratio exactly 1 at the first update),
//! only the action MeanFlow and the exploration scale move (every other tensor, and the
//! rankers' EMA copies, stay the source's bit for bit), a stopped and resumed run equals the
//! uninterrupted one, and bad sources and options are one-line errors.

use std::path::{Path, PathBuf};
use std::process::Command;

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::model::net::groups;
use feasibleflow::model::{Config, Model, Variant};
use feasibleflow::nn::Nn;
use feasibleflow::scene::SceneWriter;
use feasibleflow::scene::synth::generate_set;
use feasibleflow::train::{self, post};

fn nn() -> Nn {
    Nn::new(GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter"))
}

fn tmp(what: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-post-{what}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_feasibleflow")).args(args).output().unwrap()
}

fn one_line_error(o: &std::process::Output) -> String {
    assert_eq!(o.status.code(), Some(1), "stderr {}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    lines[0].to_owned()
}

/// Parameters, EMA and the spec list of a checkpoint.
fn tensors(nn: &Nn, path: &Path) -> (Model, Vec<f32>, Vec<f32>) {
    let (m, _) = Model::load(nn, path, None).unwrap();
    let p = m.store.params.read(&nn.ctx).unwrap();
    let e = m.store.ema.as_ref().unwrap().read(&nn.ctx).unwrap();
    (m, p, e)
}

#[test]
fn post_training_moves_only_the_action_flow_and_scale_and_resumes_exactly() {
    let nn = nn();
    let samples = generate_set(31, 30);
    let dir = tmp("lib");
    let src = dir.join("m2");
    std::fs::create_dir_all(&src).unwrap();
    let mut cfg = Config::preset("tiny").unwrap();
    cfg.variant = Variant::M2;
    train::run(&nn, &samples, &cfg, &src, false, None, &mut |_| {}).unwrap();
    let source = train::RunDir::new(&src).checkpoint();
    let mut m3 = post::resolve(&cfg, &["post.scale_lr=3e-3".into(), "post.lr=1e-4".into()]).unwrap();
    m3.post.epochs = 2;
    assert_eq!(m3.variant, Variant::M3);
    let (full, half) = (dir.join("full"), dir.join("half"));
    for d in [&full, &half] {
        std::fs::create_dir_all(d).unwrap();
    }
    post::run(&nn, &samples, &source, &m3, &full, false, None, &mut |_| {}).unwrap();
    post::run(&nn, &samples, &source, &m3, &half, false, Some(1), &mut |_| {}).unwrap();
    post::run(&nn, &samples, &source, &m3, &half, true, None, &mut |_| {}).unwrap();
    let (a, b) = (
        std::fs::read(train::RunDir::new(&full).checkpoint()).unwrap(),
        std::fs::read(train::RunDir::new(&half).checkpoint()).unwrap(),
    );
    assert!(a == b, "a stopped and resumed post-training run equals the uninterrupted one");
    // The logs agree except for the measured speed.
    let rows = |d: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(d.join("metrics.csv")).unwrap();
        let rate = text.lines().next().unwrap().split(',').position(|h| h == "steps_per_s").unwrap();
        text.lines()
            .map(|l| l.split(',').enumerate().filter(|(i, _)| *i != rate).map(|(_, f)| f).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(rows(&full), rows(&half));

    // The first update's ratios are exactly 1: the online policy starts as the behaviour one.
    let text = std::fs::read_to_string(full.join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let first: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(first[col("step")], "1");
    assert_eq!(first[col("clip")].parse::<f64>().unwrap(), 0.0, "{text}");

    let (before, _, e0) = tensors(&nn, &source);
    let (after, p1, e1) = tensors(&nn, &train::RunDir::new(&full).checkpoint());
    assert_eq!(after.cfg().variant, Variant::M3);
    let mut moved = std::collections::BTreeMap::new();
    for s in &before.store.specs {
        let r = s.id.offset..s.id.offset + s.id.len;
        // Post-training starts from the weights the source plans with (its EMA); the frozen
        // groups stay there, live and EMA alike.
        let changed = e0[r.clone()] != p1[r.clone()];
        if s.group == groups::ACTION || s.group == groups::SCALE {
            *moved.entry(s.group.clone()).or_insert(false) |= changed;
        } else {
            assert!(!changed, "{} ({}) is frozen at the source's EMA weights", s.name, s.group);
            assert!(e0[r.clone()] == e1[r], "{} ({}): its EMA copy is the source's", s.name, s.group);
        }
    }
    assert_eq!(moved.get(groups::ACTION), Some(&true), "the action MeanFlow learns");
    // The scale starts at post.sigma0 whatever the source held, then moves.
    let id = before.planner.scale.unwrap();
    let sig = |s: f32| 0.01 + 0.29 / (1.0 + (-(s as f64)).exp());
    assert!(
        p1[id.offset..id.offset + id.len].iter().any(|&s| (sig(s) - m3.post.sigma0).abs() > 1e-7),
        "the scale learns"
    );
    assert_eq!(moved.get(groups::SCALE), Some(&true));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn posttrain_command_refuses_bad_sources_and_options_and_plans_with_arr() {
    let dir = tmp("cli");
    let set = dir.join("s.mcap");
    let mut w = SceneWriter::create(&set, &Default::default()).unwrap();
    for s in generate_set(32, 20) {
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    let s = set.to_str().unwrap();
    let train = |variant: &str| {
        let run = dir.join(variant);
        let o = cli(&[
            "train",
            "--scenes",
            s,
            "--out",
            run.to_str().unwrap(),
            "--preset",
            "tiny",
            "--variant",
            variant,
            "--set",
            "train.epochs=1",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        run
    };
    let (m1, m2) = (train("m1"), train("m2"));
    let out = dir.join("m3");
    let o = out.to_str().unwrap();
    let post = |model: &Path, extra: &[&str]| {
        cli(&[&["posttrain", "--model", model.to_str().unwrap(), "--scenes", s, "--out", o][..], extra].concat())
    };
    let e = one_line_error(&post(&m1, &[]));
    assert!(e.contains("no outcome ranker") && e.contains("m2"), "{e}");
    assert!(!out.exists(), "nothing written for a refused source");
    let e = one_line_error(&post(&m2, &["--set", "train.lr=1"]));
    assert!(e.contains("post.*"), "{e}");
    let e = one_line_error(&post(&m2, &["--set", "post.sigma0=0.5"]));
    assert!(e.contains("post.sigma0"), "{e}");
    let e = one_line_error(&cli(&[
        "train",
        "--scenes",
        s,
        "--out",
        dir.join("x").to_str().unwrap(),
        "--preset",
        "tiny",
        "--variant",
        "m3",
    ]));
    assert!(e.contains("posttrain"), "{e}");
    // A run stopped after its first epoch resumes; options that would change it are refused.
    assert!(post(&m2, &["--stop-after", "1"]).status.success());
    let e = one_line_error(&post(&m2, &[]));
    assert!(e.contains("not empty"), "{e}");
    let e = one_line_error(&post(&m2, &["--resume", "--set", "post.lr=1e-3"]));
    assert!(e.contains("--resume"), "{e}");
    let r = post(&m2, &["--resume"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // m3 plans like m2: one clean step and ARR; it cannot be post-trained again.
    let ev = cli(&["eval", "--model", o, "--scenes", s, "--select", "arr"]);
    assert!(
        ev.status.success() && String::from_utf8_lossy(&ev.stdout).contains("(m3, ARR selection"),
        "{}",
        String::from_utf8_lossy(&ev.stdout)
    );
    let again = dir.join("m4");
    let e = one_line_error(&cli(&["posttrain", "--model", o, "--scenes", s, "--out", again.to_str().unwrap()]));
    assert!(e.contains("already post-trained"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}
