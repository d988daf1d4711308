//! `feasibleflow plan` and `feasibleflow eval`: a trained planner's plans for a scene set (the
//! selected one per scene in the `score` format, optionally all K candidates with their scores),
//! and the same plans scored by the exact evaluator (the paper's table).

use std::path::{Path, PathBuf};

use super::{CliResult, ExecutorArgs, Fail, GpuArgs};
use crate::eval::csv::{write_candidates, write_plans, write_scores};
use crate::eval::table::pdms_table;
use crate::fail;
use crate::model::Model;
use crate::model::plan::PlanOptions;
use crate::model::select::{Planned, SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::scene::Sample;
use crate::train::RunDir;
use crate::util::AtomicFile;

/// The planning options shared by `plan` and `eval`.
#[derive(clap::Args, Clone, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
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
    /// Selection among the K candidates [default: the variant's own: arr for m2, m2e, m3 and
    /// m3e (their outcome ranker), imitation for the others].
    #[arg(long, value_enum)]
    pub select: Option<Selector>,
    /// Average each candidate over this many field sources F_1, the action sources held (a
    /// study of how much the one-step action reads the field's noise; 1: the paper's inference).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub field_draws: u32,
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
    /// Also measure the cross term on this many training batches of the scenes (joint
    /// variants): its weight in the action's MeanFlow target against V_A and against the JVP.
    #[arg(long, value_name = "BATCHES")]
    pub cross_term: Option<usize>,
    /// Also probe the joint transport on this many training batches (1-64) of the scenes: the
    /// action's shortcut through F_0, the one-step map's field sensitivity, gradient norms per loss.
    #[arg(long, value_name = "BATCHES", value_parser = clap::value_parser!(u64).range(1..=64))]
    pub probe: Option<u64>,
}

pub fn load(a: &PlanArgs) -> Result<(Nn, Model, Vec<Sample>), Fail> {
    // Check the file before touching the device.
    let (ckpt, cfg) = RunDir::planner(&a.model)?;
    if a.select == Some(Selector::Arr) && !cfg.variant.has_outcome_ranker() {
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
    let nn = a.exec.engine(a.gpu.context()?)?;
    let (model, _) = Model::load(&nn, &ckpt, None)?;
    Ok((nn, model, samples))
}

impl PlanArgs {
    /// The selector: `--select`, else the variant's own.
    pub fn selector(&self, model: &Model) -> Selector {
        self.select.unwrap_or(Selector::of(model.cfg().variant))
    }

    /// The selection these options ask for, on `scenes` scenes.
    fn select_options(&self, model: &Model, scenes: usize) -> SelectOptions {
        SelectOptions {
            plan: PlanOptions { steps: self.steps as usize, source_mean: self.source_mean, seed: self.seed },
            selector: self.selector(model),
            batch: (self.batch as usize).min(scenes),
            threads: self.threads,
            field_draws: self.field_draws as usize,
        }
    }
}

/// Plans every scene and selects, with a progress bar; the seconds it took.
fn plan_all(nn: &Nn, model: &Model, samples: &[Sample], a: &PlanArgs) -> Result<(Planned, f64), Fail> {
    let started = std::time::Instant::now();
    let selection = Selection::new(nn, model, a.select_options(model, samples.len()))?;
    let bar = super::progress(samples.len() as u64, "plan");
    let refs: Vec<&Sample> = samples.iter().collect();
    let p = selection.run(nn, model, &refs, &mut |n| bar.inc(n as u64))?;
    bar.finish_and_clear();
    Ok((p, started.elapsed().as_secs_f64()))
}

/// Writes `path` whole or not at all with `write`.
fn write_file(path: &Path, write: impl FnOnce(&mut AtomicFile) -> std::io::Result<()>) -> Result<(), Fail> {
    crate::util::atomic::write_with(path, write).map_err(|e| fail!("{}: {e}", path.display()))
}

/// Refuses an output that is a directory, lacks its folder, or is one of the inputs.
fn check_outputs<'a>(outs: impl IntoIterator<Item = &'a PathBuf>, a: &PlanArgs) -> Result<(), Fail> {
    let ckpt = RunDir::checkpoint_of(&a.model);
    for out in outs {
        crate::util::output::check_file(out, &[&a.scenes, &ckpt]).map_err(|e| fail!("{e}"))?;
        RunDir::refuse_own_file(out)?;
    }
    Ok(())
}

pub fn run(a: &Args) -> CliResult {
    check_outputs(std::iter::once(&a.out).chain(&a.candidates), &a.plan)?;
    if a.candidates.as_ref().is_some_and(|c| crate::util::output::same_file(c, &a.out) || c == &a.out) {
        return Err(fail!("--candidates and --out are the same file"));
    }
    let (nn, model, samples) = load(&a.plan)?;
    let (p, seconds) = plan_all(&nn, &model, &samples, &a.plan)?;
    if let Some(i) = p.non_finite() {
        return Err(fail!(
            "scene {i} ('{}'): the planner gave a non-finite plan; nothing is written",
            samples[i].token
        ));
    }
    write_file(&a.out, |f| write_plans(f, (0..samples.len()).map(|i| p.plan(i))))?;
    if let Some(path) = &a.candidates {
        let slates = p.candidates.iter().zip(&p.picks.chosen).map(|(c, &k)| (&c.plans[..], &c.scores[..], k));
        write_file(path, |f| write_candidates(f, slates))?;
    }
    eprintln!(
        "planned {} ({} step{}, K = {}, {} selection) in {:.1} s; wrote {}",
        crate::util::count(samples.len(), "scene", "scenes"),
        a.plan.steps,
        if a.plan.steps == 1 { "" } else { "s" },
        model.planner.k(),
        a.plan.selector(&model).name(),
        seconds,
        a.out.display()
    );
    Ok(())
}

pub fn eval(a: &EvalArgs) -> CliResult {
    if a.cross_term == Some(0) {
        return Err(fail!("--cross-term 0: measure at least 1 batch"));
    }
    check_outputs(&a.out, &a.plan)?;
    if a.field && RunDir::planner(&a.plan.model)?.1.variant == crate::model::Variant::M0 {
        return Err(fail!("--field: variant m0 has no field"));
    }
    let (nn, model, samples) = load(&a.plan)?;
    let (p, _) = plan_all(&nn, &model, &samples, &a.plan)?;
    let refs: Vec<&Sample> = samples.iter().collect();
    let scores = p.scores(&refs, a.plan.threads)?;
    // --out first: a closed or full stdout must not cost the table.
    if let Some(out) = &a.out {
        let rows = samples.iter().enumerate().zip(&scores).map(|((i, s), sc)| (i, s.token.as_str(), sc));
        write_file(out, |f| write_scores(f, rows))?;
    }
    crate::outln!(
        "PDM score of {} ({}, {} selection, {} step{}) on {} (NAVSIM v1.1, x100)",
        RunDir::checkpoint_of(&a.plan.model).display(),
        model.cfg().variant.name(),
        a.plan.selector(&model).name(),
        a.plan.steps,
        if a.plan.steps == 1 { "" } else { "s" },
        crate::util::count(scores.len(), "scene", "scenes")
    );
    crate::out!("{}", pdms_table(&scores));
    if a.field {
        crate::out!(
            "{}",
            crate::model::field_eval::evaluate(&nn, &model, &samples, a.plan.seed, a.plan.batch as usize)?
        );
    }
    for line in crate::train::probe::diagnostics(&nn, &a.plan.model, &samples, a.cross_term, a.probe)? {
        crate::outln!("{line}");
    }
    Ok(())
}
