//! The paper's ablation as one study (`feasibleflow ablate`): every variant trained with every
//! seed, each evaluated on a test set (one-step planning, the variant's selector; m3 is the m2
//! run of the same seed post-trained), and the tables (mean ± sample standard deviation over
//! seeds) with the baselines (log replay, constant velocity, PDM-Closed) on the same scenes,
//! and a PNG of PDMS per variant. Resumable: a run whose evaluation exists is not redone; an
//! interrupted training resumes from its last epoch checkpoint.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use super::error::TrainError;
use super::run_dir::{RunDir, write_atomic};
use super::{Event, post, split, time_steps};
use crate::eval::PlanScore;
use crate::eval::batch::{PlanSource, plan_of, score_samples};
use crate::eval::pdm_closed::Metric;
use crate::eval::scene::EvalOptions;
use crate::model::Model;
use crate::model::arr::{ArrChoice, Component, Outcome};
use crate::model::config::{Config, Variant};
use crate::model::plan::PlanOptions;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::scene::Sample;
use crate::util::AtomicFile;

/// What the study trains and tests.
pub struct Study<'a> {
    /// One run directory per variant and seed (`m1-s0/` ...), results.md and pdms.png.
    pub out: &'a Path,
    /// In table order; m3 needs m2 before it.
    pub variants: &'a [Variant],
    /// Seeds 0 .. seeds - 1 per variant.
    pub seeds: u64,
    /// The configuration of every run (its variant and seed set per run).
    pub base: Config,
    pub train: &'a [Sample],
    pub test: &'a [Sample],
    /// The test set's name in the table.
    pub test_name: &'a Path,
}

/// Mean and sample standard deviation.
pub fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n.max(1.0);
    let sd = if x.len() > 1 { (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    (m, sd)
}

impl Study<'_> {
    fn run_dir(&self, v: Variant, seed: u64) -> RunDir {
        RunDir::new(self.out.join(format!("{}-s{seed}", v.name())))
    }

    /// M3 is M2 post-trained: each m3 seed starts from the m2 run of the same seed.
    pub fn check(&self) -> Result<(), TrainError> {
        for (i, v) in self.variants.iter().enumerate() {
            if let Some(src) = v.post_source() {
                if !self.variants[..i].contains(&src) {
                    return Err(TrainError::PostBeforeSource { variant: v.name(), from: src.name() });
                }
            }
        }
        Ok(())
    }

    /// Trains and evaluates every run not evaluated yet, then writes and returns the tables;
    /// `say` hears the progress lines.
    pub fn run(&self, nn: &Nn, say: &mut dyn FnMut(String)) -> Result<String, TrainError> {
        self.check()?;
        std::fs::create_dir_all(self.out).map_err(TrainError::io(self.out))?;
        let todo: Vec<(Variant, u64)> = self
            .variants
            .iter()
            .flat_map(|&v| (0..self.seeds).map(move |s| (v, s)))
            .filter(|&(v, s)| !self.run_dir(v, s).eval().exists())
            .collect();
        // Say up front what is left and how long it takes: one timed step per variant.
        let estimate = self.estimate(nn, &todo)?;
        say(format!(
            "{} of {} runs to do; about {:.0} min of training at this machine's current speed (steps only, +15 % for epoch work)",
            todo.len(),
            self.variants.len() * self.seeds as usize,
            estimate / 60.0
        ));
        // Runs evaluated before the selector table existed get it now (planning only).
        for &v in self.variants {
            for seed in 0..self.seeds {
                let run = self.run_dir(v, seed);
                if run.eval().exists() && !run.selectors().exists() {
                    write_selectors(&run.selectors(), &evaluate(nn, &run, self.test, v)?)?;
                }
            }
        }
        let started = Instant::now();
        for (i, &(v, seed)) in todo.iter().enumerate() {
            let run = self.run_dir(v, seed);
            let resume = run.checkpoint().exists();
            say(format!(
                "[{}/{}] {} seed {seed}{}",
                i + 1,
                todo.len(),
                v.name(),
                if resume { " (resuming)" } else { "" }
            ));
            let t = Instant::now();
            let steps = self.train_one(nn, &run, v, seed, resume, say)?;
            let by = evaluate(nn, &run, self.test, v)?;
            write_selectors(&run.selectors(), &by)?;
            let scores = by.into_iter().next().expect("the variant's selector").1;
            write_eval(&run.eval(), &scores)?;
            say(format!(
                "  trained {steps} steps in {:.0} s; test PDMS {:.1} ({:.0} min so far)",
                t.elapsed().as_secs_f64(),
                PlanScore::means(&scores)[5],
                started.elapsed().as_secs_f64() / 60.0
            ));
        }
        self.write_results()
    }

    /// Seconds of training the runs `todo` will take at this machine's current speed.
    fn estimate(&self, nn: &Nn, todo: &[(Variant, u64)]) -> Result<f64, TrainError> {
        let base = &self.base;
        let (fit, _) = split(self.train, base.train.val_scenes);
        let steps = (fit.len() / base.train.batch) as f64 * base.train.epochs as f64;
        let sample = &self.train[..self.train.len().min(256)];
        let mut estimate = 0.0;
        for &v in self.variants {
            let n = todo.iter().filter(|t| t.0 == v).count();
            if n == 0 {
                continue;
            }
            let mut cfg = base.clone();
            if let Some(src) = v.post_source() {
                cfg.variant = src;
                let update = post::time_updates(nn, sample, &cfg, 3)?;
                let updates = (fit.len() / cfg.post.batch) as f64 * cfg.post.epochs as f64;
                estimate += n as f64 * update * updates * 1.05;
                continue;
            }
            cfg.variant = v;
            let (step, _) = time_steps(nn, sample, &cfg, 3)?;
            estimate += n as f64 * step * steps * 1.15;
        }
        Ok(estimate)
    }

    /// Trains (or resumes) one run; the steps it has taken.
    fn train_one(
        &self,
        nn: &Nn,
        run: &RunDir,
        v: Variant,
        seed: u64,
        resume: bool,
        say: &mut dyn FnMut(String),
    ) -> Result<u64, TrainError> {
        let mut cfg = self.base.clone();
        cfg.variant = v;
        cfg.seed = seed;
        let source = self.run_dir(v.post_source().unwrap_or(Variant::M2), seed).checkpoint();
        if v.post_trained() {
            cfg = post::resolve(&Model::read_config(&source)?, &[])?;
        }
        if !resume {
            run.create(&cfg)?;
        }
        let mut on = |e: Event| {
            if let Event::Epoch { epoch, validation } = e {
                say(format!("  epoch {epoch}: validation PDMS {:.1}", validation.pdms));
            }
        };
        let out = run.path();
        let s = if v.post_trained() {
            post::run(nn, self.train, &source, &cfg, out, resume, None, &mut on)?
        } else {
            super::run(nn, self.train, &cfg, out, resume, None, &mut on)?
        };
        Ok(s.steps)
    }
}

fn write_eval(path: &Path, scores: &[PlanScore]) -> Result<(), TrainError> {
    let e = TrainError::io;
    let mut f = AtomicFile::create(path).map_err(e(path))?;
    writeln!(f, "nc,dac,ttc,comfort,ep,pdms").map_err(e(path))?;
    for s in scores {
        writeln!(f, "{},{},{},{},{:.6},{:.6}", s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms).map_err(e(path))?;
    }
    f.commit().map_err(e(path))
}

/// The mean row (x100) of an eval.csv.
fn read_eval(path: &Path) -> Result<[f64; 6], TrainError> {
    let text = std::fs::read_to_string(path).map_err(TrainError::io(path))?;
    let bad = || TrainError::NotATable { path: path.to_path_buf(), what: "an evaluation table" };
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse::<f64>()).collect::<Result<Vec<_>, _>>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if rows.is_empty() || rows.iter().any(|r| r.len() != 6) {
        return Err(bad());
    }
    let n = rows.len() as f64;
    Ok(std::array::from_fn(|j| 100.0 * rows.iter().map(|r| r[j]).sum::<f64>() / n))
}

/// The selectors tabulated on each run's own slate: the variant's selector first.
fn selectors(v: Variant) -> Vec<Selector> {
    if v.has_outcome_ranker() {
        vec![Selector::Arr, Selector::Imitation, Selector::Oracle]
    } else {
        vec![Selector::Imitation, Selector::Oracle]
    }
}

/// The test scores of a run's plans (one step, sources of seed 0) under each of its selectors,
/// all on the one slate of K candidates per scene (ARR's also checked against the exact values
/// in the run's ranker table).
pub fn evaluate(
    nn: &Nn,
    run: &RunDir,
    test: &[Sample],
    variant: Variant,
) -> Result<Vec<(Selector, Vec<PlanScore>)>, TrainError> {
    let (model, _) = Model::load(nn, &run.checkpoint(), None)?;
    let opts = SelectOptions {
        plan: PlanOptions { steps: 1, source_mean: false, seed: 0 },
        selector: Selector::Oracle,
        batch: test.len().min(64),
        threads: 0,
        field_draws: 1,
    };
    let selection = Selection::new(nn, &model, opts)?;
    let refs: Vec<&Sample> = test.iter().collect();
    let p = selection.run(nn, &model, &refs, &mut |_| {})?;
    let exact = p.picks.exact.as_ref().expect("the oracle scores the slate");
    let mut out = Vec::new();
    for sel in selectors(variant) {
        let picks = match sel {
            Selector::Oracle => p.picks.clone(),
            other => selection.choose(nn, &model, other, &p.candidates, &refs)?,
        };
        if let Some((choices, predicted)) = &picks.arr {
            write_ranker_check(&run.ranker(), exact, predicted, choices)?;
        }
        out.push((sel, exact.iter().zip(&picks.chosen).map(|(s, &c)| s[c]).collect()));
    }
    Ok(out)
}

/// What the outcome ranker predicts against the exact values on the test slates, and what ARR
/// does with it: pairwise concordance of γ with the exact g (pairs that differ in g), TTC and
/// EP (pairs that both pass the gate and differ), the share of scenes where ARR leaves the
/// anchor, and the exact PDMS change on those (wins, losses, mean).
fn write_ranker_check(
    path: &Path,
    exact: &[Vec<PlanScore>],
    predicted: &[Vec<Outcome>],
    choices: &[ArrChoice],
) -> Result<(), TrainError> {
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
    write_atomic(path, text.as_bytes())
}

fn write_selectors(path: &Path, rows: &[(Selector, Vec<PlanScore>)]) -> Result<(), TrainError> {
    let mut text = String::from("selector,nc,dac,ttc,comfort,ep,pdms\n");
    for (sel, scores) in rows {
        let m = PlanScore::means(scores);
        text += &format!("{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}\n", sel.name(), m[0], m[1], m[2], m[3], m[4], m[5]);
    }
    write_atomic(path, text.as_bytes())
}

/// selector -> mean row (x100) of a selectors.csv.
fn read_selectors(path: &Path) -> Result<Vec<(String, [f64; 6])>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(TrainError::io(path))?;
    let bad = || TrainError::NotATable { path: path.to_path_buf(), what: "a selector table" };
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let v: Vec<f64> = f[1..].iter().map(|x| x.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
            if v.len() != 6 {
                return Err(bad());
            }
            Ok((f[0].to_owned(), std::array::from_fn(|j| v[j])))
        })
        .collect()
}

fn baselines(test: &[Sample]) -> Result<Vec<(&'static str, [f64; 6])>, TrainError> {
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
        rows.push((name, PlanScore::means(&scores)));
    }
    Ok(rows)
}

impl Study<'_> {
    /// Writes results.md and pdms.png from the runs' tables; the table.
    fn write_results(&self) -> Result<String, TrainError> {
        let (out, variants, seeds, test, test_path) = (self.out, self.variants, self.seeds, self.test, self.test_name);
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
                .map(|s| self.run_dir(v, s).eval())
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
                .map(|s| self.run_dir(v, s).selectors())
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
                let path = self.run_dir(v, seed).ranker();
                let Ok(text) = std::fs::read_to_string(&path) else { continue };
                let f: Vec<&str> = text.lines().nth(1).unwrap_or("").split(',').collect();
                if f.len() != 11 {
                    return Err(TrainError::NotATable { path, what: "a ranker table" });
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
        write_atomic(&out.join("results.md"), table.as_bytes())?;
        let png = out.join("pdms.png");
        crate::render::plot::bar_chart("test PDMS per variant (mean, sd over seeds)", &bars)
            .save_png(&png)
            .map_err(TrainError::io(&png))?;
        Ok(table)
    }
}
