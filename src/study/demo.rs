//! The demo's planner part (`feasibleflow demo`): the shipped planner (or a given one) and a
//! small planner trained on other generated scenes, the paper's table of both on the demo's
//! generated set beside log replay, constant velocity and PDM-Closed, and the first scenes'
//! predicted fields drawn under the exact ones.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use super::error::{StudyError, write_atomic};
use crate::eval::PlanScore;
use crate::eval::batch::constant_velocity_plan;
use crate::eval::slate::score_slates_with;
use crate::feasibility::gpu::ClearanceKernel;
use crate::feasibility::labeler::Labeler;
use crate::feasibility::{NUM_CLASSES, class_of};
use crate::gpu::GpuContext;
use crate::model::config::Config;
use crate::model::plan::PlanOptions;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::model::{Model, shipped};
use crate::nn::Nn;
use crate::render::View;
use crate::render::bulk::{RenderOptions, render_set};
use crate::render::planned::{PlannedError, PlannedOptions, PlannedRenderer, render_planned};
use crate::scene::{Sample, SceneReader, SceneWriter, synth};
use crate::train::{Event, RunDir, run};
use crate::util::AtomicFile;
use crate::util::progress::progress;

/// The demo's exact part into `dir`: `scenes.mcap` (`scenes` generated scenes of `seed`),
/// `labels.csv` (the nine query poses around every expert pose, the decoder's supervision, with
/// clearance and class) and `fields/` (every scene's field as a strip of the eight plan steps).
/// The set's samples, for the planner part; `say` gets the progress lines.
pub fn exact_part(
    ctx: &GpuContext,
    dir: &Path,
    scenes: u64,
    seed: u64,
    say: &mut dyn FnMut(String),
) -> Result<Vec<Sample>, StudyError> {
    let set = dir.join("scenes.mcap");
    let meta = BTreeMap::from([
        ("generator".to_owned(), "feasibleflow demo".to_owned()),
        ("seed".to_owned(), seed.to_string()),
    ]);
    let mut w = SceneWriter::create(&set, &meta)?;
    let bar = progress(scenes, "generated");
    for i in 0..scenes {
        w.write(&synth::generate(seed, i))?;
        bar.inc(1);
    }
    w.finish()?;
    bar.finish_and_clear();
    say(format!("generated {scenes} scenes"));

    let samples: Vec<Sample> = SceneReader::open(&set)?.collect::<Result<_, _>>()?;
    let labels = Labeler::gpu(ctx).expert_neighbourhoods(&samples)?;
    let mut hist = [0usize; NUM_CLASSES];
    let path = dir.join("labels.csv");
    let mut f = AtomicFile::create(&path).map_err(StudyError::io(&path))?;
    let mut write = || -> std::io::Result<()> {
        writeln!(f, "scene,step,x,y,heading,clearance,class")?;
        for (q, d) in &labels {
            hist[class_of(*d) as usize] += 1;
            writeln!(f, "{},{},{},{},{},{:.6},{}", q.scene, q.step, q.x, q.y, q.heading, d, class_of(*d))?;
        }
        Ok(())
    };
    write().and_then(|()| f.commit()).map_err(StudyError::io(&path))?;
    say(format!("labelled {} expert-neighbourhood queries; classes 0..4: {hist:?}", labels.len()));

    let fields = dir.join("fields");
    std::fs::create_dir(&fields).map_err(StudyError::io(&fields))?;
    let bar = progress(scenes, "rendered");
    let kernel = ClearanceKernel::new(ctx);
    let stats = render_set(ctx, &kernel, SceneReader::open(&set)?, &strips(&fields), |n| bar.inc(n as u64))
        .map_err(StudyError::RenderSet)?;
    bar.finish_and_clear();
    say(format!("rendered {} field strips", stats.images));
    Ok(samples)
}

/// The demo's pictures: one strip per scene of plan steps 1..8, 256 pixels over 64 m, into `dir`.
fn strips(dir: &Path) -> RenderOptions {
    RenderOptions {
        steps: (1..=8).collect(),
        view: View::new(256, 64.0),
        lane_heading: false,
        strip: true,
        out_dir: dir.to_path_buf(),
        first_index: 0,
    }
}

/// Scenes drawn with the planner's predicted field.
pub const PLANNED_PICTURES: usize = 4;

/// The demo's planners: `given` (a run directory's checkpoint or a weights file) or else the
/// shipped one; with `small`, also a planner of that configuration trained on that many
/// generated scenes of seed + 1. Sources of `seed`.
pub struct Planners<'a> {
    pub given: Option<&'a Path>,
    pub small: Option<(&'a Config, u64)>,
    pub seed: u64,
}

/// Plans `samples` (the demo's set, generated with `p.seed`) with the planners into `dir`: the
/// shipped weights (`shipped::FILE`, when no planner is given), the small planner's run
/// (`model/`), `table.md` (returned) and the first scenes' predicted fields (`planned/`).
/// `say` gets the progress lines, `events` the small planner's training events.
pub fn planners(
    nn: &Nn,
    p: &Planners,
    samples: &[Sample],
    dir: &Path,
    say: &mut dyn FnMut(String),
    events: &mut dyn FnMut(Event),
) -> Result<String, StudyError> {
    let started = std::time::Instant::now();
    let path = match p.given {
        Some(given) => given.to_path_buf(),
        None => {
            let path = dir.join(shipped::FILE);
            write_atomic(&path, shipped::BYTES)?;
            path
        }
    };
    let (main, at) = Model::load(nn, &path, None)?;
    let c = main.cfg();
    let (v, preset, steps) = (c.variant.name(), &c.preset, at.step);
    let (main_name, source) = match p.given {
        Some(given) => {
            (format!("FeasibleFlow {v} (--model, {preset} preset, {steps} steps)"), given.display().to_string())
        }
        None => (
            format!("FeasibleFlow {v}, shipped ({preset} preset, {steps} steps)"),
            "trained on `gen --scenes 2000 --seed 1` (assets/planner/README.md)".into(),
        ),
    };
    let mut title = format!(
        "PDM score on {} generated scenes (seed {}); NAVSIM v1.1, x100. {main_name}: {source}",
        samples.len(),
        p.seed,
    );
    let mut rows: Vec<(String, Model)> = Vec::new();
    if let Some((cfg, scenes)) = p.small {
        let train_seed = p.seed.wrapping_add(1);
        let train_set: Vec<Sample> = (0..scenes).map(|i| synth::generate(train_seed, i)).collect();
        say(format!("generated {} training scenes (seed {train_seed})", train_set.len()));
        let run_dir = RunDir::new(dir.join("model"));
        run_dir.create(cfg)?;
        let summary = run(nn, &train_set, cfg, run_dir.path(), false, None, events)?;
        say(format!("trained {} steps in {:.1} s", summary.steps, summary.seconds));
        title += &format!(
            "; the small planner trained here on {scenes} other scenes (seed {train_seed}, {} preset, {} steps)",
            cfg.preset, summary.steps
        );
        let name = format!("FeasibleFlow {}, trained here ({} preset)", cfg.variant.name(), cfg.preset);
        rows.push((name, Model::load(nn, &run_dir.checkpoint(), Some(cfg))?.0));
    }
    let mut named: Vec<(&str, &Model)> = vec![(main_name.as_str(), &main)];
    named.extend(rows.iter().map(|(n, m)| (n.as_str(), m)));
    let table = table(nn, &named, samples, p.seed, &title)?;
    write_atomic(&dir.join("table.md"), table.as_bytes())?;
    say(format!("planned and scored {} scenes", samples.len()));
    let pictures = dir.join("planned");
    std::fs::create_dir(&pictures).map_err(StudyError::io(&pictures))?;
    let first = &samples[..samples.len().min(PLANNED_PICTURES)];
    let images = planned_strips(nn, &main, first, p.seed, &pictures)?;
    say(format!(
        "rendered {images} planned strips (the {} planner's predicted field under the exact one); planner part {:.1} s",
        if p.given.is_some() { "given" } else { "shipped" },
        started.elapsed().as_secs_f64()
    ));
    Ok(table)
}

/// The planners' rows (name, model) beside the baselines on `samples` (one step from the sources
/// of `seed`, each with its variant's selector), as Markdown under `title`.
pub fn table(
    nn: &Nn,
    planners: &[(&str, &Model)],
    samples: &[Sample],
    seed: u64,
    title: &str,
) -> Result<String, StudyError> {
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
pub fn planned_strips(nn: &Nn, model: &Model, samples: &[Sample], seed: u64, dir: &Path) -> Result<usize, StudyError> {
    let opts = PlannedOptions { render: strips(dir), plan: PlanOptions { steps: 1, source_mean: false, seed } };
    let mut renderer = PlannedRenderer::new(nn, model, &opts)?;
    let scenes = samples.iter().cloned().map(Ok::<Sample, PlannedError>);
    Ok(render_planned(&mut renderer, scenes, None, |_| {})?.images)
}
