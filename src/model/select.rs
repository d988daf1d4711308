//! Selection: a slate of K candidates per scene and the selector's pick among them, one code
//! path for `plan` and `eval`, training's validation, post-training's reference, `ablate`'s
//! selector table, `bench plan` and the planned renderer. Scene j's sources come from the
//! stream (seed, j), so neither the slate nor a pick depends on how scenes are batched.

use std::time::Instant;

use super::action::ade;
use super::arr::{ArrChoice, Outcome, arr_select, imitation_choice, oracle_choice};
use super::config::Variant;
use super::error::ModelError;
use super::obs::Observation;
use super::plan::{Candidates, OutcomePredictor, PlanOptions, Planning};
use super::runtime::Model;
use crate::eval::PlanScore;
use crate::eval::slate::score_slates;
use crate::nn::Nn;
use crate::scene::Sample;

/// How the plan is chosen among the K candidates.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selector {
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

impl Selector {
    /// The variant's own selector: ARR where it has the outcome ranker, else imitation.
    pub fn of(variant: Variant) -> Self {
        if variant.has_outcome_ranker() { Selector::Arr } else { Selector::Imitation }
    }

    /// The name tables and messages use.
    pub fn name(self) -> &'static str {
        match self {
            Selector::Imitation => "imitation",
            Selector::Arr => "ARR",
            Selector::Oracle => "oracle",
            Selector::Nearest => "nearest-to-expert",
        }
    }
}

/// Everything a selection depends on besides the model and the scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SelectOptions {
    /// Steps and sources of the slate.
    pub plan: PlanOptions,
    pub selector: Selector,
    /// Scenes per GPU batch.
    pub batch: usize,
    /// Scoring threads of the oracle (0: every core).
    pub threads: usize,
    /// Each candidate averaged over this many field sources, the action sources held
    /// (`Planning::run_averaged`; 1: the paper's inference).
    pub field_draws: usize,
}

impl SelectOptions {
    /// One step from seeded sources, the variant's selector, in batches of `batch` scenes.
    pub fn of(variant: Variant, seed: u64, batch: usize) -> Self {
        Self {
            plan: PlanOptions { steps: 1, source_mean: false, seed },
            selector: Selector::of(variant),
            batch,
            threads: 0,
            field_draws: 1,
        }
    }
}

/// The picks of a slate.
#[derive(Clone, Debug, Default)]
pub struct Picks {
    /// The selected candidate of every scene.
    pub chosen: Vec<usize>,
    /// Exact scores of every candidate, when the selector needed them (oracle).
    pub exact: Option<Vec<Vec<PlanScore>>>,
    /// ARR's choices and the outcome ranker's predictions, when the selector is ARR.
    pub arr: Option<(Vec<ArrChoice>, Vec<Vec<Outcome>>)>,
}

/// Every scene's candidates and picks.
pub struct Planned {
    pub candidates: Vec<Candidates>,
    pub picks: Picks,
}

impl Planned {
    /// The selected plan of scene i.
    pub fn plan(&self, i: usize) -> [crate::scene::sample::Pose; crate::scene::sample::PLAN_STEPS] {
        self.candidates[i].plans[self.picks.chosen[i]]
    }

    /// The first scene with a non-finite candidate, if any.
    pub fn non_finite(&self) -> Option<usize> {
        self.candidates.iter().position(|c| c.plans.iter().flatten().any(|q| !q.is_finite()))
    }

    /// The exact score of every scene's selected plan (`samples`: the planned scenes), from the
    /// oracle's scores where it scored every candidate, else scored on `threads` workers.
    pub fn scores(
        &self,
        samples: &[&crate::scene::Sample],
        threads: usize,
    ) -> Result<Vec<crate::eval::PlanScore>, crate::eval::scene::SceneError> {
        Ok(match &self.picks.exact {
            Some(exact) => exact.iter().zip(&self.picks.chosen).map(|(s, &c)| s[c]).collect(),
            None => crate::eval::slate::score_slates(samples, threads, |i| vec![self.plan(i)])?
                .into_iter()
                .map(|s| s[0])
                .collect(),
        })
    }
}

/// The tapes a selection runs, compiled once for batches of `opts.batch` scenes: the planning
/// tape and, for a model with the outcome ranker, the outcome predictor.
pub struct Selection {
    planning: Planning,
    outcomes: Option<OutcomePredictor>,
    pub opts: SelectOptions,
}

impl Selection {
    /// Refuses ARR for a model without the outcome ranker.
    pub fn new(nn: &Nn, model: &Model, opts: SelectOptions) -> Result<Self, ModelError> {
        let outcomes = OutcomePredictor::new(nn, model, opts.batch)?;
        if opts.selector == Selector::Arr && outcomes.is_none() {
            return Err(ModelError::NoOutcomeRanker {
                what: "ARR selection".into(),
                variant: model.cfg().variant.name(),
            });
        }
        Ok(Self { planning: Planning::new(nn, model, opts.batch)?, outcomes, opts })
    }

    pub fn planning(&self) -> &Planning {
        &self.planning
    }

    /// The outcome predictor (None without the outcome ranker).
    pub fn outcomes(&self) -> Option<&OutcomePredictor> {
        self.outcomes.as_ref()
    }

    /// The slate of `scenes` (observation, index of its source stream) under `plan`, in
    /// batches; `on_batch` hears each batch's size.
    pub fn slate(
        &self,
        nn: &Nn,
        model: &Model,
        scenes: &[(&Observation, u64)],
        plan: PlanOptions,
        on_batch: &mut dyn FnMut(usize),
    ) -> Result<Vec<Candidates>, ModelError> {
        let mut out = Vec::with_capacity(scenes.len());
        for chunk in scenes.chunks(self.planning.rows()) {
            out.extend(self.planning.run_averaged(nn, model, chunk, plan, self.opts.field_draws)?);
            on_batch(chunk.len());
        }
        Ok(out)
    }

    /// `selector`'s pick on every scene of `slate`; `samples` are the slate's scenes (the
    /// oracle and the nearest candidate read their logged future).
    pub fn choose(
        &self,
        nn: &Nn,
        model: &Model,
        selector: Selector,
        slate: &[Candidates],
        samples: &[&Sample],
    ) -> Result<Picks, ModelError> {
        Ok(match selector {
            Selector::Imitation => {
                Picks { chosen: slate.iter().map(|c| imitation_choice(&c.scores)).collect(), ..Default::default() }
            }
            Selector::Arr => {
                let p = self.outcomes.as_ref().ok_or_else(|| ModelError::NoOutcomeRanker {
                    what: "ARR selection".into(),
                    variant: model.cfg().variant.name(),
                })?;
                let tails = p.tails(nn, model, slate)?;
                let predicted = p.predict(nn, model, slate, &tails)?;
                let choices: Vec<ArrChoice> =
                    slate.iter().zip(&predicted).map(|(c, o)| arr_select(&c.scores, o)).collect();
                Picks {
                    chosen: choices.iter().map(|a| a.choice).collect(),
                    arr: Some((choices, predicted)),
                    exact: None,
                }
            }
            Selector::Nearest => {
                let pick = |c: &Candidates, s: &Sample| {
                    let e = s.expert_plan();
                    (0..c.plans.len()).fold(0, |b, i| if ade(&c.plans[i], &e) < ade(&c.plans[b], &e) { i } else { b })
                };
                Picks { chosen: slate.iter().zip(samples).map(|(c, s)| pick(c, s)).collect(), ..Default::default() }
            }
            Selector::Oracle => {
                let exact = score_slates(samples, self.opts.threads, |i| slate[i].plans.clone())?;
                let chosen =
                    exact.iter().map(|s| oracle_choice(&s.iter().map(|p| p.pdms).collect::<Vec<_>>())).collect();
                Picks { chosen, exact: Some(exact), arr: None }
            }
        })
    }

    /// The slate of `samples` (scene i's sources from the stream (seed, i)) and the options'
    /// selector's picks.
    pub fn run(
        &self,
        nn: &Nn,
        model: &Model,
        samples: &[&Sample],
        on_batch: &mut dyn FnMut(usize),
    ) -> Result<Planned, ModelError> {
        let obs: Vec<Observation> = samples.iter().map(|s| Observation::new(s, &model.cfg().obs)).collect();
        let scenes: Vec<(&Observation, u64)> = obs.iter().zip(0u64..).collect();
        let candidates = self.slate(nn, model, &scenes, self.opts.plan, on_batch)?;
        let picks = self.choose(nn, model, self.opts.selector, &candidates, samples)?;
        Ok(Planned { candidates, picks })
    }

    /// Seconds of one selection of the first `opts.batch` scenes of `obs` (median of `reps`
    /// after one warm-up round: pipelines, buffers): what `bench plan` reports as scenes/s.
    /// The imitation and ARR selectors only (the others read the logged future).
    pub fn time(&self, nn: &Nn, model: &Model, obs: &[Observation], reps: usize) -> Result<f64, ModelError> {
        let scenes: Vec<(&Observation, u64)> = obs.iter().take(self.opts.batch).zip(0u64..).collect();
        let mut times = Vec::with_capacity(reps);
        for rep in 0..=reps {
            let t = Instant::now();
            let c = self.slate(nn, model, &scenes, PlanOptions::default(), &mut |_| {})?;
            let picked: usize = self.choose(nn, model, self.opts.selector, &c, &[])?.chosen.iter().sum();
            std::hint::black_box(picked);
            if rep > 0 {
                times.push(t.elapsed().as_secs_f64());
            }
        }
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    }
}
