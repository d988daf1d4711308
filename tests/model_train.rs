//! The planner end to end on tiny configurations: the observation never reads the future;
//! training learns, checkpoints, and resumes bit-identically; planning is deterministic and
//! independent of batching; bad inputs (mismatched checkpoints, empty and truncated files,
//! a diverging loss) are one-line errors that leave nothing half-written.

mod model_common;

use model_common::{nn, tiny, tmp};
use std::path::Path;
use std::process::Command;

use feasibleflow::eval::{Metric, SceneScorer};
use feasibleflow::geometry::Region;
use feasibleflow::model::arr::Outcome;
use feasibleflow::model::obs::{Observation, sem_points};
use feasibleflow::model::plan::{FieldDecoder, OutcomePredictor, PlanOptions, Planning};
use feasibleflow::model::tails::tails;
use feasibleflow::model::{Config, Model, Variant};
use feasibleflow::nn::Nn;
use feasibleflow::scene::sample::{NUM_FRAMES, T0};
use feasibleflow::scene::synth::generate_set;
use feasibleflow::scene::{Sample, SceneWriter};
use feasibleflow::train;
use feasibleflow::util::Rng;

#[test]
fn the_observation_never_reads_the_future() {
    let cfg = Config::preset("cpu").unwrap();
    let mut rng = Rng::new(3);
    for s in generate_set(11, 6) {
        let mut future = s.clone();
        for e in &mut future.ego[T0 + 1..] {
            e.pose.x += rng.range(-20.0, 20.0);
            e.speed = rng.range(0.0, 30.0);
        }
        for a in &mut future.agents {
            for st in &mut a.states[T0 + 1..] {
                st.present = rng.chance(0.5);
                st.pose.y += rng.range(-5.0, 5.0);
                st.vx = -st.vx;
            }
        }
        assert!(Observation::new(&s, &cfg.obs) == Observation::new(&future, &cfg.obs), "{}", s.token);
        let (r1, r2) = (Region::new(&s.map.drivable), Region::new(&future.map.drivable));
        assert!(sem_points(&s, &r1, 64, &mut Rng::new(1)) == sem_points(&future, &r2, 64, &mut Rng::new(1)));
        // And it does read the present: moving an agent at t = 0 changes it.
        let mut now = s.clone();
        let dist = |a: &feasibleflow::scene::Agent| a.at(T0).map_or(f64::INFINITY, |st| st.pose.x.hypot(st.pose.y));
        if let Some(a) = now.agents.iter_mut().min_by(|a, b| dist(a).total_cmp(&dist(b))).filter(|a| dist(a) < 40.0) {
            a.states[T0].pose.x += 3.0;
            assert!(Observation::new(&s, &cfg.obs) != Observation::new(&now, &cfg.obs), "the nearest agent moved");
        }
    }
}

fn run(nn: &Nn, samples: &[Sample], cfg: &Config, out: &Path, resume: bool, stop: Option<u64>) -> train::Summary {
    train::run(nn, samples, cfg, out, resume, stop, &mut |_| {}).unwrap()
}

#[test]
fn training_resumes_bit_identically_and_planning_is_deterministic() {
    let nn = nn();
    let samples = generate_set(21, 30);
    for variant in [Variant::M1, Variant::M0, Variant::M2] {
        let cfg = tiny(variant);
        let (a, b) = (tmp(&format!("a-{}", variant.name())), tmp(&format!("b-{}", variant.name())));
        let full = run(&nn, &samples, &cfg, &a, false, None);
        // The same run stopped after epoch 1 and resumed from its checkpoint.
        let part = run(&nn, &samples, &cfg, &b, false, Some(1));
        assert!(part.steps < full.steps);
        let resumed = run(&nn, &samples, &cfg, &b, true, None);
        assert_eq!(resumed.steps, full.steps);
        let bytes = |d: &Path| std::fs::read(d.join("checkpoint.safetensors")).unwrap();
        if bytes(&a) != bytes(&b) {
            let _ = std::fs::copy(a.join("checkpoint.safetensors"), "/tmp/ckpt_a.safetensors");
            let _ = std::fs::copy(b.join("checkpoint.safetensors"), "/tmp/ckpt_b.safetensors");
        }
        assert!(bytes(&a) == bytes(&b), "{variant:?}: the resumed run's checkpoint equals the uninterrupted one");
        let metrics = |d: &Path| {
            let text = std::fs::read_to_string(d.join("metrics.csv")).unwrap();
            let rate = text.lines().next().unwrap().split(',').position(|h| h == "steps_per_s").unwrap();
            text.lines()
                .map(|l| {
                    l.split(',').enumerate().filter(|(i, _)| *i != rate).map(|(_, f)| f.to_owned()).collect::<Vec<_>>()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(metrics(&a), metrics(&b), "the same losses and validations, steps/s aside");
        assert!(a.join("losses.png").exists() && a.join("metrics.csv").exists());
        // Planning: the same plans whatever the batch size.
        let (model, progress) = Model::load(&nn, &a.join("checkpoint.safetensors"), Some(&cfg)).unwrap();
        assert_eq!(progress.step, full.steps);
        let obs: Vec<Observation> = samples[..5].iter().map(|s| Observation::new(s, &cfg.obs)).collect();
        let opts = PlanOptions { steps: 1, source_mean: false, seed: 9 };
        let scenes: Vec<(&Observation, u64)> = obs.iter().zip(0u64..).collect();
        let big = Planning::new(&nn, &model, 5).unwrap().run(&nn, &model, &scenes, opts).unwrap();
        let small = Planning::new(&nn, &model, 2).unwrap();
        let mut split = Vec::new();
        for c in scenes.chunks(2) {
            split.extend(small.run(&nn, &model, c, opts).unwrap());
        }
        for (x, y) in big.iter().zip(&split) {
            assert_eq!(x.scores, y.scores);
            assert_eq!(x.plans, y.plans);
        }
        assert_eq!(big[0].plans.len(), cfg.model.modes);
        for d in [a, b] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

#[test]
fn training_brings_the_candidates_to_the_expert() {
    // A few scenes, many epochs: the one-step candidates must approach the experts (min ADE over
    // the K well below the untrained model's), and the BEV and ranker losses fall.
    let nn = nn();
    let samples = generate_set(22, 40);
    let mut cfg = Config::preset("cpu").unwrap();
    cfg.variant = Variant::M0;
    cfg.train.batch = 8;
    cfg.train.epochs = 80;
    cfg.train.lr = 1e-3;
    cfg.train.val_scenes = 4;
    cfg.train.log_every = 4;
    let out = tmp("learn");
    run(&nn, &samples, &cfg, &out, false, None);
    let text = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("train"))
        .map(|l| l.split(',').map(|f| f.parse().unwrap_or(f64::NAN)).collect())
        .collect();
    for name in ["sem", "anchor"] {
        let (first, last) = (rows[0][col(name)], rows[rows.len() - 1][col(name)]);
        assert!(last < 0.8 * first, "{name} falls: {first} -> {last}");
    }
    let (trained, _) = Model::load(&nn, &out.join("checkpoint.safetensors"), None).unwrap();
    let fresh = Model::new(&nn, &cfg, trained.gmm.clone(), trained.norm.clone()).unwrap();
    let (train_set, _) = train::split(&samples, cfg.train.val_scenes);
    let obs: Vec<Observation> = train_set.iter().map(|s| Observation::new(s, &cfg.obs)).collect();
    let scenes: Vec<(&Observation, u64)> = obs.iter().zip(0u64..).collect();
    let min_ade = |m: &Model| {
        let p = Planning::new(&nn, m, scenes.len()).unwrap();
        let c = p.run(&nn, m, &scenes, PlanOptions::default()).unwrap();
        c.iter()
            .zip(train_set)
            .map(|(c, s)| {
                c.plans
                    .iter()
                    .map(|p| feasibleflow::model::action::ade(p, &s.expert_plan()))
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / c.len() as f64
    };
    let (after, before) = (min_ade(&trained), min_ade(&fresh));
    eprintln!("min ADE over the candidates: untrained {before:.2} m, trained {after:.2} m");
    assert!(after < 0.5 * before, "min ADE over the candidates: untrained {before:.2} m, trained {after:.2} m");
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn the_outcome_ranker_reads_the_field_at_each_candidates_poses_and_learns_exact_outcomes() {
    // m2: the cached field features are the decoder's tails at each candidate's own poses, the
    // labels are the exact evaluator's outcomes of each candidate, and `--select arr` follows
    // the ARR rule on the predicted outcomes.
    let nn = nn();
    let samples = generate_set(25, 30);
    let cfg = tiny(Variant::M2);
    let out = tmp("m2");
    run(&nn, &samples, &cfg, &out, false, None);
    let text = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header = text.lines().next().unwrap();
    for name in ["rank_g", "rank_ttc", "rank_ep", "anchor"] {
        assert!(header.split(',').any(|h| h == name), "{name} in {header}");
    }
    let (m, _) = Model::load(&nn, &out.join("checkpoint.safetensors"), None).unwrap();
    let items = train::data::prepare(&samples[..5], &cfg, &m.norm, &m.gmm);
    let item_refs: Vec<&train::data::Item> = items.iter().collect();
    let refs: Vec<&Sample> = samples[..5].iter().collect();
    let planning = Planning::new(&nn, &m, 4).unwrap();
    // Three scenes per predictor batch against four per planning batch: the chunks do not align.
    let pred = OutcomePredictor::new(&nn, &m, 3).unwrap().expect("m2 has an outcome ranker");
    let cache =
        train::data::epoch_candidates(&nn, &m, &planning, Some(&pred), &refs, &item_refs, &[0, 1, 2, 3, 4], 9).unwrap();
    let k = cfg.model.modes;
    let one = FieldDecoder::new(&nn, &m, 1, 1).unwrap();
    let mut scenes = Vec::new();
    for (i, c) in cache.iter().enumerate() {
        assert_eq!((c.tails.len(), c.outcomes.len()), (k, k));
        let again = planning
            .run(&nn, &m, &[(&items[i].obs, i as u64)], PlanOptions { steps: 1, source_mean: false, seed: 9 })
            .unwrap();
        assert_eq!(again[0].plans, c.plans, "the cache holds this epoch's one-step candidates");
        let scorer = SceneScorer::new(&samples[i], Metric::Pdms).unwrap();
        let d = m.planner.d();
        for j in [0, k - 1] {
            let s = scorer.score(&[c.plans[j]])[0];
            assert_eq!(c.outcomes[j], Outcome::exact(&s), "scene {i} candidate {j}");
            for step in [0, 7] {
                let p = one.probabilities(&nn, &again[0].field[step * d..(step + 1) * d], &[c.plans[j][step]]).unwrap();
                let want = tails(&p[0]);
                let got = &c.tails[j][step * 4..step * 4 + 4];
                for (a, b) in want.iter().zip(got) {
                    assert!((a - b).abs() < 1e-5, "scene {i} candidate {j} step {step}: {want:?} vs {got:?}");
                }
            }
        }
        scenes.push(again.into_iter().next().unwrap());
    }
    // ARR: the anchor survives; the pick's predicted g and TTC are at least the anchor's and its
    // EP is the best of those kept; predictions do not depend on the batch.
    let part = &scenes[..3];
    let t = pred.tails(&nn, &m, part).unwrap();
    let p = pred.predict(&nn, &m, part, &t).unwrap();
    let alone = pred.predict(&nn, &m, &part[2..], &t[2..]).unwrap();
    assert_eq!(alone[0], p[2]);
    for ((c, p), choice) in part.iter().zip(&p).zip(pred.select(&nn, &m, part).unwrap()) {
        let a = c.imitation_choice();
        assert_eq!(choice.anchor, a);
        let x = choice.choice;
        assert!(
            x == a
                || (p[x].g >= p[a].g && p[x].ttc >= p[a].ttc && p[x].ep > p[a].ep)
                || (p[x].g >= p[a].g && p[x].ttc >= p[a].ttc && p[x].ep == p[a].ep && c.scores[x] > c.scores[a])
        );
        for i in 0..k {
            if p[i].g >= p[a].g && p[i].ttc >= p[a].ttc {
                assert!(p[i].ep <= p[x].ep, "a kept candidate with a higher predicted EP");
            }
        }
    }
    let set = out.join("s.mcap");
    let mut w = SceneWriter::create(&set, &Default::default()).unwrap();
    for s in &samples[..6] {
        w.write(s).unwrap();
    }
    w.finish().unwrap();
    let o = cli(&["eval", "--model", out.to_str().unwrap(), "--scenes", set.to_str().unwrap(), "--select", "arr"]);
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("ARR selection"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn ablate_tabulates_variants_and_selectors_and_resumes_without_retraining() {
    let dir = tmp("ablate");
    let write = |name: &str, seed: u64, n: usize| {
        let p = dir.join(name);
        let mut w = SceneWriter::create(&p, &Default::default()).unwrap();
        for s in generate_set(seed, n) {
            w.write(&s).unwrap();
        }
        w.finish().unwrap();
        p.to_str().unwrap().to_owned()
    };
    let (tr, te) = (write("train.mcap", 26, 24), write("test.mcap", 27, 6));
    let out = dir.join("abl");
    let args = [
        "ablate",
        "--train",
        &tr,
        "--test",
        &te,
        "--out",
        out.to_str().unwrap(),
        "--preset",
        "tiny",
        "--seeds",
        "1",
        "--variants",
        "m0,m2,m3",
        "--source-seeds",
        "0,1",
        "--set",
        "train.epochs=1",
        "--set",
        "post.epochs=1",
    ];
    let o = cli(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = std::fs::read_to_string(out.join("results.md")).unwrap();
    for row in ["| m0 | 1 |", "| m2 | 1 |", "| m3 | 1 |", "| log replay |", "| PDM-Closed |"] {
        assert!(results.contains(row), "{row} in\n{results}");
    }
    // Per run and source seed: the oracle is the best of the slate, so no selector beats it.
    let seeds = ["0", "1"];
    for (run, names) in [
        ("m0-s0", vec!["imitation", "oracle", "nearest-to-expert"]),
        ("m2-s0", vec!["ARR", "imitation", "oracle", "nearest-to-expert"]),
        ("m3-s0", vec!["ARR", "imitation", "oracle", "nearest-to-expert"]),
    ] {
        let text = std::fs::read_to_string(out.join(run).join("selectors.csv")).unwrap();
        assert!(text.starts_with("source_seed,selector,"), "{run}: {text}");
        let rows: Vec<(String, String, f64)> = text
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f[0].to_owned(), f[1].to_owned(), f.last().unwrap().parse().unwrap())
            })
            .collect();
        let want: Vec<(&str, &str)> = seeds.iter().flat_map(|s| names.iter().map(move |n| (*s, *n))).collect();
        assert_eq!(rows.iter().map(|r| (r.0.as_str(), r.1.as_str())).collect::<Vec<_>>(), want, "{run}");
        for seed in seeds {
            let of_seed: Vec<_> = rows.iter().filter(|r| r.0 == seed).collect();
            let oracle = of_seed.iter().find(|r| r.1 == "oracle").unwrap().2;
            assert!(of_seed.iter().all(|r| r.2 <= oracle + 1e-9), "{run}: {rows:?}");
        }
    }
    // The outcome ranker's check: concordances are shares, ARR's moves are counted.
    for run in ["m2-s0", "m3-s0"] {
        let text = std::fs::read_to_string(out.join(run).join("ranker.csv")).unwrap();
        assert_eq!(text.lines().count(), 1 + seeds.len(), "{run}: {text}");
        for line in text.lines().skip(1) {
            let f: Vec<f64> = line.split(',').skip(1).map(|x| x.parse().unwrap()).collect();
            assert_eq!(f.len(), 11, "{text}");
            for c in [1, 3, 5] {
                assert!(f[c].is_nan() && f[c - 1] == 0.0 || (0.0..=1.0).contains(&f[c]), "{run}: {text}");
            }
            assert!(f[6] >= 1.0 && f[6] <= 8.0 && (0.0..=1.0).contains(&f[7]), "{run}: {text}");
            assert!(f[8] + f[9] <= (f[7] * 6.0).round(), "{run}: moves on 6 test scenes: {text}");
        }
    }
    assert!(results.contains("| m2 | 0 |") && results.contains("| m3 | 0 |"), "{results}");
    // A second call finds every run evaluated and trains nothing.
    let ckpt = out.join("m2-s0").join("checkpoint.safetensors");
    let before = std::fs::metadata(&ckpt).unwrap().modified().unwrap();
    let o = cli(&args);
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stderr).contains("0 of 3 runs to do"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(std::fs::metadata(&ckpt).unwrap().modified().unwrap(), before);
    assert_eq!(std::fs::read_to_string(out.join("results.md")).unwrap(), results);
    // m3 is m2 post-trained: it cannot come without m2 before it.
    let e = one_line_error(&cli(&[&args[..11], &["--variants", "m3"]].concat()));
    assert!(e.contains("m2 must come before"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_feasibleflow")).args(args).output().unwrap()
}

fn one_line_error(o: &std::process::Output) -> String {
    assert_eq!(
        o.status.code(),
        Some(1),
        "stdout {} stderr {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    lines[0].to_owned()
}

#[test]
fn bad_inputs_are_one_line_errors_and_leave_nothing_half_written() {
    let dir = tmp("cli");
    let set = dir.join("s.mcap");
    let mut w = SceneWriter::create(&set, &Default::default()).unwrap();
    for s in generate_set(23, 20) {
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    let s = set.to_str().unwrap();
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    let base = ["train", "--scenes", s, "--out", r, "--preset", "tiny", "--set", "train.epochs=1"];
    let o = cli(&base);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A checkpoint of another variant, or other sizes, is refused by --resume.
    let e = one_line_error(&cli(&[&base[..], &["--resume", "--variant", "m0"]].concat()));
    assert!(e.contains("--resume") && e.contains("change"), "{e}");
    let e = one_line_error(&cli(&base));
    assert!(e.contains("not empty"), "{e}");
    // Planning with a checkpoint that is empty, truncated, or not a planner's.
    let ckpt = run.join("checkpoint.safetensors");
    let bytes = std::fs::read(&ckpt).unwrap();
    let plan = |model: &Path, out: &Path| {
        cli(&["plan", "--model", model.to_str().unwrap(), "--scenes", s, "--out", out.to_str().unwrap()])
    };
    let out = dir.join("plans.csv");
    for (name, content) in [("empty.safetensors", &bytes[..0]), ("trunc.safetensors", &bytes[..bytes.len() / 2])] {
        let p = dir.join(name);
        std::fs::write(&p, content).unwrap();
        let e = one_line_error(&plan(&p, &out));
        assert!(e.contains(name), "{e}");
        assert!(!out.exists(), "nothing written");
    }
    let e = one_line_error(&plan(&dir.join("nothing"), &out));
    assert!(e.contains("no planner checkpoint"), "{e}");
    // The planner's own checkpoint works, and eval prints the table.
    assert!(plan(&run, &out).status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 1 + 20 * 8);
    let o = cli(&["eval", "--model", r, "--scenes", s]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("PDMS"));
    // ARR selection needs an outcome ranker (variant m2).
    let e =
        one_line_error(&cli(&["plan", "--model", r, "--scenes", s, "--out", out.to_str().unwrap(), "--select", "arr"]));
    assert!(e.contains("outcome ranker") && e.contains("m2"), "{e}");
    // A diverging run stops with the step number, leaving nothing behind.
    let div = dir.join("div");
    let e = one_line_error(&cli(&[
        "train",
        "--scenes",
        s,
        "--out",
        div.to_str().unwrap(),
        "--preset",
        "tiny",
        "--set",
        "train.lr=1e30",
        "--set",
        "train.clip=0",
        "--set",
        "train.epochs=3",
    ]));
    assert!(e.contains("non-finite") && e.contains("at step"), "{e}");
    // It failed before its first checkpoint, so the run it made is gone (issue 17 item 9).
    assert!(!div.exists(), "{:?}", std::fs::read_dir(&div).map(|d| d.count()));
    // A scene set whose samples lack the expert's future does not read.
    let short = dir.join("short.mcap");
    let mut w = SceneWriter::create(&short, &Default::default()).unwrap();
    let mut s0 = generate_set(24, 1).remove(0);
    s0.ego.truncate(T0 + 1);
    assert!(s0.ego.len() < NUM_FRAMES);
    let wrote = w.write(&s0).is_ok();
    if wrote {
        w.finish().unwrap();
        let e = one_line_error(&cli(&[
            "train",
            "--scenes",
            short.to_str().unwrap(),
            "--out",
            dir.join("r2").to_str().unwrap(),
        ]));
        assert!(e.contains("ego states"), "{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
