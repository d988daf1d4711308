//! Testing one run of the study: its plans on the test set under each selector on one slate
//! (selectors.csv), the outcome ranker against the exact values (ranker.csv), the field's
//! accuracy and AUC (field.csv) and the per-scene scores of its own selector (eval.csv).

use std::io::Write;
use std::path::Path;

use super::error::{StudyError, write_atomic};
use crate::eval::PlanScore;
use crate::model::Model;
use crate::model::arr::{ArrChoice, Component, Outcome};
use crate::model::config::Variant;
use crate::model::field_eval;
use crate::model::plan::PlanOptions;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::scene::Sample;
use crate::train::RunDir;
use crate::util::AtomicFile;

/// Tests run `run` (variant `v`) on `test` with every source seed of `source_seeds`:
/// selectors.csv, ranker.csv and field.csv per seed, and eval.csv (per scene, the variant's
/// selector, mean over the source seeds) last, as the run's completion mark; the mean test PDMS.
pub fn test_run(nn: &Nn, run: &RunDir, v: Variant, test: &[Sample], source_seeds: &[u64]) -> Result<f64, StudyError> {
    let (model, _) = Model::load(nn, &run.checkpoint(), None)?;
    let n = test.len();
    let mut mean: Vec<[f64; 6]> = vec![[0.0; 6]; n];
    let (mut sel_rows, mut ranker_rows, mut field_rows) = (String::new(), String::new(), String::new());
    for &seed in source_seeds {
        let by = evaluate(nn, &model, test, v, seed, &mut |text| ranker_rows += &format!("{seed},{text}"))?;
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
                *a += x / source_seeds.len() as f64;
            }
        }
        if v.has_field() {
            let f = field_eval::evaluate(nn, &model, test, seed, 64)?;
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

pub const SELECTOR_HEADER: &str = "selector,nc,dac,ttc,comfort,ep,pdms";
pub const RANKER_HEADER: &str = "pairs_g,concordance_g,pairs_ttc,concordance_ttc,pairs_ep,concordance_ep,kept_mean,moved_share,moved_better,moved_worse,moved_delta_pdms";
pub const FIELD_HEADER: &str =
    "queries,feasible_share,accuracy_reconstructed,auc_reconstructed,accuracy_predicted,auc_predicted";

/// Per-scene means (fractions) of the variant's selector over the source seeds.
fn write_eval(path: &Path, rows: &[[f64; 6]]) -> Result<(), StudyError> {
    let e = StudyError::io;
    let mut f = AtomicFile::create(path).map_err(e(path))?;
    writeln!(f, "nc,dac,ttc,comfort,ep,pdms").map_err(e(path))?;
    for r in rows {
        writeln!(f, "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}", r[0], r[1], r[2], r[3], r[4], r[5]).map_err(e(path))?;
    }
    f.commit().map_err(e(path))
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
) -> Result<Vec<(Selector, Vec<PlanScore>)>, StudyError> {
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
