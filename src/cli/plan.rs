//! `feasibleflow plan` and `feasibleflow eval`: a trained planner's plans for a scene set (the
//! selected one per scene in the `score` format, optionally all K candidates with their scores),
//! and the same plans scored by the exact evaluator (the paper's table).

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{CliResult, Fail, GpuArgs};
use crate::eval::PlanScore;
use crate::eval::csv::{TRAJECTORY_HEADER, write_scores};
use crate::eval::slate::score_slates;
use crate::fail;
use crate::model::Model;
use crate::model::obs::Observation;
use crate::model::plan::{Candidates, OutcomePredictor, PlanOptions, Planning};
use crate::model::runtime::CHECKPOINT;
use crate::nn::Nn;
use crate::scene::Sample;
use crate::scene::model::{PLAN_STEPS, Pose};
use crate::util::AtomicFile;

/// How the plan is chosen among the K candidates.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Select {
    /// The EMA imitation ranker's best score (the paper's M0 / M_static / M1 selection).
    Imitation,
    /// The anchor-relative ranker (variant m2): the imitation pick is the anchor; among the
    /// candidates whose predicted g and TTC are both at least the anchor's, the highest
    /// predicted EP (ties by imitation score; the anchor always survives).
    Arr,
    /// The candidate with the best exact PDMS: an upper bound of what any selector gets from
    /// the slate (it reads the logged future).
    Oracle,
    /// The candidate nearest the logged expert (least ADE): what a perfect imitation ranker
    /// would pick (it reads the logged future).
    Nearest,
}

/// The planning options shared by `plan` and `eval`.
#[derive(clap::Args, Clone, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    pub gpu: GpuArgs,
    /// A run directory written by `train` (its checkpoint.safetensors) or a checkpoint file.
    #[arg(long, value_name = "RUN")]
    pub model: PathBuf,
    /// Scene set to plan (MCAP).
    #[arg(long, value_name = "FILE")]
    pub scenes: PathBuf,
    /// MeanFlow steps from t = 1 to 0 for the joint state (1: the paper's one-step inference).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub steps: u32,
    /// Start every mode from its mixture mean instead of one seeded draw.
    #[arg(long)]
    pub source_mean: bool,
    /// Seed of the sources (scene i's come from the stream (seed, i)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Selection among the K candidates.
    #[arg(long, value_enum, default_value_t = Select::Imitation)]
    pub select: Select,
    /// Scenes per GPU batch.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub batch: u32,
    /// Scoring threads for the oracle and `eval` (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Plan the scenes of a set with a trained planner.
///
/// Writes the selected plan of every scene as `scene,step,x,y,heading` (the table `score
/// --trajectories` reads); `--candidates` also writes all K candidates with their imitation
/// ranker scores and which one was selected.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub plan: PlanArgs,
    /// Selected plans (CSV), written whole or not at all.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// All candidates (CSV: scene,mode,step,x,y,heading,score,selected).
    #[arg(long, value_name = "FILE")]
    pub candidates: Option<PathBuf>,
}

/// Plan a scene set and score the plans with the exact evaluator (PDM score, NAVSIM v1.1).
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub plan: PlanArgs,
    /// Per-scene scores (CSV), written whole or not at all.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also score the field: decoder accuracy and ROC-AUC of P(c >= 1) against the exact labels
    /// of the training query pattern, reconstructed (encoder of the labelled queries) and
    /// predicted (one MeanFlow step from noise). Variants with a field only.
    #[arg(long)]
    pub field: bool,
}

/// The checkpoint of `--model` (a run directory or the file itself).
pub fn checkpoint_of(model: &Path) -> PathBuf {
    if model.is_dir() { model.join(CHECKPOINT) } else { model.to_path_buf() }
}

/// Every scene's candidates and the index selected.
pub struct Planned {
    pub samples: Vec<Sample>,
    pub candidates: Vec<Candidates>,
    pub chosen: Vec<usize>,
    /// Exact scores of every candidate, when the selection needed them.
    pub exact: Option<Vec<Vec<PlanScore>>>,
    pub seconds: f64,
}

pub fn load(a: &PlanArgs) -> Result<(Nn, Model, Vec<Sample>), Fail> {
    let ckpt = checkpoint_of(&a.model);
    if !ckpt.exists() {
        return Err(fail!("{}: no planner checkpoint there (train one with `feasibleflow train`)", ckpt.display()));
    }
    // Check the file before touching the device.
    let cfg = Model::read_config(&ckpt)?;
    if a.select == Select::Arr && !cfg.variant.has_outcome_ranker() {
        return Err(fail!(
            "--select arr: {} is variant {}, which has no outcome ranker (train with --variant m2)",
            ckpt.display(),
            cfg.variant.name()
        ));
    }
    let samples = crate::scene::io::read_all(&a.scenes).map_err(|e| fail!("{}: {e}", a.scenes.display()))?;
    if samples.is_empty() {
        return Err(fail!("{} holds no scenes", a.scenes.display()));
    }
    let nn = Nn::new(a.gpu.context()?);
    let (model, _) = Model::load(&nn, &ckpt, None)?;
    Ok((nn, model, samples))
}

/// Plans every scene and selects.
pub fn plan_all(nn: &Nn, model: &Model, samples: Vec<Sample>, a: &PlanArgs) -> Result<Planned, Fail> {
    let started = std::time::Instant::now();
    let rows = (a.batch as usize).min(samples.len());
    let planning = Planning::new(nn, model, rows)?;
    let opts = PlanOptions { steps: a.steps as usize, source_mean: a.source_mean, seed: a.seed };
    let obs: Vec<Observation> = samples.iter().map(|s| Observation::new(s, &model.cfg().obs)).collect();
    let bar = super::progress(samples.len() as u64, "plan");
    let arr =
        match a.select {
            Select::Arr => Some(OutcomePredictor::new(nn, model, rows)?.ok_or_else(|| {
                fail!("--select arr: this checkpoint has no outcome ranker (train with --variant m2)")
            })?),
            _ => None,
        };
    let mut candidates = Vec::with_capacity(samples.len());
    let mut arr_chosen = Vec::new();
    for (c, chunk) in obs.chunks(rows).enumerate() {
        let scenes: Vec<(&Observation, u64)> =
            chunk.iter().enumerate().map(|(j, o)| (o, (c * rows + j) as u64)).collect();
        let cands = planning.run(nn, model, &scenes, opts)?;
        if let Some(p) = &arr {
            arr_chosen.extend(p.select(nn, model, &cands)?.into_iter().map(|c| c.choice));
        }
        candidates.extend(cands);
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    let (chosen, exact) = match a.select {
        Select::Imitation => (candidates.iter().map(Candidates::imitation_choice).collect(), None),
        Select::Arr => (arr_chosen, None),
        Select::Nearest => {
            let ade = crate::model::action::ade;
            let pick = |c: &Candidates, s: &Sample| {
                let e = s.expert_plan();
                (0..c.plans.len()).fold(0, |b, i| if ade(&c.plans[i], &e) < ade(&c.plans[b], &e) { i } else { b })
            };
            (candidates.iter().zip(&samples).map(|(c, s)| pick(c, s)).collect(), None)
        }
        Select::Oracle => {
            let refs: Vec<&Sample> = samples.iter().collect();
            let exact = score_slates(&refs, a.threads, |i| candidates[i].plans.clone())?;
            let chosen = exact
                .iter()
                .map(|s| crate::model::arr::oracle_choice(&s.iter().map(|p| p.pdms).collect::<Vec<_>>()))
                .collect();
            (chosen, Some(exact))
        }
    };
    Ok(Planned { samples, candidates, chosen, exact, seconds: started.elapsed().as_secs_f64() })
}

fn write_rows(path: &Path, header: &str, rows: impl Iterator<Item = String>) -> Result<(), Fail> {
    let e = |e: std::io::Error| fail!("{}: {e}", path.display());
    let mut f = AtomicFile::create(path).map_err(e)?;
    writeln!(f, "{header}").map_err(e)?;
    for r in rows {
        writeln!(f, "{r}").map_err(e)?;
    }
    f.commit().map_err(e)
}

fn pose_row(scene: usize, step: usize, p: &Pose) -> String {
    format!("{scene},{step},{:.4},{:.4},{:.5}", p.x, p.y, p.heading)
}

/// Refuses an output that is a directory, lacks its folder, or is one of the inputs.
fn check_outputs<'a>(outs: impl IntoIterator<Item = &'a PathBuf>, a: &PlanArgs) -> Result<(), Fail> {
    let ckpt = checkpoint_of(&a.model);
    for out in outs {
        crate::util::output::check_file(out, &[&a.scenes, &ckpt]).map_err(|e| fail!("{e}"))?;
    }
    Ok(())
}

pub fn run(a: &Args) -> CliResult {
    check_outputs(std::iter::once(&a.out).chain(&a.candidates), &a.plan)?;
    if a.candidates.as_ref().is_some_and(|c| crate::util::output::same_file(c, &a.out) || c == &a.out) {
        return Err(fail!("--candidates and --out are the same file"));
    }
    let (nn, model, samples) = load(&a.plan)?;
    let p = plan_all(&nn, &model, samples, &a.plan)?;
    if let Some(i) = p.candidates.iter().position(|c| c.plans.iter().flatten().any(|q| !q.is_finite())) {
        return Err(fail!(
            "scene {i} ('{}'): the planner gave a non-finite plan; nothing is written",
            p.samples[i].token
        ));
    }
    write_rows(
        &a.out,
        TRAJECTORY_HEADER,
        p.chosen.iter().enumerate().flat_map(|(i, &c)| {
            let plan: [Pose; PLAN_STEPS] = p.candidates[i].plans[c];
            (0..PLAN_STEPS).map(move |k| pose_row(i, k + 1, &plan[k]))
        }),
    )?;
    if let Some(path) = &a.candidates {
        write_rows(
            path,
            "scene,mode,step,x,y,heading,score,selected",
            p.candidates.iter().enumerate().flat_map(|(i, c)| {
                let chosen = p.chosen[i];
                c.plans.iter().enumerate().flat_map(move |(m, plan)| {
                    (0..PLAN_STEPS).map(move |k| {
                        format!(
                            "{i},{m},{},{:.4},{:.4},{:.5},{:.5},{}",
                            k + 1,
                            plan[k].x,
                            plan[k].y,
                            plan[k].heading,
                            c.scores[m],
                            (m == chosen) as u8
                        )
                    })
                })
            }),
        )?;
    }
    eprintln!(
        "planned {} scenes ({} steps, K = {}) in {:.1} s; wrote {}",
        p.samples.len(),
        a.plan.steps,
        model.planner.k(),
        p.seconds,
        a.out.display()
    );
    Ok(())
}

/// Mean sub-scores (x100) of `scores`: NC, DAC, TTC, Comf, EP, PDMS.
pub fn means(scores: &[PlanScore]) -> [f64; 6] {
    let n = scores.len().max(1) as f64;
    let m = |f: fn(&PlanScore) -> f64| 100.0 * scores.iter().map(f).sum::<f64>() / n;
    [m(|s| s.nc), m(|s| s.dac), m(|s| s.ttc), m(|s| s.comfort), m(|s| s.ep), m(|s| s.pdms)]
}

pub fn eval(a: &EvalArgs) -> CliResult {
    check_outputs(&a.out, &a.plan)?;
    if a.field && crate::model::Model::read_config(&checkpoint_of(&a.plan.model))?.variant == crate::model::Variant::M0
    {
        return Err(fail!("--field: variant m0 has no field"));
    }
    let (nn, model, samples) = load(&a.plan)?;
    let p = plan_all(&nn, &model, samples, &a.plan)?;
    let refs: Vec<&Sample> = p.samples.iter().collect();
    let scores: Vec<PlanScore> = match &p.exact {
        Some(exact) => exact.iter().zip(&p.chosen).map(|(s, &c)| s[c]).collect(),
        None => score_slates(&refs, a.plan.threads, |i| vec![p.candidates[i].plans[p.chosen[i]]])?
            .into_iter()
            .map(|s| s[0])
            .collect(),
    };
    let m = means(&scores);
    println!(
        "PDM score of {} ({}, {} selection, {} step{}) on {} scenes (NAVSIM v1.1, x100)",
        checkpoint_of(&a.plan.model).display(),
        model.cfg().variant.name(),
        match a.plan.select {
            Select::Imitation => "imitation",
            Select::Arr => "ARR",
            Select::Oracle => "oracle",
            Select::Nearest => "nearest-to-expert",
        },
        a.plan.steps,
        if a.plan.steps == 1 { "" } else { "s" },
        scores.len()
    );
    println!("| {:>5} | {:>5} | {:>5} | {:>5} | {:>5} | {:>5} |", "NC", "DAC", "TTC", "Comf.", "EP", "PDMS");
    println!("|-------|-------|-------|-------|-------|-------|");
    println!("| {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} |", m[0], m[1], m[2], m[3], m[4], m[5]);
    if a.field {
        let f = crate::model::field_eval::evaluate(&nn, &model, &p.samples, a.plan.seed, a.plan.batch as usize)
            .map_err(Fail)?;
        println!(
            "Field on {} queries ({:.1} % with c >= 1): decoder accuracy / ROC-AUC of P(c >= 1) vs b(q, 0)",
            f.queries,
            100.0 * f.feasible_share
        );
        println!("| field | accuracy | AUC |");
        println!("|---|---|---|");
        println!(
            "| reconstructed (encoder of the labelled queries) | {:.3} | {:.3} |",
            f.accuracy_reconstructed, f.auc_reconstructed
        );
        println!("| predicted (one step from noise) | {:.3} | {:.3} |", f.accuracy_predicted, f.auc_predicted);
    }
    if let Some(out) = &a.out {
        let e = |e: std::io::Error| fail!("{}: {e}", out.display());
        let mut f = AtomicFile::create(out).map_err(e)?;
        write_scores(&mut f, p.samples.iter().enumerate().zip(&scores).map(|((i, s), sc)| (i, s.token.as_str(), sc)))
            .map_err(e)?;
        f.commit().map_err(e)?;
    }
    Ok(())
}
