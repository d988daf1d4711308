//! `feasibleflow ablate`: the paper's ablation as one command. Trains every variant with every
//! seed on --train, evaluates each on --test (one-step planning, the variant's selector; m3 is
//! the m2 run of the same seed post-trained), and writes the tables (mean ± sample standard deviation over seeds) with the baselines (log
//! replay, constant velocity, PDM-Closed) on the same scenes, and a PNG of PDMS per variant.
//! Resumable: a run whose evaluation exists is not redone; an interrupted training resumes
//! from its last epoch checkpoint.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::plan::{PlanArgs, Select, means, plan_all};
use super::{CliResult, Fail, GpuArgs};
use crate::eval::PlanScore;
use crate::eval::batch::{PlanSource, plan_of, score_samples};
use crate::eval::pdm_closed::Metric;
use crate::eval::scene::EvalOptions;
use crate::fail;
use crate::model::Model;
use crate::model::arr::{ArrChoice, Component, Outcome, arr_select};
use crate::model::config::{Config, Variant};
use crate::model::plan::OutcomePredictor;
use crate::nn::Nn;
use crate::scene::Sample;
use crate::train;
use crate::util::AtomicFile;

/// Run every variant with every seed and tabulate.
///
/// Writes into --out: one run directory per variant and seed (`m1-s0/` ...: the `train`
/// outputs and `eval.csv`, the test scores of its plans), `results.md` (the component table and
/// the baselines; mean ± sample standard deviation over the seeds) and `pdms.png`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    /// Training scene set (MCAP).
    #[arg(long, value_name = "FILE")]
    pub train: PathBuf,
    /// Test scene set (MCAP), never used for training or choices.
    #[arg(long, value_name = "FILE")]
    pub test: PathBuf,
    /// Seeds per variant (0 .. N-1).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=20))]
    pub seeds: u64,
    /// Variants, in table order.
    #[arg(long, value_delimiter = ',', default_values_t = [Variant::M0, Variant::Static, Variant::M1, Variant::M2, Variant::M3])]
    pub variants: Vec<Variant>,
    /// Output directory (created; an existing one is resumed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Base preset of every run (tiny, demo, cpu, paper).
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// TOML configuration over the preset (every run).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one setting of every run (dotted key = TOML value); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

const EVAL_FILE: &str = "eval.csv";

fn run_dir(out: &Path, v: Variant, seed: u64) -> PathBuf {
    out.join(format!("{}-s{seed}", v.name()))
}

/// Mean and sample standard deviation.
pub fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n.max(1.0);
    let sd = if x.len() > 1 { (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    (m, sd)
}

fn write_eval(path: &Path, scores: &[PlanScore]) -> Result<(), Fail> {
    let e = |e: std::io::Error| fail!("{}: {e}", path.display());
    let mut f = AtomicFile::create(path).map_err(e)?;
    writeln!(f, "nc,dac,ttc,comfort,ep,pdms").map_err(e)?;
    for s in scores {
        writeln!(f, "{},{},{},{},{:.6},{:.6}", s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms).map_err(e)?;
    }
    f.commit().map_err(e)
}

/// The mean row (x100) of an eval.csv.
fn read_eval(path: &Path) -> Result<[f64; 6], Fail> {
    let text = std::fs::read_to_string(path).map_err(|e| fail!("{}: {e}", path.display()))?;
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse::<f64>()).collect::<Result<Vec<_>, _>>())
        .collect::<Result<_, _>>()
        .map_err(|e| fail!("{}: {e}", path.display()))?;
    if rows.is_empty() || rows.iter().any(|r| r.len() != 6) {
        return Err(fail!("{}: not an evaluation table", path.display()));
    }
    let n = rows.len() as f64;
    Ok(std::array::from_fn(|j| 100.0 * rows.iter().map(|r| r[j]).sum::<f64>() / n))
}

pub fn run(a: &Args) -> CliResult {
    let text = match &a.config {
        Some(p) => Some(std::fs::read_to_string(p).map_err(|e| fail!("{}: {e}", p.display()))?),
        None => None,
    };
    let base = Config::resolve(Some(&a.preset), text.as_deref(), &a.sets).map_err(Fail)?;
    if a.out.is_file() {
        return Err(fail!("--out {} is a file, not a directory", a.out.display()));
    }
    if crate::util::output::same_file(&a.train, &a.test) {
        return Err(fail!(
            "--train {} and --test {} are the same set: the test set must be held out from training",
            a.train.display(),
            a.test.display()
        ));
    }
    let train_set = crate::scene::io::read_all(&a.train).map_err(|e| fail!("{}: {e}", a.train.display()))?;
    let test_set = crate::scene::io::read_all(&a.test).map_err(|e| fail!("{}: {e}", a.test.display()))?;
    if train_set.is_empty() || test_set.is_empty() {
        return Err(fail!("--train and --test need scenes"));
    }
    // M3 is M2 post-trained: each m3 seed starts from the m2 run of the same seed.
    if let Some(i) = a.variants.iter().position(|&v| v == Variant::M3) {
        if !a.variants[..i].contains(&Variant::M2) {
            return Err(fail!("--variants: m3 is m2 post-trained, so m2 must come before it"));
        }
    }
    let nn = Nn::new(a.gpu.context()?);
    std::fs::create_dir_all(&a.out).map_err(|e| fail!("{}: {e}", a.out.display()))?;
    // Say up front what is left and how long it takes: one timed step per variant.
    let todo: Vec<(Variant, u64)> = a
        .variants
        .iter()
        .flat_map(|&v| (0..a.seeds).map(move |s| (v, s)))
        .filter(|&(v, s)| !run_dir(&a.out, v, s).join(EVAL_FILE).exists())
        .collect();
    let (fit, _) = train::split(&train_set, base.train.val_scenes);
    let steps = (fit.len() / base.train.batch) as f64 * base.train.epochs as f64;
    let mut estimate = 0.0;
    for &v in &a.variants {
        let n = todo.iter().filter(|t| t.0 == v).count();
        if n == 0 {
            continue;
        }
        let mut cfg = base.clone();
        let sample = &train_set[..train_set.len().min(256)];
        if v == Variant::M3 {
            cfg.variant = Variant::M2;
            let update = train::post::time_updates(&nn, sample, &cfg, 3).map_err(Fail)?;
            let updates = (fit.len() / cfg.post.batch) as f64 * cfg.post.epochs as f64;
            estimate += n as f64 * update * updates * 1.05;
            continue;
        }
        cfg.variant = v;
        let (step, _) = train::time_steps(&nn, sample, &cfg, 3).map_err(Fail)?;
        estimate += n as f64 * step * steps * 1.15;
    }
    eprintln!(
        "{} of {} runs to do; about {:.0} min of training at this machine's current speed (steps only, +15 % for epoch work)",
        todo.len(),
        a.variants.len() * a.seeds as usize,
        estimate / 60.0
    );
    // Runs evaluated before the selector table existed get it now (planning only).
    for &v in &a.variants {
        for seed in 0..a.seeds {
            let dir = run_dir(&a.out, v, seed);
            if dir.join(EVAL_FILE).exists() && !dir.join(SELECTORS_FILE).exists() {
                write_selectors(&dir.join(SELECTORS_FILE), &evaluate(&nn, &dir, &test_set, v)?)?;
            }
        }
    }
    let started = Instant::now();
    for (i, &(v, seed)) in todo.iter().enumerate() {
        let dir = run_dir(&a.out, v, seed);
        let mut cfg = base.clone();
        cfg.variant = v;
        cfg.seed = seed;
        let source = train::checkpoint_path(&run_dir(&a.out, Variant::M2, seed));
        if v == Variant::M3 {
            cfg = train::post::resolve(&Model::read_config(&source)?, &[]).map_err(Fail)?;
        }
        let resume = train::checkpoint_path(&dir).exists();
        if !resume {
            std::fs::create_dir_all(&dir).map_err(|e| fail!("{}: {e}", dir.display()))?;
            super::train::write_atomic(&dir.join(super::train::CONFIG_FILE), cfg.to_toml().as_bytes())?;
        }
        eprintln!("[{}/{}] {} seed {seed}{}", i + 1, todo.len(), v.name(), if resume { " (resuming)" } else { "" });
        let t = Instant::now();
        let mut on = |e: train::Event| {
            if let train::Event::Epoch { epoch, validation } = e {
                eprintln!("  epoch {epoch}: validation PDMS {:.1}", validation.pdms);
            }
        };
        let s = if v == Variant::M3 {
            train::post::run(&nn, &train_set, &source, &cfg, &dir, resume, None, &mut on)
        } else {
            train::run(&nn, &train_set, &cfg, &dir, resume, None, &mut on)
        }
        .map_err(Fail)?;
        let by = evaluate(&nn, &dir, &test_set, v)?;
        write_selectors(&dir.join(SELECTORS_FILE), &by)?;
        let scores = by.into_iter().next().expect("the variant's selector").1;
        write_eval(&dir.join(EVAL_FILE), &scores)?;
        eprintln!(
            "  trained {} steps in {:.0} s; test PDMS {:.1} ({:.0} min so far)",
            s.steps,
            t.elapsed().as_secs_f64(),
            means(&scores)[5],
            started.elapsed().as_secs_f64() / 60.0
        );
    }
    write_results(&a.out, &a.variants, a.seeds, &test_set, &a.test)
}

/// The selectors tabulated on each run's own slate: the variant's selector first.
fn selectors(v: Variant) -> Vec<Select> {
    if v.has_outcome_ranker() {
        vec![Select::Arr, Select::Imitation, Select::Oracle]
    } else {
        vec![Select::Imitation, Select::Oracle]
    }
}

fn select_name(s: Select) -> &'static str {
    match s {
        Select::Imitation => "imitation",
        Select::Arr => "ARR",
        Select::Oracle => "oracle",
        Select::Nearest => "nearest-to-expert",
    }
}

/// The test scores of a run's plans (one step, sources of seed 0) under each of its selectors,
/// all on the one slate of K candidates per scene.
pub fn evaluate(nn: &Nn, dir: &Path, test: &[Sample], variant: Variant) -> Result<Vec<(Select, Vec<PlanScore>)>, Fail> {
    let (model, _) = Model::load(nn, &train::checkpoint_path(dir), None)?;
    let args = PlanArgs {
        gpu: GpuArgs::default(),
        model: dir.to_path_buf(),
        scenes: PathBuf::new(),
        steps: 1,
        source_mean: false,
        seed: 0,
        select: Select::Oracle,
        batch: 64,
        threads: 0,
    };
    let p = plan_all(nn, &model, test.to_vec(), &args)?;
    let exact = p.exact.as_ref().expect("the oracle scores the slate");
    let mut out = Vec::new();
    for sel in selectors(variant) {
        let chosen: Vec<usize> = match sel {
            Select::Oracle => p.chosen.clone(),
            Select::Imitation => p.candidates.iter().map(|c| c.imitation_choice()).collect(),
            Select::Arr => {
                let pred = OutcomePredictor::new(nn, &model, 64)?
                    .ok_or_else(|| fail!("{}: no outcome ranker for ARR", dir.display()))?;
                let tails = pred.tails(nn, &model, &p.candidates)?;
                let predicted = pred.predict(nn, &model, &p.candidates, &tails)?;
                let choices: Vec<ArrChoice> =
                    p.candidates.iter().zip(&predicted).map(|(c, o)| arr_select(&c.scores, o)).collect();
                write_ranker_check(&dir.join(RANKER_FILE), exact, &predicted, &choices)?;
                choices.iter().map(|a| a.choice).collect()
            }
            Select::Nearest => unreachable!("not tabulated"),
        };
        out.push((sel, exact.iter().zip(&chosen).map(|(s, &c)| s[c]).collect()));
    }
    Ok(out)
}

const SELECTORS_FILE: &str = "selectors.csv";
const RANKER_FILE: &str = "ranker.csv";

/// What the outcome ranker predicts against the exact values on the test slates, and what ARR
/// does with it: pairwise concordance of γ with the exact g (pairs that differ in g), TTC and
/// EP (pairs that both pass the gate and differ), the share of scenes where ARR leaves the
/// anchor, and the exact PDMS change on those (wins, losses, mean).
fn write_ranker_check(
    path: &Path,
    exact: &[Vec<PlanScore>],
    predicted: &[Vec<Outcome>],
    choices: &[ArrChoice],
) -> Result<(), Fail> {
    let mut conc = [(0usize, 0usize); 3];
    for (ex, pr) in exact.iter().zip(predicted) {
        let o: Vec<Outcome> = ex.iter().map(Outcome::exact).collect();
        for i in 0..o.len() {
            for j in i + 1..o.len() {
                for (c, comp) in Component::ALL.into_iter().enumerate() {
                    if comp.gated() && (o[i].g < 1.0 || o[j].g < 1.0) {
                        continue;
                    }
                    let (a, b) = (o[i].get(comp), o[j].get(comp));
                    if a == b {
                        continue;
                    }
                    let (pa, pb) = (pr[i].get(comp), pr[j].get(comp));
                    conc[c].1 += 1;
                    conc[c].0 += ((a > b) == (pa > pb)) as usize;
                }
            }
        }
    }
    let moved: Vec<f64> = choices
        .iter()
        .zip(exact)
        .filter(|(a, _)| a.choice != a.anchor)
        .map(|(a, ex)| ex[a.choice].pdms - ex[a.anchor].pdms)
        .collect();
    let n = choices.len().max(1) as f64;
    let kept = choices.iter().map(|a| a.kept as f64).sum::<f64>() / n;
    let share = |c: (usize, usize)| if c.1 == 0 { f64::NAN } else { c.0 as f64 / c.1 as f64 };
    let text = format!(
        "pairs_g,concordance_g,pairs_ttc,concordance_ttc,pairs_ep,concordance_ep,kept_mean,moved_share,moved_better,moved_worse,moved_delta_pdms\n\
         {},{:.4},{},{:.4},{},{:.4},{:.3},{:.4},{},{},{:.5}\n",
        conc[0].1,
        share(conc[0]),
        conc[1].1,
        share(conc[1]),
        conc[2].1,
        share(conc[2]),
        kept,
        moved.len() as f64 / n,
        moved.iter().filter(|d| **d > 0.0).count(),
        moved.iter().filter(|d| **d < 0.0).count(),
        if moved.is_empty() { 0.0 } else { moved.iter().sum::<f64>() / moved.len() as f64 },
    );
    super::train::write_atomic(path, text.as_bytes())
}

fn write_selectors(path: &Path, rows: &[(Select, Vec<PlanScore>)]) -> Result<(), Fail> {
    let mut text = String::from("selector,nc,dac,ttc,comfort,ep,pdms\n");
    for (sel, scores) in rows {
        let m = means(scores);
        text +=
            &format!("{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}\n", select_name(*sel), m[0], m[1], m[2], m[3], m[4], m[5]);
    }
    super::train::write_atomic(path, text.as_bytes())
}

/// selector -> mean row (x100) of a selectors.csv.
fn read_selectors(path: &Path) -> Result<Vec<(String, [f64; 6])>, Fail> {
    let text = std::fs::read_to_string(path).map_err(|e| fail!("{}: {e}", path.display()))?;
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let v: Vec<f64> = f[1..]
                .iter()
                .map(|x| x.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| fail!("{}: {e}", path.display()))?;
            if v.len() != 6 {
                return Err(fail!("{}: not a selector table", path.display()));
            }
            Ok((f[0].to_owned(), std::array::from_fn(|j| v[j])))
        })
        .collect()
}

fn baselines(test: &[Sample]) -> Result<Vec<(&'static str, [f64; 6])>, Fail> {
    let mut rows = Vec::new();
    for (name, src) in [
        ("log replay", PlanSource::Log),
        ("constant velocity", PlanSource::ConstantVelocity),
        ("PDM-Closed", PlanSource::PdmClosed),
    ] {
        let s = score_samples(test, 0, Metric::Pdms, EvalOptions::default(), |sample, scorer| {
            plan_of(src, sample, scorer, Metric::Pdms)
        })?;
        let scores: Vec<PlanScore> = s.into_iter().map(|x| x.pdms).collect();
        rows.push((name, means(&scores)));
    }
    Ok(rows)
}

fn write_results(out: &Path, variants: &[Variant], seeds: u64, test: &[Sample], test_path: &Path) -> CliResult {
    let mut table = format!(
        "Test set: {} ({} scenes). Mean ± sample standard deviation over seeds 0..{}; one MeanFlow step, K = 8, the variant's selector (imitation; ARR for m2 and m3).\n\n\
         | variant | seeds | NC | DAC | TTC | Comf. | EP | PDMS |\n|---|---|---|---|---|---|---|---|\n",
        test_path.display(),
        test.len(),
        seeds - 1
    );
    let mut bars = Vec::new();
    let mut per_seed: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for &v in variants {
        let rows: Vec<[f64; 6]> = (0..seeds)
            .map(|s| run_dir(out, v, s).join(EVAL_FILE))
            .filter(|p| p.exists())
            .map(|p| read_eval(&p))
            .collect::<Result<_, _>>()?;
        if rows.is_empty() {
            continue;
        }
        let cols: Vec<String> = (0..6)
            .map(|j| {
                let (m, sd) = mean_sd(&rows.iter().map(|r| r[j]).collect::<Vec<_>>());
                format!("{m:.1} ± {sd:.1}")
            })
            .collect();
        table += &format!("| {} | {} | {} |\n", v.name(), rows.len(), cols.join(" | "));
        let pdms: Vec<f64> = rows.iter().map(|r| r[5]).collect();
        let (m, sd) = mean_sd(&pdms);
        bars.push((v.name().to_owned(), m, sd));
        per_seed.insert(v.name().to_owned(), pdms);
    }
    for (name, m) in baselines(test)? {
        table += &format!(
            "| {name} | - | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            m[0], m[1], m[2], m[3], m[4], m[5]
        );
    }
    // Selectors on each variant's own slate.
    table += "\nSelectors on each run's own slate (the same K candidates per scene; oracle = the best exact PDMS among them, \
              an upper bound that reads the logged future). PDMS, mean ± sample sd over seeds:\n\n\
              | slate | seeds | imitation | ARR | oracle |\n|---|---|---|---|---|\n";
    for &v in variants {
        let runs: Vec<Vec<(String, [f64; 6])>> = (0..seeds)
            .map(|s| run_dir(out, v, s).join(SELECTORS_FILE))
            .filter(|p| p.exists())
            .map(|p| read_selectors(&p))
            .collect::<Result<_, _>>()?;
        if runs.is_empty() {
            continue;
        }
        let cell = |name: &str| {
            let x: Vec<f64> = runs.iter().filter_map(|r| r.iter().find(|e| e.0 == name).map(|e| e.1[5])).collect();
            if x.is_empty() {
                "-".to_owned()
            } else {
                let (m, sd) = mean_sd(&x);
                format!("{m:.1} ± {sd:.1}")
            }
        };
        table += &format!(
            "| {} | {} | {} | {} | {} |\n",
            v.name(),
            runs.len(),
            cell("imitation"),
            cell("ARR"),
            cell("oracle")
        );
    }
    // The outcome ranker against the exact values, per run.
    let mut ranker = String::new();
    for &v in variants {
        for seed in 0..seeds {
            let path = run_dir(out, v, seed).join(RANKER_FILE);
            let Ok(text) = std::fs::read_to_string(&path) else { continue };
            let f: Vec<&str> = text.lines().nth(1).unwrap_or("").split(',').collect();
            if f.len() != 11 {
                return Err(fail!("{}: not a ranker table", path.display()));
            }
            let pct = |x: &str| x.parse::<f64>().map_or("-".to_owned(), |v| format!("{:.1}", 100.0 * v));
            ranker += &format!(
                "| {} | {seed} | {} ({}) | {} ({}) | {} ({}) | {} | {} | {} / {} | {} |\n",
                v.name(),
                pct(f[1]),
                f[0],
                pct(f[3]),
                f[2],
                pct(f[5]),
                f[4],
                f[6],
                pct(f[7]),
                f[8],
                f[9],
                f[10].parse::<f64>().map_or("-".to_owned(), |d| format!("{:+.2}", 100.0 * d)),
            );
        }
    }
    if !ranker.is_empty() {
        table += "\nThe outcome ranker against the exact values on the test slates: pairwise concordance (%, pairs) of γ^g with \
                  the exact g = NC x DAC over pairs that differ in g, of γ^TTC and γ^EP over pairs that both pass the gate and \
                  differ; candidates ARR keeps (mean, the anchor included); the share of scenes where ARR leaves the anchor, \
                  how often that raised / lowered the exact PDMS, and the mean change there (x100):\n\n\
                  | run | seed | g | TTC | EP | kept | moved % | better / worse | ΔPDMS when moved |\n|---|---|---|---|---|---|---|---|---|\n";
        table += &ranker;
    }
    table += "\nPDMS per seed:\n\n";
    for (v, p) in &per_seed {
        table += &format!("- {v}: {}\n", p.iter().map(|x| format!("{x:.1}")).collect::<Vec<_>>().join(", "));
    }
    super::train::write_atomic(&out.join("results.md"), table.as_bytes())?;
    let png = out.join("pdms.png");
    crate::render::plot::bar_chart("test PDMS per variant (mean, sd over seeds)", &bars)
        .save_png(&png)
        .map_err(|e| fail!("{}: {e}", png.display()))?;
    print!("{table}");
    Ok(())
}
