//! The demo's planner part (`feasibleflow demo`): the paper's table of a planner on the demo's
//! generated set beside log replay, constant velocity and PDM-Closed, and the first scenes'
//! predicted fields drawn under the exact ones.

use std::path::Path;

use super::error::TrainError;
use crate::eval::PlanScore;
use crate::eval::batch::constant_velocity_plan;
use crate::eval::slate::score_slates_with;
use crate::model::Model;
use crate::model::plan::PlanOptions;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::render::View;
use crate::render::bulk::RenderOptions;
use crate::render::planned::{PlannedError, PlannedOptions, PlannedRenderer, render_planned};
use crate::scene::Sample;

/// The planners' rows (name, model) beside the baselines on `samples` (one step from the sources
/// of `seed`, each with its variant's selector), as Markdown under `title`.
pub fn table(
    nn: &Nn,
    planners: &[(&str, &Model)],
    samples: &[Sample],
    seed: u64,
    title: &str,
) -> Result<String, TrainError> {
    let refs: Vec<&Sample> = samples.iter().collect();
    let mut planned = Vec::with_capacity(planners.len());
    for (_, model) in planners {
        let opts = SelectOptions {
            plan: PlanOptions { steps: 1, source_mean: false, seed },
            selector: Selector::of(model.cfg().variant),
            batch: samples.len().min(64),
            threads: 0,
            field_draws: 1,
        };
        planned.push(Selection::new(nn, model, opts)?.run(nn, model, &refs, &mut |_| {})?);
    }
    // Per scene: the planners' picks, log replay, constant velocity, PDM-Closed.
    let scores = score_slates_with(&refs, 0, |i, scorer| {
        let mut plans: Vec<_> = planned.iter().map(|p| p.plan(i)).collect();
        plans.extend([refs[i].expert_plan(), constant_velocity_plan(&scorer.scene), scorer.reference.plan]);
        plans
    })?;
    let names: Vec<&str> =
        planners.iter().map(|p| p.0).chain(["log replay", "constant velocity", "PDM-Closed"]).collect();
    let rows: Vec<(&str, [f64; 6])> = names
        .iter()
        .enumerate()
        .map(|(k, n)| (*n, PlanScore::means(&scores.iter().map(|s| s[k]).collect::<Vec<_>>())))
        .collect();
    let w = rows.iter().map(|r| r.0.len()).max().unwrap_or(0).max(7);
    let mut t = format!("{title}\n\n");
    t += &format!("| {:w$} |    NC |   DAC |   TTC | Comf. |    EP |  PDMS |\n", "planner");
    t += &format!("|{}|-------|-------|-------|-------|-------|-------|\n", "-".repeat(w + 2));
    for (name, m) in rows {
        t += &format!(
            "| {name:w$} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} |\n",
            m[0], m[1], m[2], m[3], m[4], m[5]
        );
    }
    Ok(t)
}

/// Draws the predicted field under the exact one, with the candidates, as one strip per scene
/// of `samples` into `dir` (sources of `seed`); the images written.
pub fn planned_strips(nn: &Nn, model: &Model, samples: &[Sample], seed: u64, dir: &Path) -> Result<usize, TrainError> {
    let opts = PlannedOptions {
        render: RenderOptions {
            steps: (1..=8).collect(),
            view: View::new(256, 64.0),
            lane_heading: false,
            strip: true,
            out_dir: dir.to_path_buf(),
            first_index: 0,
        },
        plan: PlanOptions { steps: 1, source_mean: false, seed },
    };
    let mut renderer = PlannedRenderer::new(nn, model, &opts)?;
    let scenes = samples.iter().cloned().map(Ok::<Sample, PlannedError>);
    Ok(render_planned(&mut renderer, scenes, None, |_| {})?.images)
}
