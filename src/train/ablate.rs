//! The paper's ablation as one study (`feasibleflow ablate`): every variant trained with every
//! training seed, each evaluated on a test set with several source seeds (one-step planning;
//! the variant's selector, and every other selector on the same slate; the field's accuracy
//! and AUC for variants with a field; m3 is the m2 run of the same seed post-trained), and the
//! tables: mean ± sample standard deviation over training seeds (each seed's figure the mean
//! over the source seeds), the paired differences the paper's claims rest on with their 95 %
//! intervals, the baselines on the same scenes and a PNG of PDMS per variant. Resumable: a run
//! whose evaluation exists is not redone; an interrupted training resumes from its last epoch
//! checkpoint.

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
use crate::model::field_eval;
use crate::model::plan::PlanOptions;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::scene::Sample;
use crate::util::AtomicFile;

/// Every variant's configuration for the study: `preset`, then the TOML `config`, then each
/// `--set`: `KEY=VALUE` for every variant, `VARIANT:KEY=VALUE` for that variant only (after the
/// shared ones). A variant prefix must name one of `variants`.
pub fn variant_configs(
    preset: &str,
    config: Option<&Path>,
    sets: &[String],
    variants: &[Variant],
) -> Result<BTreeMap<Variant, Config>, TrainError> {
    let mut shared = Vec::new();
    let mut own: Vec<(Variant, String)> = Vec::new();
    for s in sets {
        match s.split_once(':') {
            Some((v, kv)) if !v.contains('=') => own.push((v.parse::<Variant>()?, kv.to_owned())),
            _ => shared.push(s.clone()),
        }
    }
    if let Some((v, _)) = own.iter().find(|(v, _)| !variants.contains(v)) {
        return Err(TrainError::SetForOtherVariant(v.name()));
    }
    let mut configs = BTreeMap::new();
    for &v in variants {
        let mut sets = shared.clone();
        sets.extend(own.iter().filter(|(w, _)| *w == v).map(|(_, kv)| kv.clone()));
        configs.insert(v, Config::from_options(Some(preset), config, &sets, Some(v), None)?);
    }
    Ok(configs)
}

/// What the study trains and tests.
pub struct Study<'a> {
    /// One run directory per variant and seed (`m1-s0/` ...), results.md and pdms.png.
    pub out: &'a Path,
    /// In table order; a post-trained variant needs its source before it.
    pub variants: &'a [Variant],
    /// Training seeds 0 .. seeds - 1 per variant.
    pub seeds: u64,
    /// The configuration of each variant's runs (its seed set per run); a post-trained variant
    /// takes its source's, with its own `post.*` settings.
    pub configs: BTreeMap<Variant, Config>,
    /// The source seeds every run is tested with (the test figures are their mean).
    pub source_seeds: &'a [u64],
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

/// The 0.975 quantile of Student's t with `dof` degrees of freedom (two-sided 95 %), from the
/// standard table (1..=30; the normal's 1.96 beyond).
pub fn t975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    if dof == 0 { f64::NAN } else { T.get(dof - 1).copied().unwrap_or(1.96) }
}

/// Mean of paired differences and the half-width of its 95 % t interval (NaN for one pair).
pub fn paired(d: &[f64]) -> (f64, f64) {
    let (m, sd) = mean_sd(d);
    let half = if d.len() > 1 { t975(d.len() - 1) * sd / (d.len() as f64).sqrt() } else { f64::NAN };
    (m, half)
}

impl Study<'_> {
    fn run_dir(&self, v: Variant, seed: u64) -> RunDir {
        RunDir::new(self.out.join(format!("{}-s{seed}", v.name())))
    }

    /// A post-trained variant needs its source earlier in the list, and every variant a
    /// configuration.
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

    fn config_of(&self, v: Variant) -> Config {
        let mut cfg =
            self.configs.get(&v).cloned().unwrap_or_else(|| self.configs.values().next().cloned().unwrap_or_default());
        cfg.variant = v;
        cfg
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
            "{} of {} runs to do; about {:.0} min of training at this machine's current speed (steps only, +15 % for epoch work), then {} test evaluation{} per run",
            todo.len(),
            self.variants.len() * self.seeds as usize,
            estimate / 60.0,
            self.source_seeds.len(),
            if self.source_seeds.len() == 1 { "" } else { "s" }
        ));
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
            let load0 = load_average();
            // A run whose training finished (its timing is written after) but whose tests did not.
            let steps = if run.timing().exists() && run.checkpoint().exists() {
                0
            } else {
                let s = self.train_one(nn, &run, v, seed, resume, say)?;
                write_atomic(
                    &run.timing(),
                    format!(
                        "seconds,load_start,load_end\n{:.1},{load0},{}\n",
                        t.elapsed().as_secs_f64(),
                        load_average()
                    )
                    .as_bytes(),
                )?;
                s
            };
            let pdms = self.test_one(nn, &run, v)?;
            say(format!(
                "  trained {steps} steps in {:.0} s; test PDMS {pdms:.1} (mean of {} source seeds; {:.0} min so far)",
                t.elapsed().as_secs_f64(),
                self.source_seeds.len(),
                started.elapsed().as_secs_f64() / 60.0
            ));
        }
        self.write_results()
    }

    /// Seconds of training the runs `todo` will take at this machine's current speed.
    fn estimate(&self, nn: &Nn, todo: &[(Variant, u64)]) -> Result<f64, TrainError> {
        let sample = &self.train[..self.train.len().min(256)];
        let mut estimate = 0.0;
        for &v in self.variants {
            let n = todo.iter().filter(|t| t.0 == v).count();
            if n == 0 {
                continue;
            }
            let mut cfg = self.config_of(v.post_source().unwrap_or(v));
            let (fit, _) = split(self.train, cfg.train.val_scenes);
            if v.post_trained() {
                cfg.post = self.config_of(v).post;
                let update = post::time_updates(nn, sample, &cfg, 3)?;
                let updates = (fit.len() / cfg.post.batch) as f64 * cfg.post.epochs as f64;
                estimate += n as f64 * update * updates * 1.05;
                continue;
            }
            let steps = (fit.len() / cfg.train.batch) as f64 * cfg.train.epochs as f64;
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
        let mut cfg = self.config_of(v);
        cfg.seed = seed;
        let source = self.run_dir(v.post_source().unwrap_or(Variant::M2), seed).checkpoint();
        if v.post_trained() {
            let own = self.config_of(v);
            let sets = post_sets(&own);
            cfg = post::resolve(&Model::read_config(&source)?, &sets)?;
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

    /// Tests one run with every source seed: selectors.csv, ranker.csv and field.csv per seed,
    /// and eval.csv (per scene, the variant's selector, mean over the source seeds) last, as
    /// the run's completion mark; the mean test PDMS.
    fn test_one(&self, nn: &Nn, run: &RunDir, v: Variant) -> Result<f64, TrainError> {
        let (model, _) = Model::load(nn, &run.checkpoint(), None)?;
        let n = self.test.len();
        let mut mean: Vec<[f64; 6]> = vec![[0.0; 6]; n];
        let (mut sel_rows, mut ranker_rows, mut field_rows) = (String::new(), String::new(), String::new());
        for &seed in self.source_seeds {
            let by = evaluate(nn, &model, self.test, v, seed, &mut |text| ranker_rows += &format!("{seed},{text}"))?;
            for (sel, scores) in &by {
                let m = PlanScore::means(scores);
                sel_rows += &format!(
                    "{seed},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}\n",
                    sel.name(),
                    m[0],
                    m[1],
                    m[2],
                    m[3],
                    m[4],
                    m[5]
                );
            }
            let own = &by[0].1;
            for (acc, s) in mean.iter_mut().zip(own) {
                for (a, x) in acc.iter_mut().zip([s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms]) {
                    *a += x / self.source_seeds.len() as f64;
                }
            }
            if v.has_field() {
                let f = field_eval::evaluate(nn, &model, self.test, seed, 64)?;
                field_rows += &format!(
                    "{seed},{},{:.5},{:.5},{:.5},{:.5},{:.5}\n",
                    f.queries,
                    f.feasible_share,
                    f.accuracy_reconstructed,
                    f.auc_reconstructed,
                    f.accuracy_predicted,
                    f.auc_predicted
                );
            }
        }
        write_atomic(&run.selectors(), format!("source_seed,{SELECTOR_HEADER}\n{sel_rows}").as_bytes())?;
        if !ranker_rows.is_empty() {
            write_atomic(&run.ranker(), format!("source_seed,{RANKER_HEADER}\n{ranker_rows}").as_bytes())?;
        }
        if !field_rows.is_empty() {
            write_atomic(&run.field(), format!("source_seed,{FIELD_HEADER}\n{field_rows}").as_bytes())?;
        }
        write_eval(&run.eval(), &mean)?;
        Ok(100.0 * mean.iter().map(|r| r[5]).sum::<f64>() / n.max(1) as f64)
    }
}

/// The `post.*` settings of `cfg` as `--set` overrides (a post-trained variant's own, over its
/// source's configuration).
fn post_sets(cfg: &Config) -> Vec<String> {
    let p = &cfg.post;
    vec![
        format!("post.epochs={}", p.epochs),
        format!("post.batch={}", p.batch),
        format!("post.lr={:e}", p.lr),
        format!("post.scale_lr={:e}", p.scale_lr),
        format!("post.sigma0={}", p.sigma0),
        format!("post.sources={}", p.sources),
        format!("post.log_every={}", p.log_every),
    ]
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "-".into())
}

const SELECTOR_HEADER: &str = "selector,nc,dac,ttc,comfort,ep,pdms";
const RANKER_HEADER: &str = "pairs_g,concordance_g,pairs_ttc,concordance_ttc,pairs_ep,concordance_ep,kept_mean,moved_share,moved_better,moved_worse,moved_delta_pdms";
const FIELD_HEADER: &str =
    "queries,feasible_share,accuracy_reconstructed,auc_reconstructed,accuracy_predicted,auc_predicted";

/// Per-scene means (fractions) of the variant's selector over the source seeds.
fn write_eval(path: &Path, rows: &[[f64; 6]]) -> Result<(), TrainError> {
    let e = TrainError::io;
    let mut f = AtomicFile::create(path).map_err(e(path))?;
    writeln!(f, "nc,dac,ttc,comfort,ep,pdms").map_err(e(path))?;
    for r in rows {
        writeln!(f, "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}", r[0], r[1], r[2], r[3], r[4], r[5]).map_err(e(path))?;
    }
    f.commit().map_err(e(path))
}

/// The rows of a CSV table of numbers after a header and `skip` leading text columns.
fn read_numbers(
    path: &Path,
    what: &'static str,
    skip: usize,
    width: usize,
) -> Result<Vec<(Vec<String>, Vec<f64>)>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(TrainError::io(path))?;
    let bad = || TrainError::NotATable { path: path.to_path_buf(), what };
    let rows: Vec<(Vec<String>, Vec<f64>)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != skip + width {
                return Err(bad());
            }
            let v = f[skip..].iter().map(|x| x.parse::<f64>()).collect::<Result<Vec<_>, _>>().map_err(|_| bad())?;
            Ok((f[..skip].iter().map(|s| s.to_string()).collect(), v))
        })
        .collect::<Result<_, _>>()?;
    if rows.is_empty() {
        return Err(bad());
    }
    Ok(rows)
}

/// The mean row (x100) of an eval.csv.
fn read_eval(path: &Path) -> Result<[f64; 6], TrainError> {
    let rows = read_numbers(path, "an evaluation table", 0, 6)?;
    let n = rows.len() as f64;
    Ok(std::array::from_fn(|j| 100.0 * rows.iter().map(|r| r.1[j]).sum::<f64>() / n))
}

/// selector -> PDMS-table row (x100), the mean over the source seeds, of a selectors.csv.
fn read_selectors(path: &Path) -> Result<BTreeMap<String, [f64; 6]>, TrainError> {
    let rows = read_numbers(path, "a selector table", 2, 6)?;
    let mut sums: BTreeMap<String, ([f64; 6], usize)> = BTreeMap::new();
    for (k, v) in rows {
        let e = sums.entry(k[1].clone()).or_insert(([0.0; 6], 0));
        for (a, x) in e.0.iter_mut().zip(&v) {
            *a += x;
        }
        e.1 += 1;
    }
    Ok(sums.into_iter().map(|(k, (s, n))| (k, s.map(|x| x / n as f64))).collect())
}

/// Column means over the source seeds of a ranker.csv or field.csv.
fn read_seed_means(path: &Path, what: &'static str, width: usize) -> Result<Vec<f64>, TrainError> {
    let rows = read_numbers(path, what, 1, width)?;
    let n = rows.len() as f64;
    Ok((0..width).map(|j| rows.iter().map(|r| r.1[j]).sum::<f64>() / n).collect())
}

/// The selectors tabulated on each run's own slate: the variant's selector first.
fn selectors(v: Variant) -> Vec<Selector> {
    if v.has_outcome_ranker() {
        vec![Selector::Arr, Selector::Imitation, Selector::Oracle, Selector::Nearest]
    } else {
        vec![Selector::Imitation, Selector::Oracle, Selector::Nearest]
    }
}

/// The test scores of a model's plans (one step, the sources of `seed`) under each of its
/// selectors, all on the one slate of K candidates per scene; ARR's outcome ranker is checked
/// against the exact values, its row (RANKER_HEADER's columns) given to `ranker`.
pub fn evaluate(
    nn: &Nn,
    model: &Model,
    test: &[Sample],
    variant: Variant,
    seed: u64,
    ranker: &mut dyn FnMut(String),
) -> Result<Vec<(Selector, Vec<PlanScore>)>, TrainError> {
    let opts = SelectOptions {
        plan: PlanOptions { steps: 1, source_mean: false, seed },
        selector: Selector::Oracle,
        batch: test.len().min(64),
        threads: 0,
        field_draws: 1,
    };
    let selection = Selection::new(nn, model, opts)?;
    let refs: Vec<&Sample> = test.iter().collect();
    let p = selection.run(nn, model, &refs, &mut |_| {})?;
    let exact = p.picks.exact.as_ref().expect("the oracle scores the slate");
    let mut out = Vec::new();
    for sel in selectors(variant) {
        let picks = match sel {
            Selector::Oracle => p.picks.clone(),
            other => selection.choose(nn, model, other, &p.candidates, &refs)?,
        };
        if let Some((choices, predicted)) = &picks.arr {
            ranker(ranker_check(exact, predicted, choices));
        }
        out.push((sel, exact.iter().zip(&picks.chosen).map(|(s, &c)| s[c]).collect()));
    }
    Ok(out)
}

/// What the outcome ranker predicts against the exact values on the test slates, and what ARR
/// does with it: pairwise concordance of γ with the exact g (pairs that differ in g), TTC and
/// EP (pairs that both pass the gate and differ), the share of scenes where ARR leaves the
/// anchor, and the exact PDMS change on those (wins, losses, mean); one CSV row.
fn ranker_check(exact: &[Vec<PlanScore>], predicted: &[Vec<Outcome>], choices: &[ArrChoice]) -> String {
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
    format!(
        "{},{:.4},{},{:.4},{},{:.4},{:.3},{:.4},{},{},{:.5}\n",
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
    )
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

fn cell(x: &[f64], digits: usize) -> String {
    if x.is_empty() {
        return "-".into();
    }
    let (m, sd) = mean_sd(x);
    // One seed has no spread to give: the mean alone, not a "± 0.0" that reads as certainty.
    if x.len() == 1 { format!("{m:.digits$}") } else { format!("{m:.digits$} ± {sd:.digits$}") }
}

/// The comparisons the paper's claims rest on: (name, a, b) for a − b paired by training seed.
fn comparisons(variants: &[Variant]) -> Vec<(String, Variant, Variant)> {
    let has = |v: Variant| variants.contains(&v);
    let mut out = Vec::new();
    for (a, b) in [
        (Variant::M1, Variant::Static),
        (Variant::M1, Variant::M0),
        (Variant::Static, Variant::M0),
        (Variant::M1e, Variant::M1),
        (Variant::M1e, Variant::Static),
        (Variant::M1e, Variant::M0),
        (Variant::M2, Variant::M1),
        (Variant::M2e, Variant::M1e),
        (Variant::M3, Variant::M2),
        (Variant::M3e, Variant::M2e),
    ] {
        if has(a) && has(b) {
            out.push((format!("{} − {}", a.name(), b.name()), a, b));
        }
    }
    out
}

impl Study<'_> {
    /// The PDMS-table row (x100) of every evaluated seed of `v`.
    fn rows(&self, v: Variant) -> Result<Vec<(u64, [f64; 6])>, TrainError> {
        (0..self.seeds)
            .filter(|&s| self.run_dir(v, s).eval().exists())
            .map(|s| Ok((s, read_eval(&self.run_dir(v, s).eval())?)))
            .collect()
    }

    /// Writes results.md and pdms.png from the runs' tables; the tables.
    fn write_results(&self) -> Result<String, TrainError> {
        let (out, variants, test) = (self.out, self.variants, self.test);
        let seeds_text = self.source_seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ");
        let mut table = format!(
            "Test set: {} ({} scenes). Mean ± sample standard deviation over training seeds 0..{}; each seed's figure is the \
             mean over source seeds {seeds_text}; one MeanFlow step, K = 8, the variant's selector (imitation; ARR for \
             m2, m2e, m3, m3e).\n\n\
             | variant | seeds | NC | DAC | TTC | Comf. | EP | PDMS |\n|---|---|---|---|---|---|---|---|\n",
            self.test_name.display(),
            test.len(),
            self.seeds - 1
        );
        let mut bars = Vec::new();
        let mut per_seed: Vec<(Variant, Vec<(u64, f64)>)> = Vec::new();
        for &v in variants {
            let rows = self.rows(v)?;
            if rows.is_empty() {
                continue;
            }
            let cols: Vec<String> = (0..6).map(|j| cell(&rows.iter().map(|r| r.1[j]).collect::<Vec<_>>(), 1)).collect();
            table += &format!("| {} | {} | {} |\n", v.name(), rows.len(), cols.join(" | "));
            let pdms: Vec<f64> = rows.iter().map(|r| r.1[5]).collect();
            let (m, sd) = mean_sd(&pdms);
            bars.push((v.name().to_owned(), m, sd));
            per_seed.push((v, rows.iter().map(|r| (r.0, r.1[5])).collect()));
        }
        for (name, m) in baselines(test)? {
            table += &format!(
                "| {name} | - | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                m[0], m[1], m[2], m[3], m[4], m[5]
            );
        }
        table += &self.differences(&per_seed)?;
        table += &self.selector_table()?;
        table += &self.field_table()?;
        table += &self.ranker_table()?;
        table += &self.post_table()?;
        table += &self.timing_table()?;
        table += "\nPDMS per training seed (mean over the source seeds):\n\n";
        for (v, p) in &per_seed {
            let list: Vec<String> = p.iter().map(|(s, x)| format!("s{s} {x:.1}")).collect();
            table += &format!("- {}: {}\n", v.name(), list.join(", "));
        }
        write_atomic(&out.join("results.md"), table.as_bytes())?;
        let png = out.join("pdms.png");
        crate::render::plot::bar_chart("test PDMS per variant (mean, sd over training seeds)", &bars)
            .save_png(&png)
            .map_err(TrainError::io(&png))?;
        Ok(table)
    }

    /// Paired differences by training seed, with their 95 % t intervals; and ARR − imitation
    /// on the same slate.
    fn differences(&self, per_seed: &[(Variant, Vec<(u64, f64)>)]) -> Result<String, TrainError> {
        let get = |v: Variant| per_seed.iter().find(|p| p.0 == v).map(|p| p.1.clone()).unwrap_or_default();
        let mut rows = String::new();
        let mut add = |name: String, d: Vec<(u64, f64)>| {
            if d.is_empty() {
                return;
            }
            let x: Vec<f64> = d.iter().map(|p| p.1).collect();
            let (m, half) = paired(&x);
            let list: Vec<String> = d.iter().map(|(s, v)| format!("s{s} {v:+.1}")).collect();
            let interval = if half.is_nan() { "-".to_owned() } else { format!("[{:+.1}, {:+.1}]", m - half, m + half) };
            rows += &format!("| {name} | {} | {m:+.2} | {interval} |\n", list.join(", "));
        };
        for (name, a, b) in comparisons(self.variants) {
            let (xa, xb) = (get(a), get(b));
            let d: Vec<(u64, f64)> =
                xa.iter().filter_map(|(s, va)| xb.iter().find(|(t, _)| t == s).map(|(_, vb)| (*s, va - vb))).collect();
            add(name, d);
        }
        for v in [Variant::M2, Variant::M2e, Variant::M3, Variant::M3e] {
            if !self.variants.contains(&v) {
                continue;
            }
            let mut d = Vec::new();
            for s in 0..self.seeds {
                let path = self.run_dir(v, s).selectors();
                if !path.exists() {
                    continue;
                }
                let t = read_selectors(&path)?;
                if let (Some(a), Some(i)) = (t.get("ARR"), t.get("imitation")) {
                    d.push((s, a[5] - i[5]));
                }
            }
            add(format!("ARR − imitation on the {} slate", v.name()), d);
        }
        if rows.is_empty() {
            return Ok(String::new());
        }
        Ok(format!(
            "\nPaired differences of PDMS by training seed (the same seed's runs; each the mean over the source seeds), their \
             mean and 95 % t interval:\n\n| comparison | per seed | mean | 95 % interval |\n|---|---|---|---|\n{rows}"
        ))
    }

    fn selector_table(&self) -> Result<String, TrainError> {
        let mut rows = String::new();
        for &v in self.variants {
            let runs: Vec<BTreeMap<String, [f64; 6]>> = (0..self.seeds)
                .map(|s| self.run_dir(v, s).selectors())
                .filter(|p| p.exists())
                .map(|p| read_selectors(&p))
                .collect::<Result<_, _>>()?;
            if runs.is_empty() {
                continue;
            }
            let col = |name: &str| cell(&runs.iter().filter_map(|r| r.get(name).map(|e| e[5])).collect::<Vec<_>>(), 1);
            rows += &format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                v.name(),
                runs.len(),
                col("imitation"),
                col("ARR"),
                col("nearest-to-expert"),
                col("oracle")
            );
        }
        Ok(format!(
            "\nSelectors on each run's own slate (the same K candidates per scene): nearest-to-expert (least ADE) and oracle \
             (the best exact PDMS) read the logged future and bound what a ranker could do. PDMS, mean ± sample sd over \
             training seeds:\n\n| slate | seeds | imitation | ARR | nearest-to-expert | oracle |\n|---|---|---|---|---|---|\n{rows}"
        ))
    }

    fn field_table(&self) -> Result<String, TrainError> {
        let mut rows = String::new();
        for &v in self.variants.iter().filter(|v| v.has_field()) {
            let runs: Vec<Vec<f64>> = (0..self.seeds)
                .map(|s| self.run_dir(v, s).field())
                .filter(|p| p.exists())
                .map(|p| read_seed_means(&p, "a field table", 6))
                .collect::<Result<_, _>>()?;
            if runs.is_empty() {
                continue;
            }
            let col = |j: usize| cell(&runs.iter().map(|r| r[j]).collect::<Vec<_>>(), 3);
            rows += &format!("| {} | {} | {} | {} | {} | {} |\n", v.name(), runs.len(), col(2), col(3), col(4), col(5));
        }
        if rows.is_empty() {
            return Ok(String::new());
        }
        Ok(format!(
            "\nThe field on the test set's labelled queries (the training pattern around every scene's skeletons and supports, \
             and the expert's poses): decoder accuracy over the 5 classes and ROC-AUC of P(c >= 1) against the exact \
             b(q, 0), with the same (EMA) weights for both: reconstructed = the EMA encoder over the scene's own labelled \
             queries, predicted = one MeanFlow step from noise. Mean ± sd over training seeds:\n\n\
             | variant | seeds | reconstructed accuracy | reconstructed AUC | predicted accuracy | predicted AUC |\n\
             |---|---|---|---|---|---|\n{rows}"
        ))
    }

    fn ranker_table(&self) -> Result<String, TrainError> {
        let mut rows = String::new();
        for &v in self.variants {
            for seed in 0..self.seeds {
                let path = self.run_dir(v, seed).ranker();
                if !path.exists() {
                    continue;
                }
                let f = read_seed_means(&path, "a ranker table", 11)?;
                let pct = |x: f64| if x.is_nan() { "-".to_owned() } else { format!("{:.1}", 100.0 * x) };
                rows += &format!(
                    "| {} | {seed} | {} ({:.0}) | {} ({:.0}) | {} ({:.0}) | {:.2} | {} | {:.0} / {:.0} | {:+.2} |\n",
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
                    100.0 * f[10]
                );
            }
        }
        if rows.is_empty() {
            return Ok(String::new());
        }
        Ok(format!(
            "\nThe outcome ranker against the exact values on the test slates (means over the source seeds): pairwise \
             concordance (%, pairs) of γ^g with the exact g = NC x DAC over pairs that differ in g, of γ^TTC and γ^EP over \
             pairs that both pass the gate and differ; candidates ARR keeps (mean, the anchor included); the share of \
             scenes where ARR leaves the anchor, how often that raised / lowered the exact PDMS, and the mean change there \
             (x100):\n\n| run | seed | g | TTC | EP | kept | moved % | better / worse | ΔPDMS when moved |\n\
             |---|---|---|---|---|---|---|---|---|\n{rows}"
        ))
    }

    /// Per post-training run, its last epoch's mean diagnostics from metrics.csv.
    fn post_table(&self) -> Result<String, TrainError> {
        let mut rows = String::new();
        for &v in self.variants.iter().filter(|v| v.post_trained()) {
            for seed in 0..self.seeds {
                let path = self.run_dir(v, seed).metrics();
                let Ok(text) = std::fs::read_to_string(&path) else { continue };
                let header: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
                let col = |n: &str| header.iter().position(|h| *h == n);
                let train: Vec<Vec<&str>> = text
                    .lines()
                    .skip(1)
                    .map(|l| l.split(',').collect::<Vec<_>>())
                    .filter(|f| f[0] == "train")
                    .collect();
                let Some(last_epoch) = train.last().map(|f| f[2].to_owned()) else { continue };
                let mean = |name: &str| -> String {
                    let Some(c) = col(name) else { return "-".into() };
                    let x: Vec<f64> =
                        train.iter().filter(|f| f[2] == last_epoch).filter_map(|f| f[c].parse().ok()).collect();
                    if x.is_empty() { "-".into() } else { format!("{:.4}", x.iter().sum::<f64>() / x.len() as f64) }
                };
                rows += &format!(
                    "| {} | {seed} | {last_epoch} | {} | {} | {} | {} | {} | {} |\n",
                    v.name(),
                    mean("clip"),
                    mean("dmu"),
                    mean("adv_mean"),
                    mean("ref_pdms"),
                    mean("explore_pdms"),
                    mean("sigma")
                );
            }
        }
        if rows.is_empty() {
            return Ok(String::new());
        }
        Ok(format!(
            "\nPost-training, the mean of each run's last epoch's logged updates (metrics.csv): the clip fraction, how far mu \
             has moved from the behaviour policy (mean |mu_theta - mu_b| on the explored xy coordinates, normalised units), \
             the mean advantage, the reference's and the explored plans' PDMS (x100) and sigma:\n\n\
             | run | seed | epoch | clip | dmu | advantage | reference PDMS | explored PDMS | sigma |\n\
             |---|---|---|---|---|---|---|---|---|\n{rows}"
        ))
    }

    fn timing_table(&self) -> Result<String, TrainError> {
        let mut rows = String::new();
        for &v in self.variants {
            let mut cells = Vec::new();
            for seed in 0..self.seeds {
                let path = self.run_dir(v, seed).timing();
                let Ok(text) = std::fs::read_to_string(&path) else { continue };
                let f: Vec<&str> = text.lines().nth(1).unwrap_or("").split(',').collect();
                if f.len() == 3 {
                    cells.push(format!("s{seed} {} s (load {}..{})", f[0], f[1], f[2]));
                }
            }
            if !cells.is_empty() {
                rows += &format!("| {} | {} |\n", v.name(), cells.join("; "));
            }
        }
        if rows.is_empty() {
            return Ok(String::new());
        }
        Ok(format!(
            "\nTraining wall time per run (this machine, with the 1-minute load average at its start and end):\n\n\
             | variant | runs |\n|---|---|\n{rows}"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_intervals_by_hand() {
        // d = 1, 2, 3: mean 2, sd 1, t(2) = 4.303: half-width 4.303 / sqrt(3) = 2.4843.
        let (m, h) = paired(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((h - 4.303 / 3f64.sqrt()).abs() < 1e-12);
        assert!(paired(&[1.0]).1.is_nan());
        assert_eq!(t975(1), 12.706);
        assert_eq!(t975(40), 1.96);
    }

    #[test]
    fn comparisons_need_both_sides() {
        let c = comparisons(&[Variant::M0, Variant::M1, Variant::M1e]);
        let names: Vec<&str> = c.iter().map(|x| x.0.as_str()).collect();
        assert_eq!(names, ["m1 − m0", "m1e − m1", "m1e − m0"]);
    }
}
