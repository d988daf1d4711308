//! The study's tables, from the runs' small outputs alone (eval.csv, selectors.csv, field.csv,
//! ranker.csv, metrics.csv, timing.csv; no checkpoint): the component table with the baselines,
//! the paired differences with their 95 % intervals, the selector, field, outcome-ranker,
//! post-training and timing tables, and pdms.png. The baselines (log replay, constant velocity,
//! PDM-Closed) are scored on the test set once and kept in baselines.csv beside the runs.

use std::collections::BTreeMap;
use std::path::Path;

use super::error::{StudyError, write_atomic};
use super::identity::{BASELINES, Folder, Identity, PLOT, RESULTS, folder};
use super::jobs::{parse_run_name, run_name};
use super::stats::{mean_sd, paired};
use crate::eval::PlanScore;
use crate::eval::batch::{PlanSource, plan_of, score_samples};
use crate::eval::pdm_closed::Metric;
use crate::eval::scene::EvalOptions;
use crate::model::config::Variant;
use crate::scene::Sample;
use crate::train::RunDir;

/// What a table is made of: the runs of `variants` x seeds 0..seeds found under `out` with
/// their eval.csv, and what the title says of their test.
pub struct Tabulation<'a> {
    pub out: &'a Path,
    pub variants: &'a [Variant],
    pub seeds: u64,
    pub source_seeds: Vec<u64>,
    /// The test set's name in the title.
    pub test_name: String,
    pub test_scenes: usize,
    /// The baselines' rows on the test set (name, the six columns x100), when known.
    pub baselines: Option<Vec<(String, [f64; 6])>>,
}

impl<'a> Tabulation<'a> {
    /// `ablate --tabulate-only`: the tested runs of `variants` (seeds 0..seeds, or every seed
    /// found) under the ablation folder `out`, from their small outputs alone. They must agree on
    /// what they were tested on: all with an identity.toml of one training set, test set and
    /// source seeds, or all without (runs from before identities: tabulated as found), and one
    /// number of test scenes. The source seeds and the test set's name are the identities' (the
    /// seeds, without them, selectors.csv's); the baselines are baselines.csv's, when it holds
    /// those of the runs' test set.
    pub fn found(out: &'a Path, variants: &'a [Variant], seeds: Option<u64>) -> Result<Self, StudyError> {
        if !matches!(folder(out)?, Folder::Marked | Folder::Legacy) {
            return Err(StudyError::NoRuns(out.to_path_buf()));
        }
        let mut runs: Vec<(usize, u64, String)> = std::fs::read_dir(out)
            .map_err(StudyError::io(out))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let (v, seed) = parse_run_name(&name)?;
                let at = variants.iter().position(|w| *w == v)?;
                (seed < seeds.unwrap_or(u64::MAX) && e.path().join("eval.csv").is_file()).then_some((at, seed, name))
            })
            .collect();
        runs.sort();
        let Some(top) = runs.iter().map(|r| r.1).max() else { return Err(StudyError::NoRuns(out.to_path_buf())) };
        let mut seen: Vec<(String, Option<Identity>, usize)> = Vec::new();
        for (_, _, name) in &runs {
            let dir = out.join(name);
            let id = Identity::read(&dir).map_err(|why| StudyError::BadRun { run: name.clone(), why })?;
            let scenes = read_numbers(&dir.join("eval.csv"), "an evaluation table", 0, 6)?.len();
            if let Some((a, first, n)) = seen.first() {
                let why = match (first, &id) {
                    (Some(_), None) | (None, Some(_)) => {
                        Some("differ: one has an identity.toml, the other predates them".to_owned())
                    }
                    (Some(x), Some(y)) if x.train_set != y.train_set => {
                        Some("were trained on different training sets".into())
                    }
                    (Some(x), Some(y)) if x.test_set != y.test_set => Some("were tested on different test sets".into()),
                    (Some(x), Some(y)) if x.source_seeds != y.source_seeds => {
                        Some("were tested with different source seeds".into())
                    }
                    _ if *n != scenes => Some(format!("were tested on different numbers of scenes ({n} and {scenes})")),
                    _ => None,
                };
                if let Some(why) = why {
                    return Err(StudyError::Mixed { a: a.clone(), b: name.clone(), why });
                }
            }
            seen.push((name.clone(), id, scenes));
        }
        let (first, id, test_scenes) = seen.swap_remove(0);
        let (source_seeds, test_name, baselines) = match id {
            Some(id) => (id.source_seeds, id.test_name, read_baselines(out, &id.test_set)?),
            None => {
                let rows = read_numbers(&out.join(&first).join("selectors.csv"), "a selector table", 2, 6)?;
                let mut seeds: Vec<u64> = Vec::new();
                for (k, _) in rows {
                    let s = k[0].parse().map_err(|_| StudyError::NotATable {
                        path: out.join(&first).join("selectors.csv"),
                        what: "a selector table",
                    })?;
                    if !seeds.contains(&s) {
                        seeds.push(s);
                    }
                }
                (seeds, "(not recorded)".to_owned(), None)
            }
        };
        let seeds = seeds.unwrap_or(top + 1);
        Ok(Self { out, variants, seeds, source_seeds, test_name, test_scenes, baselines })
    }
}

/// The baselines on `test`: log replay, constant velocity, PDM-Closed (name, the PDMS-table
/// row x100).
pub fn baselines(test: &[Sample]) -> Result<Vec<(String, [f64; 6])>, StudyError> {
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
        rows.push((name.to_owned(), PlanScore::means(&scores)));
    }
    Ok(rows)
}

const BASELINE_HEADER: &str = "test_set,planner,nc,dac,ttc,comfort,ep,pdms";

/// Writes the baselines' rows on the test set of digest `test_set` as out/baselines.csv (every
/// figure as the shortest text that reads back to the same number).
pub fn write_baselines(out: &Path, test_set: &str, rows: &[(String, [f64; 6])]) -> Result<(), StudyError> {
    let mut text = format!("{BASELINE_HEADER}\n");
    for (name, m) in rows {
        let cols: Vec<String> = m.iter().map(|x| x.to_string()).collect();
        text += &format!("{test_set},{name},{}\n", cols.join(","));
    }
    write_atomic(&out.join(BASELINES), text.as_bytes())
}

/// out/baselines.csv's rows when it holds those of the test set of digest `test_set`.
pub fn read_baselines(out: &Path, test_set: &str) -> Result<Option<Vec<(String, [f64; 6])>>, StudyError> {
    let path = out.join(BASELINES);
    if !path.is_file() {
        return Ok(None);
    }
    let rows = read_numbers(&path, "a baseline table", 2, 6)?;
    if rows.iter().any(|(k, _)| k[0] != test_set) {
        return Ok(None);
    }
    Ok(Some(rows.into_iter().map(|(k, v)| (k[1].clone(), std::array::from_fn(|j| v[j]))).collect()))
}

/// The rows of a CSV table of numbers after a header and `skip` leading text columns.
fn read_numbers(
    path: &Path,
    what: &'static str,
    skip: usize,
    width: usize,
) -> Result<Vec<(Vec<String>, Vec<f64>)>, StudyError> {
    let text = std::fs::read_to_string(path).map_err(StudyError::io(path))?;
    let bad = || StudyError::NotATable { path: path.to_path_buf(), what };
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
fn read_eval(path: &Path) -> Result<[f64; 6], StudyError> {
    let rows = read_numbers(path, "an evaluation table", 0, 6)?;
    let n = rows.len() as f64;
    Ok(std::array::from_fn(|j| 100.0 * rows.iter().map(|r| r.1[j]).sum::<f64>() / n))
}

/// selector -> PDMS-table row (x100), the mean over the source seeds, of a selectors.csv.
fn read_selectors(path: &Path) -> Result<BTreeMap<String, [f64; 6]>, StudyError> {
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
fn read_seed_means(path: &Path, what: &'static str, width: usize) -> Result<Vec<f64>, StudyError> {
    let rows = read_numbers(path, what, 1, width)?;
    let n = rows.len() as f64;
    Ok((0..width).map(|j| rows.iter().map(|r| r.1[j]).sum::<f64>() / n).collect())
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

impl Tabulation<'_> {
    fn run_dir(&self, v: Variant, seed: u64) -> RunDir {
        RunDir::new(self.out.join(run_name(v, seed)))
    }

    /// The PDMS-table row (x100) of every evaluated seed of `v`.
    fn rows(&self, v: Variant) -> Result<Vec<(u64, [f64; 6])>, StudyError> {
        (0..self.seeds)
            .filter(|&s| self.run_dir(v, s).eval().exists())
            .map(|s| Ok((s, read_eval(&self.run_dir(v, s).eval())?)))
            .collect()
    }

    /// The tables, and the bars of pdms.png (variant, mean, sd).
    pub fn tables(&self) -> Result<(String, Vec<(String, f64, f64)>), StudyError> {
        let seeds_text = self.source_seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ");
        let no_baselines = match self.baselines {
            Some(_) => "",
            None => " No baselines: they are scored on the test set, and the folder holds no baselines.csv of it.",
        };
        let mut table = format!(
            "Test set: {} ({} scenes). Mean ± sample standard deviation over training seeds 0..{}; each seed's figure is the \
             mean over source seeds {seeds_text}; one MeanFlow step, K = 8, the variant's selector (imitation; ARR for \
             m2, m2e, m3, m3e).{no_baselines}\n\n\
             | variant | seeds | NC | DAC | TTC | Comf. | EP | PDMS |\n|---|---|---|---|---|---|---|---|\n",
            self.test_name,
            self.test_scenes,
            self.seeds - 1
        );
        let mut bars = Vec::new();
        let mut per_seed: Vec<(Variant, Vec<(u64, f64)>)> = Vec::new();
        for &v in self.variants {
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
        for (name, m) in self.baselines.iter().flatten() {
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
        Ok((table, bars))
    }

    /// Writes results.md and pdms.png from the runs' tables; the tables.
    pub fn write(&self) -> Result<String, StudyError> {
        let (table, bars) = self.tables()?;
        write_atomic(&self.out.join(RESULTS), table.as_bytes())?;
        let png = self.out.join(PLOT);
        crate::render::plot::bar_chart("test PDMS per variant (mean, sd over training seeds)", &bars)
            .save_png(&png)
            .map_err(StudyError::io(&png))?;
        Ok(table)
    }

    /// Paired differences by training seed, with their 95 % t intervals; and ARR − imitation
    /// on the same slate.
    fn differences(&self, per_seed: &[(Variant, Vec<(u64, f64)>)]) -> Result<String, StudyError> {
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

    fn selector_table(&self) -> Result<String, StudyError> {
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

    fn field_table(&self) -> Result<String, StudyError> {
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

    fn ranker_table(&self) -> Result<String, StudyError> {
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
    fn post_table(&self) -> Result<String, StudyError> {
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

    fn timing_table(&self) -> Result<String, StudyError> {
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
    fn comparisons_need_both_sides() {
        let c = comparisons(&[Variant::M0, Variant::M1, Variant::M1e]);
        let names: Vec<&str> = c.iter().map(|x| x.0.as_str()).collect();
        assert_eq!(names, ["m1 − m0", "m1e − m1", "m1e − m0"]);
    }
}
