//! Supervised training of the planner: the objective lambda_A L_A + lambda_F L_F + lambda_C L_codec
//! + lambda_S L_sem + lambda_R L_anchor with AdamW (warm-up, then cosine), one command buffer per
//! step; per epoch the field queries are redrawn and labelled and the ranker's candidates are
//! regenerated; a validation PDMS on held-out training scenes, metrics.csv, a loss-curve PNG and
//! an atomic checkpoint close every epoch. A run resumes exactly from its last checkpoint
//! (everything random is a stream of (seed, epoch or step)).

pub mod data;
pub mod metrics;
pub mod pareto;
pub mod post;

use std::path::{Path, PathBuf};
use std::time::Instant;

use data::{CandidateCache, Item, QueryCache, salt};

use crate::eval::slate::score_slates;
use crate::feasibility::labeler::Labeler;
use crate::model::action::ACTION_DIM;
use crate::model::arr::{Outcome, RankInputs};
use crate::model::config::Config;
use crate::model::net::{TrainVars, groups};
use crate::model::obs::{Observation, sem_points};
use crate::model::plan::{OutcomePredictor, PlanOptions, Planning, write_context};
use crate::model::runtime::{CHECKPOINT, Model, Progress};
use crate::nn::tape::gpu::GpuTape;
use crate::nn::{AdamWConfig, GroupSetting, Nn, NnError, OptimConfig, Trainer, lr_schedule};
use crate::scene::Sample;
use crate::scene::model::PLAN_STEPS;
use crate::util::Rng;

/// Why a run from before the generator EMA cannot go on.
pub const FORMAT_1_RESUME: &str =
    "trained before the generator EMA (planner checkpoint format 1): it still plans, but cannot be resumed; start a new run";

/// What the caller hears about while training runs.
pub enum Event<'a> {
    /// Before the first step: the plan of the run.
    Start { train: usize, val: usize, steps_per_epoch: u64, total_steps: u64, first_step: u64 },
    /// Work between steps (labelling, candidates, validation).
    Phase(&'a str),
    /// Every `log_every` steps: mean losses since the last report.
    Step { step: u64, total: u64, losses: &'a [(String, f32)], steps_per_s: f64 },
    /// After an epoch's validation.
    Epoch { epoch: u64, validation: &'a Validation },
}

/// Mean exact scores of the selected plans on the validation scenes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Validation {
    pub scenes: usize,
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub ep: f64,
    pub pdms: f64,
}

pub struct Summary {
    pub steps: u64,
    pub seconds: f64,
    pub last: Validation,
}

/// The run directory's files.
pub fn checkpoint_path(out: &Path) -> PathBuf {
    out.join(CHECKPOINT)
}

/// Training scenes held out for validation: the last `n` of the set (at most a fifth of it).
pub fn split(samples: &[Sample], val_scenes: usize) -> (&[Sample], &[Sample]) {
    let n = val_scenes.min(samples.len() / 5);
    samples.split_at(samples.len() - n)
}

fn optim(cfg: &Config) -> OptimConfig {
    let t = &cfg.train;
    let mut o = OptimConfig::new(AdamWConfig { weight_decay: t.weight_decay, clip: t.clip, ..Default::default() })
        .with_ema_warmup(t.ema_warmup);
    let ema = |d: f32| GroupSetting { ema_decay: d, ..Default::default() };
    o = o.group(groups::RANKER, ema(t.ema_ranker));
    o = o.group(groups::CONTEXT, ema(t.ema_generator));
    o = o.group(groups::ACTION, ema(t.ema_generator));
    if cfg.variant.has_field() {
        o = o.group(groups::ENCODER, ema(t.ema_encoder));
        o = o.group(groups::DECODER, ema(t.ema_generator));
        o = o.group(groups::FIELD, ema(t.ema_generator));
    }
    // The exploration scale belongs to post-training; supervised training leaves it at sigma0.
    if cfg.variant.has_outcome_ranker() {
        o = o.group(groups::SCALE, GroupSetting { trainable: false, ..Default::default() });
    }
    o
}

fn logit_normal(rng: &mut Rng, mean: f64, std: f64) -> f64 {
    1.0 / (1.0 + (-(mean + std * rng.normal())).exp())
}

/// The host side of one training step: every input of the training tape for `batch`.
struct StepInputs<'a> {
    cfg: &'a Config,
    model: &'a Model,
    samples: &'a [Sample],
    items: &'a [Item],
    queries: &'a [QueryCache],
    cands: &'a [CandidateCache],
}

impl StepInputs<'_> {
    fn write(&self, nn: &Nn, g: &GpuTape, v: &TrainVars, batch: &[usize], rng: &mut Rng) -> Result<(), NnError> {
        let (cfg, tr) = (self.cfg, &self.cfg.train);
        let (b, k) = (batch.len(), self.cfg.model.modes);
        let obs: Vec<&Observation> = batch.iter().map(|&i| &self.items[i].obs).collect();
        write_context(nn, g, &v.ctx, &obs, b)?;
        let p = tr.sem_points;
        let (mut sp, mut sl) = (Vec::with_capacity(b * p * 2), Vec::with_capacity(b * p));
        for &i in batch {
            let (f, l) = sem_points(&self.samples[i], &self.items[i].region, p, rng);
            sp.extend(f);
            sl.extend(l);
        }
        g.write(nn, v.sem_points, &sp)?;
        g.write(nn, v.sem_labels, &sl)?;
        g.write(nn, v.sem_weights, &vec![1.0 / (b * p) as f32; b * p])?;
        let (mut ts, mut hs) = (Vec::with_capacity(b), Vec::with_capacity(b));
        for _ in 0..b {
            let (x, y) = (logit_normal(rng, tr.time_mean, tr.time_std), logit_normal(rng, tr.time_mean, tr.time_std));
            let (t, r) = if rng.chance(tr.boundary_share) {
                (1.0, 0.0)
            } else {
                let t = x.max(y);
                (t, if rng.chance(tr.r_neq_t) { x.min(y) } else { t })
            };
            ts.push(t as f32);
            hs.push((t - r) as f32);
        }
        g.write(nn, v.t, &ts)?;
        g.write(nn, v.h, &hs)?;
        g.write(nn, v.ones, &vec![1.0; b])?;
        let (mut a0, mut a1, mut mode) = (Vec::new(), Vec::new(), vec![0f32; b * k]);
        for (r, &i) in batch.iter().enumerate() {
            let it = &self.items[i];
            a0.extend(it.action.iter().map(|&x| x as f32));
            a1.extend(self.model.gmm.sample(it.mode, rng).iter().map(|&x| x as f32));
            mode[r * k + it.mode] = 1.0;
        }
        g.write(nn, v.action, &a0)?;
        g.write(nn, v.source, &a1)?;
        g.write(nn, v.mode, &mode)?;
        if let Some(eq) = v.enc_queries {
            let cat = |f: &dyn Fn(&QueryCache) -> &Vec<f32>| -> Vec<f32> {
                batch.iter().flat_map(|&i| f(&self.queries[i]).iter().copied()).collect()
            };
            g.write(nn, eq, &cat(&|q| &q.encoder))?;
            g.write(nn, v.enc_mask.expect("with the queries"), &cat(&|q| &q.encoder_mask))?;
            g.write(nn, v.dec_queries.expect("with the queries"), &cat(&|q| &q.decoder))?;
            let labels = cat(&|q| &q.decoder_labels);
            g.write(nn, v.dec_weights.expect("with the queries"), &vec![1.0 / labels.len() as f32; labels.len()])?;
            g.write(nn, v.dec_labels.expect("with the queries"), &labels)?;
            let fd = PLAN_STEPS * cfg.model.field;
            let noise: Vec<f32> = (0..b * fd).map(|_| rng.normal_f32()).collect();
            g.write(nn, v.field_noise.expect("with the queries"), &noise)?;
        }
        let (mut ca, mut cm, mut cl) = (Vec::new(), vec![0f32; b * k * k], vec![0f32; b * k]);
        for (r, &i) in batch.iter().enumerate() {
            let c = &self.cands[i];
            for (m, a) in c.actions.iter().enumerate() {
                ca.extend(a.iter().map(|&x| x as f32));
                cm[(r * k + m) * k + m] = 1.0;
            }
            cl[r * k + c.best] = 1.0;
        }
        debug_assert_eq!(ca.len(), b * k * ACTION_DIM);
        g.write(nn, v.candidates, &ca)?;
        g.write(nn, v.candidate_modes, &cm)?;
        g.write(nn, v.candidate_labels, &cl)?;
        if let Some(tv) = v.candidate_tails {
            let tails: Vec<f32> = batch.iter().flat_map(|&i| self.cands[i].tails.iter().flatten().copied()).collect();
            g.write(nn, tv, &tails)?;
        }
        if let Some(r) = &v.rank {
            let labels: Vec<Outcome> = batch.iter().flat_map(|&i| self.cands[i].outcomes.iter().copied()).collect();
            let [lg, lt, le] = RankInputs::values(&labels);
            g.write(nn, r.g, &lg)?;
            g.write(nn, r.ttc, &lt)?;
            g.write(nn, r.ep, &le)?;
        }
        Ok(())
    }
}

/// Plans the validation scenes (one step; the variant's selection: ARR with `arr`, else
/// imitation) and scores the picks.
pub fn validate(
    nn: &Nn,
    model: &Model,
    planning: &Planning,
    arr: Option<&OutcomePredictor>,
    samples: &[Sample],
    items: &[Item],
    seed: u64,
) -> Result<Validation, String> {
    if samples.is_empty() {
        return Ok(Validation::default());
    }
    let mut plans = Vec::with_capacity(samples.len());
    let opts = PlanOptions { steps: 1, source_mean: false, seed: seed ^ salt::VALIDATION };
    for (c, chunk) in items.chunks(planning.rows()).enumerate() {
        let scenes: Vec<(&Observation, u64)> =
            chunk.iter().enumerate().map(|(j, it)| (&it.obs, (c * planning.rows() + j) as u64)).collect();
        let cands = planning.run(nn, model, &scenes, opts).map_err(|e| e.to_string())?;
        match arr {
            Some(p) => {
                let choices = p.select(nn, model, &cands).map_err(|e| e.to_string())?;
                plans.extend(cands.iter().zip(choices).map(|(c, a)| c.plans[a.choice]));
            }
            None => plans.extend(cands.iter().map(|c| c.plans[c.imitation_choice()])),
        }
    }
    let refs: Vec<&Sample> = samples.iter().collect();
    let scores: Vec<crate::eval::PlanScore> =
        score_slates(&refs, 0, |i| vec![plans[i]]).map_err(|e| e.to_string())?.into_iter().map(|s| s[0]).collect();
    let n = scores.len() as f64;
    let mean = |f: &dyn Fn(&crate::eval::PlanScore) -> f64| 100.0 * scores.iter().map(f).sum::<f64>() / n;
    Ok(Validation {
        scenes: scores.len(),
        nc: mean(&|s| s.nc),
        dac: mean(&|s| s.dac),
        ttc: mean(&|s| s.ttc),
        comfort: mean(&|s| s.comfort),
        ep: mean(&|s| s.ep),
        pdms: mean(&|s| s.pdms),
    })
}

/// Trains on `samples` into `out` (created by the caller), or resumes the run there; with
/// `stop_after = Some(e)` it stops after epoch e (a later `resume` goes on as if it had not).
pub fn run(
    nn: &Nn,
    samples: &[Sample],
    cfg: &Config,
    out: &Path,
    resume: bool,
    stop_after: Option<u64>,
    events: &mut dyn FnMut(Event),
) -> Result<Summary, String> {
    let started = Instant::now();
    if let Some(src) = cfg.variant.post_source() {
        return Err(format!(
            "variant {} is {} post-trained: train --variant {}, then `feasibleflow posttrain --model RUN`",
            cfg.variant.name(),
            src.name(),
            src.name()
        ));
    }
    let (train_set, val_set) = split(samples, cfg.train.val_scenes);
    let b = cfg.train.batch;
    if train_set.len() < b.max(cfg.model.modes) {
        return Err(format!(
            "{} training scenes (after holding out {} for validation); need at least the batch ({b}) and the modes ({})",
            train_set.len(),
            val_set.len(),
            cfg.model.modes
        ));
    }
    let ckpt = checkpoint_path(out);
    let (model, progress) = if resume {
        if Model::format_of(&ckpt).map_err(|e| e.to_string())? == 1 {
            return Err(format!("{}: {FORMAT_1_RESUME}", ckpt.display()));
        }
        Model::load(nn, &ckpt, Some(cfg)).map_err(|e| e.to_string())?
    } else {
        let (norm, gmm) = data::fit_source(train_set, cfg)?;
        // Rounded to the checkpoint's f32 now, so a resumed run sees the very same numbers.
        let [m, s, w] = gmm.to_flat();
        let gmm =
            crate::model::gmm::Gmm::from_flat(gmm.k, gmm.dim, &m, &s, &w).ok_or("the action mixture is not finite")?;
        let norm = crate::model::action::ActionNorm::from_flat(&norm.to_flat())
            .ok_or("the action normalisation is not finite")?;
        (Model::new(nn, cfg, gmm, norm).map_err(|e| e.to_string())?, Progress::default())
    };
    let steps_per_epoch = (train_set.len() / b) as u64;
    let total = steps_per_epoch * cfg.train.epochs as u64;
    if progress.step % steps_per_epoch != 0 || progress.step > total {
        return Err(format!("the checkpoint is at step {}, not at an epoch boundary of this run", progress.step));
    }
    let warmup = (cfg.train.warmup_epochs * steps_per_epoch as f64).round() as u64;
    let items = data::prepare(train_set, cfg, &model.norm, &model.gmm);
    let val_items = data::prepare(val_set, cfg, &model.norm, &model.gmm);
    let (tape, vars) = model.planner.training_tape(b, true);
    let tape = tape.finish().map_err(|e| e.to_string())?;
    let history = cfg.train.log_every.max(1) * 2;
    let mut trainer = Trainer::new(nn, &tape, &model.store, optim(cfg), history).map_err(|e| e.to_string())?;
    trainer.step = progress.step;
    let planning = Planning::new(nn, &model, b).map_err(|e| e.to_string())?;
    let outcomes = OutcomePredictor::new(nn, &model, b).map_err(|e| e.to_string())?;
    let mut labeler = Labeler::gpu(&nn.ctx);
    let mut log = metrics::Log::open(out, resume, tape.losses().iter().map(|l| l.name.clone()).collect())?;
    events(Event::Start {
        train: train_set.len(),
        val: val_set.len(),
        steps_per_epoch,
        total_steps: total,
        first_step: progress.step,
    });
    let train_refs: Vec<&Sample> = train_set.iter().collect();
    let item_refs: Vec<&Item> = items.iter().collect();
    let indices: Vec<u64> = (0..items.len() as u64).collect();
    let mut last = Validation::default();
    let lambdas: Vec<f32> = tape.losses().iter().map(|l| l.weight).collect();
    let end = stop_after.map_or(cfg.train.epochs as u64, |e| e.min(cfg.train.epochs as u64));
    for epoch in progress.step / steps_per_epoch..end {
        events(Event::Phase("labelling field queries"));
        let queries = if cfg.variant.has_field() {
            data::epoch_queries(&mut labeler, &train_refs, &item_refs, &indices, &model.norm, &model.gmm, cfg, epoch)
                .map_err(|e| e.to_string())?
        } else {
            Vec::new()
        };
        events(Event::Phase("generating candidates"));
        let cands = data::epoch_candidates(
            nn,
            &model,
            &planning,
            outcomes.as_ref(),
            &train_refs,
            &item_refs,
            &indices,
            cfg.seed ^ salt::CANDIDATES ^ (epoch << 24),
        )?;
        let mut order: Vec<usize> = (0..items.len()).collect();
        let mut orng = Rng::stream(cfg.seed ^ salt::ORDER, epoch);
        for i in (1..order.len()).rev() {
            order.swap(i, orng.below(i + 1));
        }
        let inputs =
            StepInputs { cfg, model: &model, samples: train_set, items: &items, queries: &queries, cands: &cands };
        let mut since = (trainer.step, Instant::now());
        for s in 0..steps_per_epoch as usize {
            let batch = &order[s * b..(s + 1) * b];
            let mut rng = Rng::stream(cfg.seed ^ salt::STEP, trainer.step);
            inputs.write(nn, &trainer.tape, &vars, batch, &mut rng).map_err(|e| e.to_string())?;
            let lr = lr_schedule(trainer.step, warmup, total, cfg.train.lr, cfg.train.lr * cfg.train.lr_floor) as f32;
            trainer.submit(nn, lr);
            let step = trainer.step;
            if step % cfg.train.log_every as u64 == 0 || step % steps_per_epoch == 0 {
                let rows = trainer.read_losses(nn).map_err(|e| stopped(e, &ckpt))?;
                let recent: Vec<&(u64, Vec<f32>)> = rows.iter().filter(|r| r.0 > since.0).collect();
                let n = recent.len().max(1) as f32;
                // Reported per loss (unweighted); the total is the weighted sum.
                let mut means: Vec<(String, f32)> = tape
                    .losses()
                    .iter()
                    .enumerate()
                    .map(|(i, l)| (l.name.clone(), recent.iter().map(|r| r.1[i]).sum::<f32>() / n))
                    .collect();
                let total_loss: f32 = means.iter().zip(&lambdas).map(|(m, w)| m.1 * w).sum();
                means.push(("total".into(), total_loss));
                let rate = (step - since.0) as f64 / since.1.elapsed().as_secs_f64().max(1e-9);
                log.step(step, epoch + 1, lr, &means, rate);
                events(Event::Step { step, total, losses: &means, steps_per_s: rate });
                since = (step, Instant::now());
            }
        }
        events(Event::Phase("validating"));
        last = validate(nn, &model, &planning, outcomes.as_ref(), val_set, &val_items, cfg.seed)?;
        log.validation(trainer.step, epoch + 1, &last);
        events(Event::Epoch { epoch: epoch + 1, validation: &last });
        model.save(nn, Progress { step: trainer.step, epoch: epoch + 1 }, &ckpt).map_err(|e| e.to_string())?;
        log.write(out)?;
    }
    // The optimizer's steps and the EMA live in the store the trainer updated.
    Ok(Summary { steps: trainer.step, seconds: started.elapsed().as_secs_f64(), last })
}

/// A fresh or loaded model with one epoch's inputs prepared on the first scenes of `samples`:
/// what `time_steps` and `cross_term` run training tapes on.
struct Probe {
    model: Model,
    items: Vec<Item>,
    queries: Vec<QueryCache>,
    cands: Vec<CandidateCache>,
}

impl Probe {
    fn new(nn: &Nn, samples: &[Sample], cfg: &Config, model: Option<Model>) -> Result<Self, String> {
        let b = cfg.train.batch;
        if samples.len() < b.max(cfg.model.modes) {
            return Err(format!("a training step needs at least {} scenes", b.max(cfg.model.modes)));
        }
        let model = match model {
            Some(m) => m,
            None => {
                let (norm, gmm) = data::fit_source(samples, cfg)?;
                Model::new(nn, cfg, gmm, norm).map_err(|e| e.to_string())?
            }
        };
        let items = data::prepare(samples, cfg, &model.norm, &model.gmm);
        let planning = Planning::new(nn, &model, b).map_err(|e| e.to_string())?;
        let refs: Vec<&Sample> = samples.iter().collect();
        let item_refs: Vec<&Item> = items.iter().collect();
        let indices: Vec<u64> = (0..items.len() as u64).collect();
        let queries = if cfg.variant.has_field() {
            let mut labeler = Labeler::gpu(&nn.ctx);
            data::epoch_queries(&mut labeler, &refs, &item_refs, &indices, &model.norm, &model.gmm, cfg, 0)
                .map_err(|e| e.to_string())?
        } else {
            Vec::new()
        };
        let outcomes = OutcomePredictor::new(nn, &model, b).map_err(|e| e.to_string())?;
        let cands =
            data::epoch_candidates(nn, &model, &planning, outcomes.as_ref(), &refs, &item_refs, &indices, cfg.seed)?;
        Ok(Self { model, items, queries, cands })
    }

    fn inputs<'a>(&'a self, cfg: &'a Config, samples: &'a [Sample]) -> StepInputs<'a> {
        StepInputs {
            cfg,
            model: &self.model,
            samples,
            items: &self.items,
            queries: &self.queries,
            cands: &self.cands,
        }
    }
}

/// Seconds per training step (median of `reps` waited steps after one warm-up) and the step's
/// dispatch counts, on the first scenes of `samples` with a fresh model: what `bench plan`
/// reports per variant.
pub fn time_steps(nn: &Nn, samples: &[Sample], cfg: &Config, reps: usize) -> Result<(f64, (usize, usize)), String> {
    let b = cfg.train.batch;
    let probe = Probe::new(nn, samples, cfg, None)?;
    let (tape, vars) = probe.model.planner.training_tape(b, true);
    let tape = tape.finish().map_err(|e| e.to_string())?;
    let mut trainer = Trainer::new(nn, &tape, &probe.model.store, optim(cfg), 4).map_err(|e| e.to_string())?;
    let inputs = probe.inputs(cfg, samples);
    let batch: Vec<usize> = (0..b).collect();
    let mut times = Vec::with_capacity(reps);
    for i in 0..=reps {
        let mut rng = Rng::stream(cfg.seed ^ salt::STEP, i as u64);
        inputs.write(nn, &trainer.tape, &vars, &batch, &mut rng).map_err(|e| e.to_string())?;
        let t = Instant::now();
        trainer.submit(nn, 1e-4);
        nn.ctx.wait().map_err(|e| e.to_string())?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    if std::env::var_os("FEASIBLEFLOW_PROFILE").is_some() {
        let mut by: Vec<(&str, f64, usize)> = Vec::new();
        let each = trainer.tape.profile(nn, 3).map_err(|e| e.to_string())?;
        let mut top: Vec<(usize, &str, f64)> = each.iter().enumerate().map(|(i, (l, s))| (i, *l, *s)).collect();
        top.sort_by(|a, b| b.2.total_cmp(&a.2));
        for (i, l, s) in top.iter().take(16) {
            eprintln!("dispatch {i} {l}: {:.2} ms", s * 1e3);
        }
        for (label, s) in each {
            match by.iter_mut().find(|b| b.0 == label) {
                Some(b) => {
                    b.1 += s;
                    b.2 += 1;
                }
                None => by.push((label, s, 1)),
            }
        }
        by.sort_by(|a, b| b.1.total_cmp(&a.1));
        for (label, s, n) in by {
            eprintln!("profile {label}: {:.2} ms in {n} dispatches", s * 1e3);
        }
    }
    Ok((times[times.len() / 2], trainer.dispatches()))
}

/// How much the cross term weighs in the action's MeanFlow target, on training batches of a
/// trained joint model (live weights, as training sees them): per batch, C = J_A - J_A without
/// the field tangent into the condition (the term d u_A / d h . d h / d F . V_F), over the rows
/// with t > r (where the target reads J_A at all).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CrossTerm {
    pub batches: usize,
    /// Rows with t > r, of all rows.
    pub rows_share: f64,
    /// Mean over batches of |(t - r) C| / |V_A| (Frobenius norms over those rows): how far the
    /// cross term moves the target against its first term.
    pub target_ratio: f64,
    /// Mean over batches of |C| / |J_A without the cross term|.
    pub jvp_ratio: f64,
    /// Mean over batches of |(t - r) C| / |(t - r) J_A|: the cross term's share of the JVP's
    /// contribution to the target.
    pub target_jvp_share: f64,
}

pub fn cross_term(nn: &Nn, model: Model, samples: &[Sample], batches: usize) -> Result<CrossTerm, String> {
    let cfg = model.cfg().clone();
    if !cfg.variant.joint() {
        return Err(format!("variant {} has no cross term (a joint variant: m1, m1e, m2, m2e)", cfg.variant.name()));
    }
    let e = |e: NnError| e.to_string();
    let b = cfg.train.batch;
    let probe = Probe::new(nn, samples, &cfg, Some(model))?;
    let compile = |cross: bool| -> Result<(GpuTape, TrainVars), String> {
        let (t, v) = probe.model.planner.training_tape(b, cross);
        let t = t.finish().map_err(e)?;
        let g = GpuTape::compile(nn, &t, &probe.model.store, crate::nn::tape::gpu::Mode::Forward, &|_| false, 1)
            .map_err(e)?;
        Ok((g, v))
    };
    let (with, vw) = compile(true)?;
    let (without, vo) = compile(false)?;
    let inputs = probe.inputs(&cfg, samples);
    let n = (samples.len() / b).min(batches).max(1);
    let mut out = CrossTerm { batches: n, ..Default::default() };
    let norm = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
    let (mut rows_on, mut rows_all) = (0usize, 0usize);
    for i in 0..n {
        let batch: Vec<usize> = (i * b..(i + 1) * b).collect();
        let read = |g: &GpuTape, v: &TrainVars| -> Result<(Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>), String> {
            inputs.write(nn, g, v, &batch, &mut Rng::stream(cfg.seed ^ salt::STEP, i as u64)).map_err(e)?;
            g.submit(nn, 0);
            Ok((g.read(nn, v.j_action).map_err(e)?, g.read(nn, v.h).map_err(e)?, g.read(nn, v.source).map_err(e)?, g.read(nn, v.action).map_err(e)?))
        };
        let (jw, h, a1, a0) = read(&with, &vw)?;
        let (jo, _, _, _) = read(&without, &vo)?;
        let (mut c, mut tc, mut va, mut jn, mut tj) = (vec![], vec![], vec![], vec![], vec![]);
        for r in (0..b).filter(|&r| h[r] > 0.0) {
            for j in r * ACTION_DIM..(r + 1) * ACTION_DIM {
                let cross = (jw[j] - jo[j]) as f64;
                c.push(cross);
                tc.push(h[r] as f64 * cross);
                va.push((a1[j] - a0[j]) as f64);
                jn.push(jo[j] as f64);
                tj.push(h[r] as f64 * jw[j] as f64);
            }
        }
        rows_on += c.len() / ACTION_DIM;
        rows_all += b;
        if !c.is_empty() {
            out.target_ratio += norm(&tc) / norm(&va).max(1e-12);
            out.jvp_ratio += norm(&c) / norm(&jn).max(1e-12);
            out.target_jvp_share += norm(&tc) / norm(&tj).max(1e-12);
        }
    }
    let nb = n as f64;
    out.target_ratio /= nb;
    out.jvp_ratio /= nb;
    out.target_jvp_share /= nb;
    out.rows_share = rows_on as f64 / rows_all.max(1) as f64;
    Ok(out)
}

fn stopped(e: NnError, ckpt: &Path) -> String {
    let kept =
        if ckpt.exists() { format!("; the last checkpoint ({}) is kept", ckpt.display()) } else { String::new() };
    format!("training stopped: {e}{kept}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{AdapterRequest, GpuContext};
    use crate::model::Variant;
    use crate::model::net::groups;
    use crate::model::runtime::copy_live_to_ema;
    use crate::scene::synth::generate_set;

    /// Every network keeps an EMA with the warmed-up decay (by hand: 0.1 at the first update,
    /// 2/11 at the second), the scale none; planning reads the EMA weights and nothing else.
    #[test]
    fn every_network_keeps_a_warmed_up_ema_and_planning_reads_only_it() {
        let nn = Nn::new(GpuContext::new(&AdapterRequest::default()).expect("an adapter"));
        let samples = generate_set(43, 16);
        let mut cfg = Config::preset("tiny").unwrap();
        cfg.variant = Variant::M2e;
        let (norm, gmm) = data::fit_source(&samples, &cfg).unwrap();
        let model = Model::new(&nn, &cfg, gmm, norm).unwrap();
        let items = data::prepare(&samples, &cfg, &model.norm, &model.gmm);
        let (tape, vars) = model.planner.training_tape(cfg.train.batch, true);
        let tape = tape.finish().unwrap();
        let mut trainer = Trainer::new(&nn, &tape, &model.store, optim(&cfg), 4).unwrap();
        let refs: Vec<&Sample> = samples.iter().collect();
        let item_refs: Vec<&Item> = items.iter().collect();
        let indices: Vec<u64> = (0..items.len() as u64).collect();
        let mut labeler = Labeler::gpu(&nn.ctx);
        let queries =
            data::epoch_queries(&mut labeler, &refs, &item_refs, &indices, &model.norm, &model.gmm, &cfg, 0).unwrap();
        let planning = Planning::new(&nn, &model, cfg.train.batch).unwrap();
        let outcomes = OutcomePredictor::new(&nn, &model, cfg.train.batch).unwrap();
        let cands =
            data::epoch_candidates(&nn, &model, &planning, outcomes.as_ref(), &refs, &item_refs, &indices, 1).unwrap();
        let inputs = StepInputs { cfg: &cfg, model: &model, samples: &samples, items: &items, queries: &queries, cands: &cands };
        let read = |t: &crate::nn::Tensor| t.read(&nn.ctx).unwrap();
        let ema = model.store.ema.as_ref().unwrap();
        let mut prev_p = read(&model.store.params);
        let mut prev_e = prev_p.clone();
        for (step, decay) in [(0u64, 0.1f64), (1, 2.0 / 11.0)] {
            let batch: Vec<usize> = (0..cfg.train.batch).map(|i| (i + step as usize) % items.len()).collect();
            inputs.write(&nn, &trainer.tape, &vars, &batch, &mut Rng::new(step)).unwrap();
            trainer.submit(&nn, 1e-2);
            let (p, e) = (read(&model.store.params), read(ema));
            for r in model.store.group_runs() {
                let span = r.offset..r.offset + r.len;
                if r.group == groups::SCALE {
                    assert_eq!(e[span.clone()], prev_e[span], "the scale keeps no EMA");
                    continue;
                }
                assert!(p[span.clone()] != prev_p[span.clone()], "{} trains", r.group);
                for i in span {
                    let want = decay * prev_e[i] as f64 + (1.0 - decay) * p[i] as f64;
                    assert!((e[i] as f64 - want).abs() <= 1e-5 * (1.0 + want.abs()), "{} [{i}]: {} vs {want}", r.group, e[i]);
                }
            }
            (prev_p, prev_e) = (p, e);
        }
        // Planning reads the EMA weights only: live weights set to garbage change nothing, the
        // EMA set to them changes the plans.
        let scenes: Vec<(&Observation, u64)> = items[..2].iter().zip(0..).map(|(it, i)| (&it.obs, i)).collect();
        let opts = PlanOptions::default();
        let before = planning.run(&nn, &model, &scenes, opts).unwrap();
        model.store.params.write(&nn.ctx, &vec![0.25; model.store.len()]).unwrap();
        let live_changed = planning.run(&nn, &model, &scenes, opts).unwrap();
        assert_eq!(before[1].actions, live_changed[1].actions);
        assert_eq!(before[1].scores, live_changed[1].scores);
        copy_live_to_ema(&nn, &model.store, &|_| true).unwrap();
        let ema_changed = planning.run(&nn, &model, &scenes, opts).unwrap();
        assert!(before[1].actions != ema_changed[1].actions);
    }
}
