//! The `label` and `render` commands end to end, including their refusals of bad input.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use feasibleflow::scene::SceneWriter;
use feasibleflow::util::Rng;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_feasibleflow"))
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_set(path: &Path, n: usize) {
    let mut rng = Rng::new(5);
    let mut w = SceneWriter::create(path, &Default::default()).unwrap();
    for i in 0..n {
        let mut s = common::random_sample(&mut rng, 6);
        s.token = format!("rand-{i}");
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
}

/// Runs the binary; returns (success, stderr).
fn run(args: &[&str]) -> (bool, String) {
    let out = bin().args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn last_line(stderr: &str) -> &str {
    stderr.lines().rev().find(|l| l.starts_with("error:")).unwrap_or("")
}

#[test]
fn label_gpu_and_cpu_agree_and_bad_input_is_refused_without_output() {
    let d = tmpdir("label");
    let set = d.join("set.mcap");
    write_set(&set, 5);
    let mut q = String::from("scene,step,x,y,heading\n");
    let mut rng = Rng::new(9);
    for _ in 0..301 {
        q += &format!(
            "{},{},{:.3},{:.3},{:.3}\n",
            rng.below(5),
            rng.below(9),
            rng.range(-20.0, 120.0),
            rng.range(-10.0, 10.0),
            rng.range(-3.0, 3.0)
        );
    }
    std::fs::write(d.join("q.csv"), &q).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let (ok, err) =
        run(&["label", "--scenes", &s(&set), "--queries", &s(&d.join("q.csv")), "--out", &s(&d.join("gpu.csv"))]);
    assert!(ok, "{err}");
    let (ok, err) = run(&[
        "label",
        "--cpu",
        "--scenes",
        &s(&set),
        "--queries",
        &s(&d.join("q.csv")),
        "--out",
        &s(&d.join("cpu.csv")),
    ]);
    assert!(ok, "{err}");
    let gpu = std::fs::read_to_string(d.join("gpu.csv")).unwrap();
    let cpu = std::fs::read_to_string(d.join("cpu.csv")).unwrap();
    assert_eq!(gpu.lines().count(), 302);
    assert!(gpu.starts_with("scene,step,x,y,heading,clearance,class\n"));
    for (g, c) in gpu.lines().zip(cpu.lines()).skip(1) {
        let f = |l: &str| l.split(',').map(str::to_owned).collect::<Vec<_>>();
        let (g, c) = (f(g), f(c));
        assert_eq!(g[..5], c[..5]);
        let (dg, dc): (f32, f32) = (g[5].parse().unwrap(), c[5].parse().unwrap());
        assert!((dg - dc).abs() <= 1e-3, "{g:?} vs {c:?}");
    }

    // Each bad input: one error line naming the problem, non-zero exit, no output file.
    let cases: Vec<(&str, String, &str)> = vec![
        ("bad-row", "scene,step,x,y,heading\n0,1,1,1,1\n0,1,zz,1,1\n".into(), "bad-row.csv:3"),
        ("nan", "scene,step,x,y,heading\n0,1,NaN,1,1\n".into(), "not finite"),
        ("range", "scene,step,x,y,heading\n0,1,1,1,1\n7,2,1,1,1\n".into(), "out of range"),
        ("step", "scene,step,x,y,heading\n0,9,1,1,1\n".into(), "step '9'"),
    ];
    for (name, text, expect) in cases {
        let qp = d.join(format!("{name}.csv"));
        std::fs::write(&qp, text).unwrap();
        let out = d.join(format!("{name}-out.csv"));
        let (ok, err) = run(&["label", "--scenes", &s(&set), "--queries", &s(&qp), "--out", &s(&out)]);
        assert!(!ok, "{name} accepted");
        assert!(last_line(&err).contains(expect), "{name}: {err}");
        assert!(!out.exists() && !d.join(format!("{name}-out.csv.tmp")).exists(), "{name} left output");
    }

    // Truncated and corrupt scene sets.
    let bytes = std::fs::read(&set).unwrap();
    std::fs::write(d.join("trunc.mcap"), &bytes[..bytes.len() * 2 / 3]).unwrap();
    let mut corrupt = bytes.clone();
    for b in corrupt.iter_mut().skip(200).take(400) {
        *b ^= 0x5a;
    }
    std::fs::write(d.join("corrupt.mcap"), &corrupt).unwrap();
    std::fs::write(d.join("junk.mcap"), b"not an mcap file at all").unwrap();
    for name in ["trunc", "corrupt", "junk"] {
        let out = d.join(format!("{name}.csv"));
        let (ok, err) = run(&[
            "label",
            "--scenes",
            &s(&d.join(format!("{name}.mcap"))),
            "--queries",
            &s(&d.join("q.csv")),
            "--out",
            &s(&out),
        ]);
        assert!(!ok, "{name} accepted");
        assert!(last_line(&err).contains(&format!("{name}.mcap")), "{name}: {err}");
        assert!(!out.exists(), "{name} left output");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn render_writes_one_png_per_scene_and_step_or_one_strip_per_scene() {
    let d = tmpdir("render");
    let set = d.join("set.mcap");
    write_set(&set, 3);
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let (ok, err) =
        run(&["render", "--scenes", &s(&set), "--out", &s(&d.join("img")), "--steps", "0,4-5", "--resolution", "37"]);
    assert!(ok, "{err}");
    let pngs = std::fs::read_dir(d.join("img"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png"))
        .count();
    assert_eq!(pngs, 9);
    let (ok, err) = run(&[
        "render",
        "--scenes",
        &s(&set),
        "--out",
        &s(&d.join("strip")),
        "--strip",
        "--heading",
        "lane",
        "--resolution",
        "32",
    ]);
    assert!(ok, "{err}");
    let strip = std::fs::read(d.join("strip/000002_rand-2_strip.png")).unwrap();
    let info = png::Decoder::new(std::io::Cursor::new(strip)).read_info().unwrap().info().clone();
    assert_eq!((info.width, info.height), (8 * 32, 32));
    let (ok, err) = run(&["render", "--scenes", &s(&set), "--out", &s(&d.join("x")), "--steps", "2-9"]);
    assert!(!ok && last_line(&err).contains("--steps"), "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}
