//! `render --model` and the main job with a planner, on tiny configurations: the predicted
//! field is the field decoder's output at the pixels' poses (in memory and in the MCAP grids,
//! whose cells lie where those poses are); the MCAP keeps the rendered scenes' own messages and
//! validates against its schemas; bad input is one line, exit 1, nothing left; and `demo`
//! trains, plans and prints the paper's table.

mod cli_common;
mod skip;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cli_common::{assert_refused, bin, listing, stderr, workdir};

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::model::obs::Observation;
use feasibleflow::model::plan::{FieldDecoder, PlanOptions, Planning};
use feasibleflow::model::tails::tails;
use feasibleflow::model::{Config, Model, Variant};
use feasibleflow::nn::Nn;
use feasibleflow::render::View;
use feasibleflow::render::bulk::RenderOptions;
use feasibleflow::render::field::{expected_class, lane_headings};
use feasibleflow::render::planned::{CANDIDATES_TOPIC, EXACT_TOPIC, PREDICTED_TOPIC, PlannedOptions, PlannedRenderer};
use feasibleflow::scene::SceneReader;
use feasibleflow::scene::sample::Pose;
use feasibleflow::scene::synth::generate_set;

/// The command on the wgpu executor: its pictures are compared with the library's planner,
/// which runs on the wgpu engine here.
fn run(args: &[&str]) -> Output {
    bin().args(args).env("FEASIBLEFLOW_EXECUTOR", "wgpu").output().unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[track_caller]
fn assert_ok(o: &Output) {
    assert!(o.status.success(), "{}", stderr(o));
}

fn png_size(path: &Path) -> (u32, u32) {
    let r = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap())).read_info().unwrap();
    (r.info().width, r.info().height)
}

fn pngs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    v.sort();
    v
}

/// A generated set and a planner trained on it with the tiny preset (seconds).
fn set_and_run(d: &Path, variant: &str) -> (PathBuf, PathBuf) {
    let set = d.join("set.mcap");
    if !set.exists() {
        assert_ok(&run(&["gen", "--scenes", "12", "--seed", "3", "--out", s(&set)]));
    }
    let run_dir = d.join(format!("run-{variant}"));
    assert_ok(&run(&["train", "--scenes", s(&set), "--out", s(&run_dir), "--preset", "tiny", "--variant", variant]));
    (set, run_dir)
}

fn nn() -> Nn {
    Nn::new(GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter"))
}

fn tiny_model(nn: &Nn, d: &Path) -> Model {
    let samples = generate_set(31, 16);
    let mut cfg = Config::preset("tiny").unwrap();
    cfg.variant = Variant::M1;
    cfg.train.epochs = 1;
    feasibleflow::train::run(nn, &samples, &cfg, d, false, None, &mut |_| {}).unwrap();
    Model::load(nn, &d.join("checkpoint.safetensors"), Some(&cfg)).unwrap().0
}

#[test]
fn predicted_field_pixels_are_the_field_decoders_output_at_their_poses() {
    let d = workdir("pixels");
    let nn = nn();
    let model = tiny_model(&nn, &d);
    let samples = generate_set(32, 3);
    // An odd resolution (289 pixels: chunks end short), steps out of order with gaps, and poses
    // heading along the lanes.
    let opts = PlannedOptions {
        render: RenderOptions {
            steps: vec![7, 2, 8],
            view: View::new(17, 40.0),
            lane_heading: true,
            strip: false,
            out_dir: d.clone(),
            first_index: 10,
        },
        plan: PlanOptions { steps: 1, source_mean: false, seed: 5 },
    };
    let renderer = PlannedRenderer::new(&nn, &model, &opts).unwrap();
    let planned = renderer.plan(&samples, opts.render.first_index).unwrap();
    let (res, dim) = (17usize, model.planner.d());
    let w = opts.render.view.window;
    let single = Planning::new(&nn, &model, 1).unwrap();
    let picks = [0usize, 16, 17, 144, 271, 288];
    let decoder = FieldDecoder::new(&nn, &model, 1, picks.len()).unwrap();
    let mut spread = 0f32;
    for (k, (sample, p)) in samples.iter().zip(&planned).enumerate() {
        // The field endpoint is the one `plan` computes for that scene alone (set index 10 + k).
        let obs = Observation::new(sample, &model.cfg().obs);
        let alone = single.run(&nn, &model, &[(&obs, 10 + k as u64)], opts.plan).unwrap().remove(0);
        assert_eq!(alone.field, p.candidates.field, "scene {k}");
        assert_eq!(alone.plans, p.candidates.plans);
        assert_eq!(p.chosen, alone.imitation_choice());
        assert_eq!(p.predicted.len(), opts.render.steps.len() * res * res);
        let headings = lane_headings(sample, &opts.render.view);
        // The poses rebuilt from the window, as the clearance kernel places its pixels.
        let poses: Vec<Pose> = picks
            .iter()
            .map(|&i| {
                let (row, col) = (i / res, i % res);
                let x = w.x0 as f64 + (col as f64 + 0.5) * w.pixel_size as f64;
                let y = w.y0 as f64 + ((res - 1 - row) as f64 + 0.5) * w.pixel_size as f64;
                Pose::new(x, y, headings[i] as f64)
            })
            .collect();
        for (j, &step) in opts.render.steps.iter().enumerate() {
            let slice = &p.candidates.field[(step as usize - 1) * dim..step as usize * dim];
            let want = decoder.probabilities(&nn, slice, &poses).unwrap();
            for (n, &i) in picks.iter().enumerate() {
                let got = p.predicted[j * res * res + i];
                assert_eq!(got, want[n], "scene {k} step {step} pixel {i}");
                assert!((got.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
            let e: Vec<f32> = p.predicted[j * res * res..(j + 1) * res * res].iter().map(expected_class).collect();
            spread =
                spread.max(e.iter().cloned().fold(f32::MIN, f32::max) - e.iter().cloned().fold(f32::MAX, f32::min));
        }
    }
    assert!(spread > 0.0, "the decoder reads the pose: the field is not constant");
    std::fs::remove_dir_all(&d).unwrap();
}

/// Standard base64, as the JSON grids carry their bytes.
fn unbase64(text: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    } as u32;
    let mut out = Vec::new();
    for q in text.as_bytes().chunks(4) {
        let pad = q.iter().filter(|&&c| c == b'=').count();
        let n = q.iter().take(4 - pad).enumerate().fold(0u32, |n, (i, &c)| n | val(c) << (18 - 6 * i));
        out.extend_from_slice(&[(n >> 16) as u8, (n >> 8) as u8, n as u8][..3 - pad]);
    }
    out
}

/// Every message of an MCAP file: (topic, log time, JSON).
fn messages(path: &Path) -> Vec<(String, u64, serde_json::Value)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, serde_json::from_slice(&m.data).unwrap())
        })
        .collect()
}

fn cells(grid: &serde_json::Value) -> Vec<[f32; 2]> {
    let data = unbase64(grid["data"].as_str().unwrap());
    assert_eq!(grid["cell_stride"], 8);
    data.chunks(8)
        .map(|c| [f32::from_le_bytes(c[..4].try_into().unwrap()), f32::from_le_bytes(c[4..].try_into().unwrap())])
        .collect()
}

#[test]
fn render_model_draws_both_fields_and_writes_a_foxglove_mcap_that_reads_back() {
    let d = workdir("mcap");
    let (set, run_dir) = set_and_run(&d, "m1");
    let (img, mcap) = (d.join("img"), d.join("fields.mcap"));
    let o = run(&[
        "render",
        "--model",
        s(&run_dir),
        "--scenes",
        s(&set),
        "--out",
        s(&img),
        "--resolution",
        "16",
        "--steps",
        "1,4,8",
        "--skip",
        "1",
        "--limit",
        "3",
        "--mcap",
        s(&mcap),
    ]);
    assert_ok(&o);
    // One exact | predicted pair per scene and step, and the index.
    let images = pngs(&img);
    assert_eq!(images.len(), 9, "{images:?}");
    assert!(images.iter().all(|p| png_size(p) == (32, 16)));
    let index = std::fs::read_to_string(img.join("index.csv")).unwrap();
    assert_eq!(
        index.lines().skip(1).map(|l| l.split(',').next().unwrap().to_owned()).collect::<Vec<_>>(),
        ["1", "2", "3"]
    );
    // Strips: the steps across, the predicted fields under the exact ones.
    let strips = d.join("strips");
    assert_ok(&run(&[
        "render",
        "--model",
        s(&run_dir),
        "--scenes",
        s(&set),
        "--out",
        s(&strips),
        "--resolution",
        "16",
        "--strip",
    ]));
    let strip_files = pngs(&strips);
    assert_eq!(strip_files.len(), 12);
    assert!(strip_files.iter().all(|p| png_size(p) == (16 * 8, 32)));

    // The MCAP: the three scenes' own messages, and per scene the candidates and 3 + 3 grids.
    let input = SceneReader::open(&set).unwrap().map(|s| s.unwrap().token).collect::<Vec<_>>();
    let copied = SceneReader::open(&mcap).unwrap().map(|s| s.unwrap().token).collect::<Vec<_>>();
    assert_eq!(copied, input[1..4]);
    let msgs = messages(&mcap);
    let count = |t: &str| msgs.iter().filter(|m| m.0 == t).count();
    assert_eq!((count("/foxglove/scene"), count("/tf"), count(CANDIDATES_TOPIC)), (3, 3, 3));
    assert_eq!((count(EXACT_TOPIC), count(PREDICTED_TOPIC)), (9, 9));
    let times: Vec<u64> = msgs.iter().map(|m| m.1).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "messages in log-time order");
    // The predicted cells are the decoder's output at the pixels' poses, recomputed here.
    let nn = nn();
    let (model, _) = Model::load(&nn, &run_dir.join("checkpoint.safetensors"), None).unwrap();
    let samples = feasibleflow::scene::io::read_all(&set).unwrap();
    let opts = PlannedOptions {
        render: RenderOptions {
            steps: vec![1, 4, 8],
            view: View::new(16, 64.0),
            lane_heading: false,
            strip: false,
            out_dir: d.clone(),
            first_index: 1,
        },
        plan: PlanOptions::default(),
    };
    let planned = PlannedRenderer::new(&nn, &model, &opts).unwrap().plan(&samples[1..4], 1).unwrap();
    let w = opts.render.view.window;
    let res = 16usize;
    let grids: Vec<&serde_json::Value> = msgs.iter().filter(|m| m.0 == PREDICTED_TOPIC).map(|m| &m.2).collect();
    let exact: Vec<&serde_json::Value> = msgs.iter().filter(|m| m.0 == EXACT_TOPIC).map(|m| &m.2).collect();
    for (g, (grid, ex)) in grids.iter().zip(&exact).enumerate() {
        let (k, j) = (g / 3, g % 3);
        assert_eq!(grid["frame_id"], "ego");
        assert_eq!(grid["column_count"], 16);
        assert_eq!(grid["pose"]["position"]["x"].as_f64().unwrap(), w.x0 as f64);
        assert_eq!(grid["pose"]["position"]["y"].as_f64().unwrap(), w.y0 as f64);
        assert_eq!(grid["cell_size"]["x"].as_f64().unwrap(), w.pixel_size as f64);
        let names: Vec<&str> = grid["fields"].as_array().unwrap().iter().map(|f| f["name"].as_str().unwrap()).collect();
        assert_eq!(names, ["class", "p_feasible"]);
        let (pred, exact_cells) = (cells(grid), cells(ex));
        assert_eq!(pred.len(), res * res);
        for r in 0..res {
            for c in 0..res {
                // Cell (r, c) is centred at corner + (c + 0.5, r + 0.5) cells: the pixel whose
                // pose is there is row res - 1 - r of the image.
                let pixel = (res - 1 - r) * res + c;
                let p = planned[k].predicted[j * res * res + pixel];
                assert_eq!(pred[r * res + c], [expected_class(&p), tails(&p)[0]], "scene {k} step {j} cell ({r}, {c})");
                let [class, clearance] = exact_cells[r * res + c];
                assert_eq!(class, feasibleflow::feasibility::class_of(clearance) as f32);
            }
        }
        let centre = |v: f64, n: usize| v + (n as f64 + 0.5) * w.pixel_size as f64;
        let pose = opts.render.view.pixel_center(3, (res - 1 - 5) as u32);
        assert!((centre(w.x0 as f64, 3) - pose[0]).abs() < 1e-4 && (centre(w.y0 as f64, 5) - pose[1]).abs() < 1e-4);
    }
    let cands = msgs.iter().find(|m| m.0 == CANDIDATES_TOPIC).unwrap();
    assert_eq!(cands.2["entities"][0]["lines"].as_array().unwrap().len(), model.planner.k());
    // An independent reader validates every message against its schema.
    if let Err(why) = skip::python_mcap() {
        skip::report("render_model_draws_both_fields_and_writes_a_foxglove_mcap_that_reads_back (python part)", &why);
    } else {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_mcap.py");
        let r = Command::new("python3").arg(script).arg(&mcap).arg("3").output().unwrap();
        let out = String::from_utf8_lossy(&r.stdout);
        assert!(r.status.success(), "{out}{}", String::from_utf8_lossy(&r.stderr));
        assert!(out.contains(&format!("{PREDICTED_TOPIC}=9")) && out.contains("/foxglove/scene=3"), "{out}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn render_model_refuses_bad_input_with_one_line_and_leaves_nothing() {
    let d = workdir("bad");
    let (set, run_dir) = set_and_run(&d, "m1");
    let empty = d.join("empty-run");
    std::fs::create_dir(&empty).unwrap();
    let truncated = d.join("truncated.safetensors");
    let bytes = std::fs::read(run_dir.join("checkpoint.safetensors")).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let img = d.join("img");
    let base = |model: &Path| {
        vec![
            "render".to_owned(),
            "--scenes".into(),
            s(&set).into(),
            "--model".into(),
            s(model).into(),
            "--resolution".into(),
            "16".into(),
        ]
    };
    let with = |model: &Path, extra: &[&str]| {
        let mut a = base(model);
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let out = ["--out", s(&img)];
    let cases: Vec<(Vec<String>, &str)> = vec![
        (with(&empty, &out), "no planner checkpoint"),
        (with(&truncated, &out), "truncated.safetensors"),
        (with(&run_dir, &["--out", s(&run_dir)]), "holds the input"),
        (with(&run_dir, &["--out", s(&d)]), "holds the input"),
        (with(&run_dir, &["--out", s(&img), "--mcap", s(&set)]), "is also an input"),
        (with(&run_dir, &["--out", s(&img), "--mcap", &format!("{}/f.mcap", s(&img))]), "inside --out"),
        (with(&run_dir, &["--out", s(&img), "--mcap", s(&d.join("no/such/dir/f.mcap"))]), "cannot write"),
        (with(&run_dir, &["--out", s(&img), "--steps", "0-2"]), "step 0"),
        (with(&run_dir, &["--out", s(&img), "--mcap", s(&d.join("f.mcap")), "--shard", "0/2"]), "cannot be sharded"),
        (
            vec![
                "render".into(),
                "--scenes".into(),
                s(&set).into(),
                "--out".into(),
                s(&img).into(),
                "--mcap".into(),
                s(&d.join("f.mcap")).into(),
            ],
            "need --model",
        ),
    ];
    let before = listing(&d);
    for (args, expect) in &cases {
        assert_refused(&bin().args(args).output().unwrap(), expect);
        assert_eq!(listing(&d), before, "{args:?} left something");
    }
    // m0 has no field: its candidates on the exact field only, and no predicted topic.
    let (_, m0) = set_and_run(&d, "m0");
    let mcap = d.join("m0.mcap");
    let o = bin()
        .args(with(&m0, &["--out", s(&img), "--limit", "2", "--steps", "3", "--mcap", s(&mcap)]))
        .output()
        .unwrap();
    assert_ok(&o);
    assert!(stderr(&o).contains("has no field"), "{}", stderr(&o));
    let images = pngs(&img);
    assert_eq!(images.len(), 2);
    assert!(images.iter().all(|p| png_size(p) == (16, 16)));
    let msgs = messages(&mcap);
    assert_eq!(msgs.iter().filter(|m| m.0 == EXACT_TOPIC).count(), 2);
    assert!(!msgs.iter().any(|m| m.0 == PREDICTED_TOPIC));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn demo_trains_plans_and_prints_the_table_on_the_tiny_preset() {
    let d = workdir("demo");
    let demo = d.join("demo");
    let o =
        run(&["demo", "--out", s(&demo), "--scenes", "3", "--train-scenes", "15", "--preset", "tiny", "--seed", "7"]);
    assert_ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let table = std::fs::read_to_string(demo.join("table.md")).unwrap();
    assert_eq!(stdout, table);
    let rows: Vec<Vec<String>> = table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| planner"))
        .map(|l| l.split('|').map(|c| c.trim().to_owned()).filter(|c| !c.is_empty()).collect())
        .collect();
    let names: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(names.len(), 5, "{table}");
    assert!(names[0].starts_with("FeasibleFlow ") && names[0].contains(", shipped (cpu preset, "), "{table}");
    assert_eq!(
        names[1..],
        ["FeasibleFlow m1, trained here (tiny preset)", "log replay", "constant velocity", "PDM-Closed"]
    );
    for r in &rows {
        assert_eq!(r.len(), 7, "{r:?}");
        assert!(r[1..].iter().all(|v| v.parse::<f64>().is_ok_and(|x| (0.0..=100.0).contains(&x))), "{r:?}");
    }
    assert!(table.contains("3 generated scenes (seed 7)") && table.contains("15 other scenes (seed 8"), "{table}");
    // The shipped planner is written out whole: the program's embedded bytes.
    assert_eq!(std::fs::read(demo.join("planner.safetensors")).unwrap(), feasibleflow::model::shipped::BYTES);
    for f in [
        "planner.safetensors",
        "scenes.mcap",
        "labels.csv",
        "model/checkpoint.safetensors",
        "model/losses.png",
        "model/metrics.csv",
        "model/config.toml",
    ] {
        assert!(demo.join(f).is_file(), "{f}: {:?}", listing(&demo));
    }
    assert_eq!(pngs(&demo.join("fields")).len(), 3);
    let planned = pngs(&demo.join("planned"));
    assert_eq!(planned.len(), 3);
    assert!(planned.iter().all(|p| png_size(p) == (8 * 256, 2 * 256)));
    // The trained model is the one `eval` reads: the same table row.
    let o = run(&["eval", "--model", s(&demo.join("model")), "--scenes", s(&demo.join("scenes.mcap")), "--seed", "7"]);
    assert_ok(&o);
    let eval = String::from_utf8_lossy(&o.stdout);
    let numbers = |line: &str| line.split('|').filter_map(|c| c.trim().parse::<f64>().ok()).collect::<Vec<_>>();
    let eval_row = eval.lines().filter(|l| l.starts_with('|')).last().unwrap();
    assert_eq!(
        numbers(eval_row),
        numbers(table.lines().find(|l| l.starts_with("| FeasibleFlow") && l.contains("trained here")).unwrap())
    );
    // So is the shipped one, from the file the demo wrote (its variant's own selector).
    let o = run(&[
        "eval",
        "--model",
        s(&demo.join("planner.safetensors")),
        "--scenes",
        s(&demo.join("scenes.mcap")),
        "--seed",
        "7",
    ]);
    assert_ok(&o);
    let eval = String::from_utf8_lossy(&o.stdout);
    let eval_row = eval.lines().filter(|l| l.starts_with('|')).last().unwrap();
    let shipped_row = table.lines().find(|l| l.starts_with("| FeasibleFlow") && l.contains(", shipped (")).unwrap();
    assert_eq!(numbers(eval_row), numbers(shipped_row));
    // Too few training scenes for the preset, or an unknown preset: refused before any work.
    let before = listing(&d);
    for (preset, train, expect) in [("tiny", "2", "--train-scenes 2"), ("huge", "15", "--preset")] {
        assert_refused(&run(&["demo", "--out", s(&demo), "--preset", preset, "--train-scenes", train]), expect);
        assert_eq!(listing(&d), before);
    }
    std::fs::remove_dir_all(&d).unwrap();
}
