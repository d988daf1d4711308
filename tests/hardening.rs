//! What a careful user trips over (issue 12): one test per defect, numbered as there, and the
//! bad-input sweep. Every failure is one `error:` line, exit status 1, and leaves the disk as it
//! was: no output, no `.tmp`, no input overwritten.

use std::path::Path;
use std::process::Command;

use feasibleflow::scene::SceneWriter;

#[macro_use]
mod cli_common;
use cli_common::*;

// 1. Headless noise.
#[test]
fn d1_a_headless_gpu_run_prints_only_the_tools_own_lines() {
    let d = workdir("headless");
    let o = bin()
        .args(args!["demo", "--scenes", "2", "--preset", "tiny", "--train-scenes", "12", "--out", d.join("demo")])
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("XDG_RUNTIME_DIR"), "{err}");
    for line in err.lines() {
        assert!(
            [
                "adapter:",
                "networks: ",
                "generated ",
                "labelled ",
                "rendered ",
                "training ",
                "epoch ",
                "trained ",
                "planned ",
                "wrote ",
                "progress: "
            ]
            .iter()
            .any(|p| line.starts_with(p)),
            "a line that is not the tool's: {line}"
        );
    }
    std::fs::remove_dir_all(&d).unwrap();
}

// 2. Work done, then lost, with a temporary file left.
#[test]
fn d2_an_unwritable_output_fails_before_the_work_and_leaves_no_temporary() {
    let (d, set) = with_set("before", 2);
    queries(&d.join("q.csv"), &[(0, 1, 1.0, 0.0, 0.0)]);
    let busy = d.join("busy");
    std::fs::create_dir(&busy).unwrap();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad/minimal_2020a.xml");
    let before = listing(&d);
    // Each refusal must come from the check made first (its message), not from the rename at
    // the end of the work, which used to leave busy.tmp behind.
    for args in [
        args!["gen", "--scenes", "200", "--out", busy],
        args!["label", "--scenes", set, "--queries", d.join("q.csv"), "--out", busy],
        args!["score", "--scenes", set, "--planner", "pdm-closed", "--out", busy],
        args!["import", "commonroad", fixture, "--out", busy],
    ] {
        assert_refused(&run(&args), "busy: is a directory");
        assert_eq!(listing(&d), before, "{args:?} left something");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[cfg(unix)]
#[test]
fn d2_gen_killed_by_sigterm_or_sigint_leaves_no_temporary() {
    use std::os::unix::process::ExitStatusExt;
    let d = workdir("signal");
    for (name, number) in [("TERM", 15), ("INT", 2)] {
        let out = d.join(format!("big-{name}.mcap"));
        let mut child = bin()
            .args(args!["gen", "--scenes", "10000000", "--threads", "1", "--out", out])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The temporary (big-TERM.mcap.XXXXXXXX.tmp) appears before the first scene is
        // generated; the kill comes after it.
        let prefix = format!("big-{name}.mcap.");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
        while !listing(&d).iter().any(|n| n.starts_with(&prefix) && n.ends_with(".tmp")) {
            assert!(child.try_wait().unwrap().is_none(), "gen ended before writing");
            assert!(std::time::Instant::now() < deadline, "no {prefix}*.tmp after 120 s");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let k = Command::new("kill").arg(format!("-{name}")).arg(child.id().to_string()).status().unwrap();
        assert!(k.success());
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.signal(), Some(number), "ended by SIG{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(&format!("interrupted by SIG{name}")), "{}", stderr(&o));
        assert!(listing(&d).is_empty(), "SIG{name} left {:?}", listing(&d));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

// 3. Input destroyed.
#[test]
fn d3_an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let (d, set) = with_set("input", 2);
    let q = d.join("q.csv");
    queries(&q, &[(0, 1, 1.0, 0.0, 0.0)]);
    let t = d.join("t.csv");
    let plan: String = (1..=8).map(|k| format!("0,{k},{},0,0\n1,{k},{},0,0\n", k * 2, k * 2)).collect();
    std::fs::write(&t, format!("scene,step,x,y,heading\n{plan}")).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(&set, d.join("link.mcap")).unwrap();
    std::fs::hard_link(&set, d.join("hard.mcap")).unwrap();
    let xml = d.join("s.xml");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad/minimal_2020a.xml"), &xml)
        .unwrap();
    let saved = |p: &Path| std::fs::read(p).unwrap();
    let (set_bytes, q_bytes, t_bytes, xml_bytes) = (saved(&set), saved(&q), saved(&t), saved(&xml));
    let mut cases = vec![
        args!["label", "--scenes", set, "--queries", q, "--out", set],
        args!["label", "--scenes", set, "--queries", q, "--out", q],
        args!["label", "--scenes", set, "--queries", q, "--out", d.join("hard.mcap")],
        args!["score", "--scenes", set, "--trajectories", t, "--out", t],
        args!["score", "--scenes", set, "--planner", "log", "--out", set],
        args!["import", "commonroad", xml, "--out", xml],
        args!["merge", "--out", q, q, t],
    ];
    #[cfg(unix)]
    cases.push(args!["label", "--scenes", set, "--queries", q, "--out", d.join("link.mcap")]);
    for args in &cases {
        assert_refused(&run(args), "is also an input");
    }
    assert_refused(&run(&args!["render", "--scenes", set, "--out", d, "--force"]), "holds the input");
    assert_eq!((saved(&set), saved(&q), saved(&t), saved(&xml)), (set_bytes, q_bytes, t_bytes, xml_bytes));
    std::fs::remove_dir_all(&d).unwrap();
}

// 4. Partial outputs before a check that could have come first.
#[test]
fn d4_no_output_is_written_before_the_adapter_and_the_inputs_are_checked() {
    let (d, set) = with_set("partial", 1);
    std::fs::write(d.join("junk.mcap"), b"not a scene set").unwrap();
    let before = listing(&d);
    let cases: Vec<(Vec<String>, &str)> = vec![
        (args!["demo", "--out", d.join("demo"), "--adapter", "no-such-adapter"], "no-such-adapter"),
        (args!["render", "--scenes", set, "--out", d.join("img"), "--adapter", "no-such-adapter"], "no-such-adapter"),
        (args!["render", "--scenes", d.join("junk.mcap"), "--out", d.join("img")], "junk.mcap"),
        (args!["render", "--scenes", d.join("missing.mcap"), "--out", d.join("img")], "missing.mcap"),
    ];
    for (args, expect) in cases {
        assert_refused(&run(&args), expect);
        assert_eq!(listing(&d), before, "{args:?} left something");
    }
    let o = bin().args(args!["demo", "--out", d.join("demo")]).env("WGPU_BACKEND", "bogus").output().unwrap();
    assert_refused(&o, "vulkan");
    assert_eq!(listing(&d), before);
    std::fs::remove_dir_all(&d).unwrap();
}

// 5. Wrong kind of file read as empty.
#[test]
fn d5_an_mcap_without_the_sample_topic_is_not_a_scene_set() {
    let d = workdir("topic");
    let other = d.join("other.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&other).unwrap())).unwrap();
        let schema = w.add_schema("x", "jsonschema", b"{}").unwrap();
        let ch = w.add_channel(schema, "/camera", "json", &Default::default()).unwrap();
        let header = mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 0, publish_time: 0 };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.finish().unwrap();
    }
    let empty = d.join("empty.mcap");
    SceneWriter::create(&empty, &Default::default()).unwrap().finish().unwrap();
    queries(&d.join("q.csv"), &[(0, 1, 1.0, 0.0, 0.0)]);
    for args in [
        args!["render", "--scenes", other, "--out", d.join("img")],
        args!["score", "--scenes", other, "--planner", "log"],
        args!["label", "--scenes", other, "--queries", d.join("q.csv"), "--out", d.join("l.csv")],
    ] {
        assert_refused(&run(&args), "not a feasibleflow scene set");
    }
    assert_refused(&run(&args!["render", "--scenes", empty, "--out", d.join("img")]), "has no scenes");
    assert!(!d.join("img").exists() && !d.join("l.csv").exists());
    std::fs::remove_dir_all(&d).unwrap();
}

// 6. Stale outputs.
#[test]
fn d6_a_rerun_replaces_the_previous_images_and_step_lists_and_skips_are_checked() {
    let (d, set) = with_set("stale", 3);
    let img = d.join("img");
    let render = |extra: &[&str]| {
        let mut a = args!["render", "--scenes", set, "--out", img, "--resolution", "16"];
        a.extend(extra.iter().map(|x| x.to_string()));
        run(&a)
    };
    assert!(render(&[]).status.success());
    assert_eq!(pngs(&img).len(), 24);
    let o = render(&["--limit", "2", "--steps", "2,5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let left = pngs(&img);
    assert_eq!(left.len(), 4, "{left:?}");
    let index = std::fs::read_to_string(img.join("index.csv")).unwrap();
    assert_eq!(index.lines().count(), 3, "{index}");
    for row in index.lines().skip(1) {
        let i: usize = row.split(',').next().unwrap().parse().unwrap();
        assert_eq!(left.iter().filter(|n| n.starts_with(&format!("{i:06}_"))).count(), 2, "{row}: {left:?}");
    }
    // Someone else's file in the directory: refused, then replaced with --force.
    std::fs::write(img.join("notes.txt"), "mine").unwrap();
    assert_refused(&render(&[]), "--force");
    assert!(img.join("notes.txt").exists() && pngs(&img).len() == 4);
    assert!(render(&["--force"]).status.success());
    assert!(!img.join("notes.txt").exists() && pngs(&img).len() == 24);
    assert_refused(&render(&["--steps", "1,1,1"]), "listed twice");
    assert_refused(&render(&["--steps", "1-3,2"]), "listed twice");
    assert_refused(&render(&["--skip", "3"]), "only 3 scenes");
    assert_eq!(pngs(&img).len(), 24, "a refused run keeps the previous images");
    // The README's first command, re-run with fewer scenes.
    let demo = d.join("demo");
    for n in ["2", "1"] {
        let o = run(&args!["demo", "--scenes", n, "--preset", "tiny", "--train-scenes", "12", "--out", demo]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(pngs(&demo.join("fields")).len(), 1, "{:?}", listing(&demo));
    assert_eq!(pngs(&demo.join("planned")).len(), 1, "{:?}", listing(&demo));
    std::fs::remove_dir_all(&d).unwrap();
}

// 7. Messages.
#[test]
fn d7_messages_name_the_real_problem_and_its_path() {
    let (d, set) = with_set("messages", 5);
    // An out-of-range scene is out of range, whatever else its rows lack.
    let t = d.join("t.csv");
    let good: String = (0..5).flat_map(|i| (1..=8).map(move |k| format!("{i},{k},{},0,0\n", 2 * k))).collect();
    std::fs::write(&t, format!("scene,step,x,y,heading\n{good}5,2,1,0,0\n")).unwrap();
    assert_refused(&run(&args!["score", "--scenes", set, "--trajectories", t]), "t.csv:42: scene 5 is out of range");
    // Neither source of plans: both are named.
    let o = run(&args!["score", "--scenes", set]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--trajectories") && stderr(&o).contains("--planner"), "{}", stderr(&o));
    // Directories and files in the wrong place come with their path.
    let q = d.join("q.csv");
    queries(&q, &[(0, 1, 1.0, 0.0, 0.0), (4, 2, 3.0, 0.0, 0.0)]);
    let out = d.join("l.csv");
    assert_refused(&run(&args!["label", "--scenes", set, "--queries", d, "--out", out]), d.to_str().unwrap());
    assert_refused(&run(&args!["label", "--scenes", d, "--queries", q, "--out", out]), d.to_str().unwrap());
    let bad = set.join("x.mcap");
    assert_refused(&run(&args!["label", "--scenes", bad, "--queries", q, "--out", out]), bad.to_str().unwrap());
    assert_refused(&run(&args!["gen", "--scenes", "2", "--out", bad]), set.to_str().unwrap());
    // A header with a byte-order mark is the same header; the scene count is the scenes used.
    let bom = d.join("bom.csv");
    std::fs::write(&bom, format!("\u{feff}{}", std::fs::read_to_string(&q).unwrap())).unwrap();
    let o = run(&args!["label", "--scenes", set, "--queries", bom, "--out", out]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("labelled 2 queries over 2 scenes"), "{}", stderr(&o));
    // A write that fails says why, from the source the library keeps it in (here a file size
    // limit, as a full disk would: the OS's own words), and leaves no temporary.
    #[cfg(target_os = "linux")]
    {
        let before = listing(&d);
        let full = d.join("full.mcap");
        let o = Command::new("sh")
            .arg("-c")
            .arg("trap '' XFSZ; ulimit -f 8; exec \"$0\" \"$@\"")
            .arg(env!("CARGO_BIN_EXE_feasibleflow"))
            .args(args!["gen", "--scenes", "50", "--out", full])
            .output()
            .unwrap();
        assert_refused(&o, "File too large");
        assert_eq!(listing(&d), before);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// GPU (f32) against CPU reference clearance, m, as in tests/cli_label_render.rs.
const CLEARANCE_TOL: f64 = 1e-3;

// 8. Numbers.
#[test]
fn d8_far_coordinates_are_refused_and_headings_of_many_turns_label_alike_on_gpu_and_cpu() {
    let (d, set) = with_set("numbers", 2);
    let q = d.join("far.csv");
    queries(&q, &[(0, 1, 1.0, 0.0, 0.0), (1, 1, 1e300, 0.0, 0.0)]);
    assert_refused(&run(&args!["label", "--scenes", set, "--queries", q, "--out", d.join("l.csv")]), "far.csv:3");
    // Headings far beyond ±π, around the expert's start, where the classes vary.
    let mut rng = feasibleflow::util::Rng::new(8);
    let rows: Vec<(u32, u8, f64, f64, f64)> = (0..240)
        .map(|i| {
            let turns = [1e3, -3e4, 7e5, -9.9e5][i % 4];
            (i as u32 % 2, (i % 9) as u8, rng.range(-5.0, 25.0), rng.range(-4.0, 4.0), turns + rng.range(0.0, 7.0))
        })
        .collect();
    queries(&q, &rows);
    let (gpu, cpu) = (d.join("gpu.csv"), d.join("cpu.csv"));
    for (out, extra) in [(&gpu, None), (&cpu, Some("--cpu"))] {
        let mut a = args!["label", "--scenes", set, "--queries", q, "--out", out];
        a.extend(extra.map(String::from));
        let o = run(&a);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (gpu, cpu) = (std::fs::read_to_string(gpu).unwrap(), std::fs::read_to_string(cpu).unwrap());
    let given = std::fs::read_to_string(&q).unwrap();
    let mut classes = std::collections::BTreeSet::new();
    for ((g, c), q) in gpu.lines().zip(cpu.lines()).zip(given.lines()).skip(1) {
        let (g, c): (Vec<&str>, Vec<&str>) = (g.split(',').collect(), c.split(',').collect());
        assert_eq!(g[..5].join(","), q, "the query is written back as given");
        let (dg, dc): (f64, f64) = (g[5].parse().unwrap(), c[5].parse().unwrap());
        assert!((dg - dc).abs() <= CLEARANCE_TOL, "GPU {g:?} vs CPU {c:?}");
        // Classes agree wherever the clearance is not within the tolerance of a threshold.
        let near = [0.0, 0.5, 1.0, 2.0].iter().any(|m| (dc - m).abs() <= CLEARANCE_TOL) && dc != 0.0;
        assert!(near || g[6] == c[6], "GPU {g:?} vs CPU {c:?}");
        classes.insert(g[6].to_owned());
    }
    assert!(classes.len() >= 3, "the queries should span several classes: {classes:?}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// The sweep of the issue, re-run: every bad input gives one line, exit 1, and nothing on disk.
#[test]
fn bad_input_sweep_one_line_exit_1_nothing_left() {
    let (d, set) = with_set("sweep", 3);
    let bytes = std::fs::read(&set).unwrap();
    std::fs::write(d.join("trunc.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(
        d.join("random.mcap"),
        (0..5000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect::<Vec<_>>(),
    )
    .unwrap();
    std::fs::write(d.join("bad.xml"), "<commonRoad><lanelet id='1'>").unwrap();
    let q = |name: &str, body: &str| {
        let p = d.join(name);
        std::fs::write(&p, format!("scene,step,x,y,heading\n{body}")).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let good = q("good.csv", "0,1,1,0,0\n");
    let cases: Vec<(String, &str)> = vec![
        (q("nan.csv", "0,1,NaN,0,0\n"), "not finite"),
        (q("inf.csv", "0,1,1,inf,0\n"), "not finite"),
        (q("short.csv", "0,1,1\n"), "expected 5 fields"),
        (q("scene.csv", "3,1,1,0,0\n"), "out of range"),
        (q("neg.csv", "-1,1,1,0,0\n"), "non-negative"),
        (q("step.csv", "0,9,1,0,0\n"), "step '9'"),
        (q("far.csv", "0,1,0,-2000,0\n"), "more than 1000 m"),
        ("missing.csv".into(), "missing.csv"),
    ];
    let out = d.join("out.csv");
    let mut all: Vec<(Vec<String>, String)> = Vec::new();
    for (file, expect) in &cases {
        let file = if file.starts_with('/') { file.clone() } else { d.join(file).to_str().unwrap().to_owned() };
        all.push((args!["label", "--scenes", set, "--queries", &file, "--out", out], expect.to_string()));
    }
    for set_name in ["trunc.mcap", "random.mcap", "missing.mcap"] {
        let p = d.join(set_name);
        all.push((args!["label", "--scenes", p, "--queries", &good, "--out", out], set_name.into()));
        all.push((args!["render", "--scenes", p, "--out", d.join("img")], set_name.into()));
        all.push((args!["score", "--scenes", p, "--planner", "log", "--out", out], set_name.into()));
        all.push((args!["merge", "--out", d.join("m.mcap"), set, p], set_name.into()));
    }
    let img = d.join("img").to_owned();
    for (opts, expect) in [
        (args!["--steps", "9"], "--steps"),
        (args!["--steps", "4-2"], "--steps"),
        (args!["--resolution", "8"], "--resolution"),
        (args!["--extent=-1"], "--extent"),
        (args!["--extent", "NaN"], "--extent"),
        (args!["--limit", "0"], "--limit"),
        (args!["--skip", "99"], "--skip"),
        (args!["--shard", "3/3"], "--shard"),
        (args!["--shard", "x"], "--shard"),
    ] {
        let mut a = args!["render", "--scenes", set, "--out", &img];
        a.extend(opts.iter().map(|x| x.to_string()));
        all.push((a, expect.into()));
    }
    all.push((args!["gen", "--scenes", "0", "--out", d.join("g.mcap")], "--scenes".into()));
    all.push((args!["gen", "--scenes", "4", "--shard", "0/0", "--out", d.join("g.mcap")], "--shard".into()));
    all.push((args!["import", "commonroad", d.join("bad.xml"), "--out", d.join("i.mcap")], "bad.xml".into()));
    all.push((args!["import", "commonroad", d.join("nothing"), "--out", d.join("i.mcap")], "nothing".into()));
    all.push((args!["merge", "--out", d.join("m.csv"), &good, set], "one kind".into()));
    all.push((args!["merge", "--out", d.join("m.csv"), &good, d.join("scene.csv"), d], "one kind".into()));
    // Issue 17's cases: far values and files that contradict themselves, headings beyond the
    // bound, outputs that are links or FIFOs, whole outputs given to merge, a corrupt summary,
    // a training set used as the test set.
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad/bad");
    for (file, expect) in [
        ("far_1e308.xml", "far_1e308.xml:15: <x>: '1e308' is outside"),
        ("far_1e9.xml", "far_1e9.xml:15: <x>: '1e9' is outside"),
        ("half_time_step.xml", "speed check"),
        ("heading_from_north.xml", "heading check"),
        ("off_map.xml", "drivable check"),
        ("no_vehicle.xml", "no samples"),
    ] {
        all.push((args!["import", "commonroad", bad.join(file), "--out", d.join("i.mcap")], expect.into()));
    }
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad/minimal_2020a.xml");
    all.push((
        args!["import", "commonroad", fixture, "--time-step", "0", "--out", d.join("i.mcap")],
        "--time-step".into(),
    ));
    let huge = q("huge.csv", "0,1,1,0,1e30\n");
    all.push((args!["label", "--scenes", set, "--queries", huge, "--out", out], "beyond ±1000000 rad".into()));
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(d.join("good.csv"), d.join("link.csv")).unwrap();
        assert!(Command::new("mkfifo").arg(d.join("fifo")).status().unwrap().success());
        all.push((
            args!["score", "--scenes", set, "--planner", "log", "--out", d.join("link.csv")],
            "symbolic link".into(),
        ));
        all.push((args!["gen", "--scenes", "2", "--out", d.join("fifo")], "is a FIFO".into()));
    }
    all.push((args!["merge", "--out", d.join("m.mcap"), set, set], "not the output of a --shard".into()));
    let mut corrupt = bytes.clone();
    let at = corrupt.len() - 28;
    let summary = u64::from_le_bytes(corrupt[at..at + 8].try_into().unwrap()) as usize;
    corrupt[summary + 20..summary + 28].fill(0xff);
    std::fs::write(d.join("corrupt.mcap"), corrupt).unwrap();
    // The summary's CRC catches the damage before its records are parsed (issue 24 item 1).
    all.push((
        args!["score", "--scenes", d.join("corrupt.mcap"), "--planner", "log"],
        "corrupt: the summary's CRC".into(),
    ));
    all.push((args!["ablate", "--train", set, "--test", set, "--out", d.join("abl")], "the same set".into()));
    let before = listing(&d);
    for (args, expect) in &all {
        let o = bin().args(args).output().unwrap();
        assert_refused(&o, expect);
        assert_eq!(listing(&d), before, "{args:?} left something");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Every option of every command says what it is for in `--help`.
#[test]
fn every_option_of_every_command_has_help_text() {
    let mut todo: Vec<Vec<String>> = vec![vec![]];
    let mut seen = 0;
    while let Some(cmd) = todo.pop() {
        let o = bin().args(&cmd).arg("--help").output().unwrap();
        let help = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(o.status.success(), "{cmd:?}: {}", stderr(&o));
        seen += 1;
        let mut section = "";
        let mut entry: Option<(String, String)> = None;
        let check = |e: Option<(String, String)>| {
            if let Some((name, text)) = e {
                // Clap's own annotations are not help text.
                let mut rest = text.as_str();
                let mut words = String::new();
                while let Some(open) = rest.find('[') {
                    words.push_str(&rest[..open]);
                    let close = rest[open..].find(']').map_or(rest.len(), |c| open + c + 1);
                    let group = &rest[open..close];
                    if !["[default:", "[possible values:", "[aliases:"].iter().any(|p| group.starts_with(p)) {
                        words.push_str(group);
                    }
                    rest = &rest[close..];
                }
                words.push_str(rest);
                assert!(!words.trim().is_empty(), "`feasibleflow {} --help`: {name} has no help text", cmd.join(" "));
            }
        };
        for line in help.lines() {
            let indent = line.len() - line.trim_start().len();
            if indent == 0 && line.ends_with(':') {
                check(entry.take());
                section = line;
            } else if indent > 0 && indent < 10 && !line.trim().is_empty() {
                check(entry.take());
                let name = line.split_whitespace().next().unwrap().trim_end_matches(',').to_owned();
                // Short help puts the text on the same line, two spaces after the option.
                let inline = line.trim().split_once("  ").map_or("", |(_, t)| t.trim()).to_owned();
                if section == "Commands:" {
                    if name != "help" {
                        let mut sub = cmd.clone();
                        sub.push(name.clone());
                        todo.push(sub);
                    }
                } else {
                    entry = Some((name, inline));
                }
            } else if let Some((_, text)) = entry.as_mut() {
                let t = line.trim();
                if t != "Possible values:" {
                    text.push_str(t);
                }
            }
        }
        check(entry.take());
    }
    assert!(seen >= 12, "walked only {seen} help pages");
}
