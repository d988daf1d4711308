//! The joint-transport probe (`eval --probe`, `train.probe_batches`): it measures what it says
//! (static's action never reads F_0, so its shortcut gap is exactly zero while m1's is not;
//! a loss's gradient scales with its weight; losses reach only the groups they read), and
//! logging it at every epoch end changes nothing in training, resumed or not.

mod model_common;

use model_common::{nn, tiny, tmp};
use std::collections::BTreeMap;
use std::path::Path;

use feasibleflow::model::{Config, Model, Variant};
use feasibleflow::nn::Nn;
use feasibleflow::scene::Sample;
use feasibleflow::scene::synth::generate_set;
use feasibleflow::train;
use feasibleflow::train::probe::{PROBE_TIMES, probe};
use feasibleflow::train::supervised::fresh_model;

fn probed(nn: &Nn, samples: &[Sample], cfg: &Config) -> BTreeMap<String, f64> {
    let model = fresh_model(nn, samples, cfg).unwrap();
    probe(nn, model, samples, 2).unwrap().into_iter().collect()
}

#[test]
fn the_probe_measures_what_it_says() {
    let nn = nn();
    let samples = generate_set(23, 24);
    let m1 = probed(&nn, &samples, &tiny(Variant::M1));
    let st = probed(&nn, &samples, &tiny(Variant::Static));
    let m0 = probed(&nn, &samples, &tiny(Variant::M0));
    let gap =
        |p: &BTreeMap<String, f64>, t: f32| p[&format!("shortcut.t={t}.shuffled")] - p[&format!("shortcut.t={t}.true")];
    for t in PROBE_TIMES {
        // Static's h reads F_1 - u_F(F_1, 0, 1): another scene's F_0 changes nothing at all.
        assert_eq!(gap(&st, t), 0.0, "static at t = {t}");
    }
    // m1's h reads F_t = (1 - t) F_0 + t F_1: another scene's F_0 moves its action at t < 1.
    assert!(gap(&m1, 0.2).abs() > 0.0, "m1 reads F_0 through h(F_t) at t = 0.2");
    assert!(m1["one_step.field_sensitivity"] > 0.0 && st["one_step.field_sensitivity"] > 0.0);
    // m0 has no field: no shortcut, no sensitivity, no cross term, no field losses.
    assert!(m0.keys().all(|k| !k.starts_with("shortcut") && !k.starts_with("one_step") && !k.starts_with("cross")));
    assert!(!m0.contains_key("grad.field.context") && m1.contains_key("grad.field.context"));
    assert!(m1["cross.target_share"] > 0.0 && !st.contains_key("cross.target_share"));
    // A loss reaches only what it reads: the BEV head's loss never the action network or the
    // rankers, the codec never the action network; the action's loss reaches the context.
    for p in [&m1, &m0] {
        assert_eq!(p["grad.sem.action"], 0.0);
        assert_eq!(p["grad.sem.ranker"], 0.0);
        assert!(p["grad.action.context"] > 0.0 && p["grad.action.action"] > 0.0);
    }
    assert_eq!(m1["grad.codec.action"], 0.0);
    for p in [&m1, &st, &m0] {
        assert!(p["plan.spread_m"] > 0.0 && p["plan.min_ade_m.steps=1"] > 0.0 && p["plan.min_ade_m.steps=2"] > 0.0);
    }
    // By hand: the gradient of lambda L is lambda times that of L.
    let mut twice = tiny(Variant::M1);
    twice.train.lambda.action = 2.0;
    let m1x2 = probed(&nn, &samples, &twice);
    for g in ["context", "action", "field"] {
        let (a, b) = (m1[&format!("grad.action.{g}")], m1x2[&format!("grad.action.{g}")]);
        assert!((b - 2.0 * a).abs() <= 1e-5 * b.abs(), "grad.action.{g}: {b} against 2 x {a}");
    }
}

#[test]
fn probe_batches_is_a_setting_written_only_when_set() {
    let set = |kv: &[&str]| {
        let sets: Vec<String> = kv.iter().map(|s| s.to_string()).collect();
        Config::from_options(Some("tiny"), None, &sets, None, None)
    };
    let on = set(&["train.probe_batches=3"]).unwrap();
    assert_eq!(on.train.probe_batches, 3);
    assert!(on.to_toml().contains("probe_batches = 3"));
    assert!(!set(&[]).unwrap().to_toml().contains("probe_batches"), "off: config.toml as before");
    assert!(set(&["train.probe_batches=65"]).unwrap_err().to_string().contains("at most 64"));
}

#[test]
fn probing_every_epoch_changes_nothing_in_training_and_resumes() {
    let nn = nn();
    let samples = generate_set(21, 30);
    let run = |cfg: &Config, out: &Path, resume: bool, stop: Option<u64>| {
        train::run(&nn, &samples, cfg, out, resume, stop, &mut |_| {}).unwrap()
    };
    let plain = tiny(Variant::M1);
    let mut probing = plain.clone();
    probing.train.probe_batches = 2;
    let (a, b, c) = (tmp("probe-plain"), tmp("probe-probing"), tmp("probe-resumed"));
    run(&plain, &a, false, None);
    run(&probing, &b, false, None);
    run(&probing, &c, false, Some(1));
    run(&probing, &c, true, None);
    let bytes = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    // The checkpoints differ in their recorded configuration only: every weight, moment and
    // EMA is the same.
    let flats = |d: &Path| {
        let (m, _) = Model::load(&nn, &d.join("checkpoint.safetensors"), None).unwrap();
        let s = &m.store;
        let ema = s.ema.as_ref().map(|e| e.read(&nn.ctx).unwrap());
        (s.params.read(&nn.ctx).unwrap(), s.m.read(&nn.ctx).unwrap(), s.v.read(&nn.ctx).unwrap(), ema)
    };
    assert!(flats(&a) == flats(&b), "the probe moves no weight");
    let losses = |d: &Path| {
        let text = String::from_utf8(bytes(d, "metrics.csv")).unwrap();
        let rate = text.lines().next().unwrap().split(',').position(|h| h == "steps_per_s").unwrap();
        let keep = |l: &str| {
            l.split(',').enumerate().filter(|(i, _)| *i != rate).map(|(_, f)| f.to_owned()).collect::<Vec<_>>()
        };
        text.lines().map(keep).collect::<Vec<_>>()
    };
    assert_eq!(losses(&a), losses(&b), "the same losses and validations");
    assert!(!a.join("probe.csv").exists());
    let text = String::from_utf8(bytes(&b, "probe.csv")).unwrap();
    assert_eq!(text.lines().next(), Some("epoch,key,value"));
    let epochs: std::collections::BTreeSet<&str> = text.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(epochs.into_iter().collect::<Vec<_>>(), ["1", "2", "3"]);
    assert!(text.contains(",shortcut.t=0.2.true,") && text.contains(",grad.field.context,"));
    assert_eq!(bytes(&b, "probe.csv"), bytes(&c, "probe.csv"), "a resumed run's probe.csv is the uninterrupted one's");
    assert_eq!(bytes(&b, "checkpoint.safetensors"), bytes(&c, "checkpoint.safetensors"));
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// `train.r_uniform` (0.5 in every preset): of the rows with r != t, that share gets r uniform
/// in [0, t]. By hand:
/// with every row r != t and r_uniform = 1, r / t is uniform (mean 1/2, a fifth of the rows
/// below 0.2); the default's intervals are short (t - r > 0.8 in well under 1 % of the rows),
/// the uniform ones reach the one-step map's [0, 1] (t - r > 0.8 in several %).
#[test]
fn r_uniform_draws_long_intervals_and_only_when_set() {
    use feasibleflow::train::supervised::draw_times;
    use feasibleflow::util::Rng;
    let mut tr = Config::preset("cpu").unwrap().train;
    assert_eq!(tr.r_uniform, 0.5, "every preset draws half of the r != t rows' r uniformly");
    tr.r_uniform = 0.0;
    tr.r_neq_t = 1.0;
    let n = 20_000;
    let draws = |tr: &feasibleflow::model::config::TrainConfig| {
        let mut rng = Rng::new(5);
        (0..n).map(|_| draw_times(&mut rng, tr)).collect::<Vec<_>>()
    };
    let share =
        |d: &[(f64, f64)], f: &dyn Fn(f64, f64) -> bool| d.iter().filter(|(t, r)| f(*t, *r)).count() as f64 / n as f64;
    let short = draws(&tr);
    assert!(short.iter().all(|(t, r)| r <= t));
    assert!(share(&short, &|t, r| t - r > 0.8) < 0.01);
    tr.r_uniform = 1.0;
    let long = draws(&tr);
    let mean = long.iter().map(|(t, r)| r / t).sum::<f64>() / n as f64;
    assert!((mean - 0.5).abs() < 0.01, "mean r / t {mean}");
    assert!((share(&long, &|t, r| r / t < 0.2) - 0.2).abs() < 0.01);
    assert!(share(&long, &|t, r| t - r > 0.8) > 0.03);
    // The t's are the default's draws: r_uniform adds its draws after them.
    assert_eq!(long[0].0, short[0].0);
    // A config.toml from before the option (no r_uniform) means 0, what it was trained with.
    let old = Config::preset("cpu").unwrap().to_toml().replace("r_uniform = 0.5\n", "");
    assert!(!old.contains("r_uniform"));
    assert_eq!(Config::written(&old).unwrap().train.r_uniform, 0.0);
    // A user's --config over a preset is not a written run: what it does not set is the preset's.
    assert_eq!(Config::resolve(None, Some("[train]\nbatch = 8\n"), &[]).unwrap().train.r_uniform, 0.5);
    assert_eq!(Config::written(&Config::preset("cpu").unwrap().to_toml()).unwrap(), Config::preset("cpu").unwrap());
}
