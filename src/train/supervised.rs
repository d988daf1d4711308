//! The supervised step: per epoch the field queries are redrawn and labelled and the rankers'
//! candidates regenerated; per step the training tape's inputs are drawn for the batch and one
//! AdamW update (warm-up, then cosine) is submitted as one command buffer.

use std::time::Instant;

use super::data::{self, CandidateCache, Item, QueryCache, salt};
use super::epochs::Step;
use super::error::TrainError;
use super::report::Event;
use crate::feasibility::labeler::Labeler;
use crate::model::action::{ACTION_DIM, ActionNorm};
use crate::model::arr::{Outcome, RankInputs};
use crate::model::config::Config;
use crate::model::gmm::Gmm;
use crate::model::net::{TrainVars, groups};
use crate::model::obs::{Observation, sem_points};
use crate::model::plan::{OutcomePredictor, Planning, write_context};
use crate::model::runtime::Model;
use crate::nn::tape::Compiled;
use crate::nn::tape::gpu::Mode;
use crate::nn::{AdamWConfig, GroupSetting, Nn, NnError, OptimConfig, Trainer, lr_schedule};
use crate::scene::Sample;
use crate::scene::sample::PLAN_STEPS;
use crate::util::Rng;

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

/// One row's (t, r) of the MeanFlow sampler: logit-normal t >= r, r = t for all but
/// `r_neq_t` of the rows, a `boundary_share` at (1, 0), and of the rows with r != t an
/// `r_uniform` share with r uniform in [0, t].
pub fn draw_times(rng: &mut Rng, tr: &crate::model::config::TrainConfig) -> (f64, f64) {
    let (x, y) = (logit_normal(rng, tr.time_mean, tr.time_std), logit_normal(rng, tr.time_mean, tr.time_std));
    if rng.chance(tr.boundary_share) {
        return (1.0, 0.0);
    }
    let t = x.max(y);
    if !rng.chance(tr.r_neq_t) {
        return (t, t);
    }
    // With r_uniform = 0 no draw is added: the default's streams stay as they were.
    if tr.r_uniform > 0.0 && rng.chance(tr.r_uniform) { (t, t * rng.f64()) } else { (t, x.min(y)) }
}

/// A fresh model for `cfg` with the action normalisation and mixture fitted to `train`,
/// rounded to the checkpoint's f32 now, so a resumed run sees the very same numbers.
pub fn fresh_model(nn: &Nn, train: &[Sample], cfg: &Config) -> Result<Model, TrainError> {
    let (norm, gmm) = data::fit_source(train, cfg)?;
    let [m, s, w] = gmm.to_flat();
    let gmm = Gmm::from_flat(gmm.k, gmm.dim, &m, &s, &w).ok_or(TrainError::SourceNotFinite("mixture"))?;
    let norm = ActionNorm::from_flat(&norm.to_flat()).ok_or(TrainError::SourceNotFinite("normalisation"))?;
    Ok(Model::new(nn, cfg, gmm, norm)?)
}

/// Diagnostics a study installs into the step (`train::probe`), run at every epoch end.
pub trait EpochProbe {
    fn measure(&self, nn: &Nn, s: &Supervised) -> Result<Vec<(String, f64)>, TrainError>;
}

/// Supervised training of `model` on the training split `samples`.
pub struct Supervised<'a> {
    cfg: &'a Config,
    model: Model,
    samples: &'a [Sample],
    items: Vec<Item>,
    trainer: Trainer,
    vars: TrainVars,
    /// (name, weight) of the tape's losses.
    losses: Vec<(String, f32)>,
    planning: Planning,
    outcomes: Option<OutcomePredictor>,
    labeler: Labeler<'a>,
    warmup: u64,
    total: u64,
    queries: Vec<QueryCache>,
    cands: Vec<CandidateCache>,
    probe: Option<Box<dyn EpochProbe>>,
}

impl<'a> Supervised<'a> {
    /// The step for `model` at optimizer step `step`, with `history` loss rows kept.
    pub fn new(
        nn: &'a Nn,
        cfg: &'a Config,
        model: Model,
        samples: &'a [Sample],
        step: u64,
        history: usize,
    ) -> Result<Self, TrainError> {
        let b = cfg.train.batch;
        let steps_per_epoch = (samples.len() / b) as u64;
        let total = steps_per_epoch * cfg.train.epochs as u64;
        let warmup = (cfg.train.warmup_epochs * steps_per_epoch as f64).round() as u64;
        let items = data::prepare(samples, cfg, &model.norm, &model.gmm);
        let (tape, vars) = model.planner.training_tape(b, true);
        let tape = tape.finish()?;
        let losses = tape.losses().iter().map(|l| (l.name.clone(), l.weight)).collect();
        let mut trainer = Trainer::new(nn, &tape, &model.store, optim(cfg), history)?;
        trainer.step = step;
        let planning = Planning::new(nn, &model, b)?;
        let outcomes = OutcomePredictor::new(nn, &model, b)?;
        Ok(Self {
            cfg,
            samples,
            items,
            trainer,
            vars,
            losses,
            planning,
            outcomes,
            labeler: Labeler::gpu(&nn.ctx),
            warmup,
            total,
            queries: Vec::new(),
            cands: Vec::new(),
            probe: None,
            model,
        })
    }

    /// Measures `probe` at every epoch end (`Step::probe`).
    pub(super) fn set_probe(&mut self, probe: Box<dyn EpochProbe>) {
        self.probe = Some(probe);
    }

    /// The one-step planner of the training batches and the prepared samples (the probe's
    /// candidates).
    pub(super) fn planning(&self) -> (&Planning, &[Item]) {
        (&self.planning, &self.items)
    }

    pub(super) fn model_ref(&self) -> &Model {
        &self.model
    }

    pub(super) fn config(&self) -> &Config {
        self.cfg
    }

    /// Scenes of the training split.
    pub(super) fn train_len(&self) -> usize {
        self.items.len()
    }

    /// `prepare_epoch` with training's own candidate seed (what `begin_epoch` does).
    pub(super) fn prepare(&mut self, nn: &Nn, epoch: u64) -> Result<(), TrainError> {
        self.prepare_epoch(nn, epoch, self.cfg.seed ^ salt::CANDIDATES ^ (epoch << 24), &mut |_| {})
    }

    /// Only the encoder queries and their mask, of the scenes `of` (one per batch row): the
    /// probe's field endpoint from other scenes.
    pub(super) fn write_queries_of(
        &self,
        nn: &Nn,
        g: &Compiled,
        v: &TrainVars,
        eq: crate::nn::Var,
        of: &[usize],
    ) -> Result<(), NnError> {
        let cat = |f: &dyn Fn(&QueryCache) -> &Vec<f32>| -> Vec<f32> {
            of.iter().flat_map(|&i| f(&self.queries[i]).iter().copied()).collect()
        };
        g.write(nn, eq, &cat(&|q| &q.encoder))?;
        g.write(nn, v.enc_mask.expect("with the queries"), &cat(&|q| &q.encoder_mask))
    }

    /// The epoch's labelled field queries and ranker candidates (`seed` of the candidates).
    fn prepare_epoch(
        &mut self,
        nn: &Nn,
        epoch: u64,
        seed: u64,
        events: &mut dyn FnMut(Event),
    ) -> Result<(), TrainError> {
        let (cfg, model) = (self.cfg, &self.model);
        let refs: Vec<&Sample> = self.samples.iter().collect();
        let item_refs: Vec<&Item> = self.items.iter().collect();
        let indices: Vec<u64> = (0..self.items.len() as u64).collect();
        events(Event::Phase("labelling field queries"));
        self.queries = if cfg.variant.has_field() {
            data::epoch_queries(&mut self.labeler, &refs, &item_refs, &indices, &model.norm, &model.gmm, cfg, epoch)?
        } else {
            Vec::new()
        };
        events(Event::Phase("generating candidates"));
        self.cands = data::epoch_candidates(
            nn,
            model,
            &self.planning,
            self.outcomes.as_ref(),
            &refs,
            &item_refs,
            &indices,
            seed,
        )?;
        Ok(())
    }

    /// Every input of the training tape for `batch`.
    fn write(&self, nn: &Nn, batch: &[usize], rng: &mut Rng) -> Result<(), NnError> {
        self.write_to(nn, &self.trainer.tape, &self.vars, batch, rng)
    }

    /// `write` into another compiled training tape `g` with variables `v` (the cross-term probe).
    pub(super) fn write_to(
        &self,
        nn: &Nn,
        g: &Compiled,
        v: &TrainVars,
        batch: &[usize],
        rng: &mut Rng,
    ) -> Result<(), NnError> {
        let tr = &self.cfg.train;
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
            let (t, r) = draw_times(rng, tr);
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
            self.write_queries(nn, g, v, eq, batch, rng)?;
        }
        self.write_candidates(nn, g, v, batch)
    }

    /// The field queries, their labels and the field noise of `batch`.
    fn write_queries(
        &self,
        nn: &Nn,
        g: &Compiled,
        v: &TrainVars,
        eq: crate::nn::Var,
        batch: &[usize],
        rng: &mut Rng,
    ) -> Result<(), NnError> {
        let cat = |f: &dyn Fn(&QueryCache) -> &Vec<f32>| -> Vec<f32> {
            batch.iter().flat_map(|&i| f(&self.queries[i]).iter().copied()).collect()
        };
        g.write(nn, eq, &cat(&|q| &q.encoder))?;
        g.write(nn, v.enc_mask.expect("with the queries"), &cat(&|q| &q.encoder_mask))?;
        g.write(nn, v.dec_queries.expect("with the queries"), &cat(&|q| &q.decoder))?;
        let labels = cat(&|q| &q.decoder_labels);
        g.write(nn, v.dec_weights.expect("with the queries"), &vec![1.0 / labels.len() as f32; labels.len()])?;
        g.write(nn, v.dec_labels.expect("with the queries"), &labels)?;
        let fd = PLAN_STEPS * self.cfg.model.field;
        let noise: Vec<f32> = (0..batch.len() * fd).map(|_| rng.normal_f32()).collect();
        g.write(nn, v.field_noise.expect("with the queries"), &noise)
    }

    /// The rankers' candidates of `batch` with their labels.
    fn write_candidates(&self, nn: &Nn, g: &Compiled, v: &TrainVars, batch: &[usize]) -> Result<(), NnError> {
        let (b, k) = (batch.len(), self.cfg.model.modes);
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

impl Step for Supervised<'_> {
    fn model(&self) -> &Model {
        &self.model
    }

    fn position(&self) -> u64 {
        self.trainer.step
    }

    fn columns(&self) -> Vec<String> {
        self.losses.iter().map(|l| l.0.clone()).collect()
    }

    fn begin_epoch(&mut self, nn: &Nn, epoch: u64, events: &mut dyn FnMut(Event)) -> Result<(), TrainError> {
        self.prepare_epoch(nn, epoch, self.cfg.seed ^ salt::CANDIDATES ^ (epoch << 24), events)
    }

    fn step(
        &mut self,
        nn: &Nn,
        _epoch: u64,
        batch: &[usize],
        _events: &mut dyn FnMut(Event),
    ) -> Result<f32, TrainError> {
        let tr = &self.cfg.train;
        let mut rng = Rng::stream(self.cfg.seed ^ salt::STEP, self.trainer.step);
        self.write(nn, batch, &mut rng)?;
        let lr = lr_schedule(self.trainer.step, self.warmup, self.total, tr.lr, tr.lr * tr.lr_floor) as f32;
        self.trainer.submit(nn, lr);
        Ok(lr)
    }

    fn probe(&mut self, nn: &Nn) -> Result<Option<Vec<(String, f64)>>, TrainError> {
        let Some(p) = self.probe.take() else { return Ok(None) };
        let rows = p.measure(nn, self);
        self.probe = Some(p);
        rows.map(Some)
    }

    fn report(&mut self, nn: &Nn, since: u64) -> Result<Vec<(String, f32)>, TrainError> {
        let rows = self.trainer.read_losses(nn)?;
        let recent: Vec<&(u64, Vec<f32>)> = rows.iter().filter(|r| r.0 > since).collect();
        let n = recent.len().max(1) as f32;
        // Reported per loss (unweighted); the total is the weighted sum.
        let mut means: Vec<(String, f32)> = self
            .losses
            .iter()
            .enumerate()
            .map(|(i, l)| (l.0.clone(), recent.iter().map(|r| r.1[i]).sum::<f32>() / n))
            .collect();
        let total: f32 = means.iter().zip(&self.losses).map(|(m, l)| m.1 * l.1).sum();
        means.push(("total".into(), total));
        Ok(means)
    }
}

/// Seconds per training step (median of `reps` waited steps after one warm-up) and the step's
/// dispatch counts, on the first scenes of `samples` with a fresh model: what `bench plan`
/// reports per variant.
pub fn time_steps(nn: &Nn, samples: &[Sample], cfg: &Config, reps: usize) -> Result<(f64, (usize, usize)), TrainError> {
    let need = cfg.train.batch.max(cfg.model.modes);
    if samples.len() < need {
        return Err(TrainError::TooFewToTime { what: "timing a step", need });
    }
    let model = fresh_model(nn, samples, cfg)?;
    let mut s = Supervised::new(nn, cfg, model, samples, 0, 4)?;
    s.prepare_epoch(nn, 0, cfg.seed, &mut |_| {})?;
    let batch: Vec<usize> = (0..cfg.train.batch).collect();
    let mut times = Vec::with_capacity(reps);
    for i in 0..=reps {
        let mut rng = Rng::stream(cfg.seed ^ salt::STEP, i as u64);
        s.write(nn, &batch, &mut rng)?;
        let t = Instant::now();
        s.trainer.submit(nn, 1e-4);
        if nn.executor == crate::nn::Executor::Wgpu {
            nn.ctx.wait()?;
        }
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    if std::env::var_os("FEASIBLEFLOW_PROFILE").is_some() {
        profile(nn, &s.trainer)?;
    }
    Ok((times[times.len() / 2], s.trainer.dispatches()))
}

/// The device time of the training step's dispatches, each alone (FEASIBLEFLOW_PROFILE), on
/// stderr: the slowest twenty with their grids, then the total per kernel label. The optimizer's
/// dispatches are included; the weights afterwards are not meaningful.
fn profile(nn: &Nn, trainer: &Trainer) -> Result<(), TrainError> {
    let mut by: Vec<(&str, f64, usize)> = Vec::new();
    let (Some(gpu), Some(programs)) = (trainer.tape.gpu(), trainer.programs()) else {
        eprintln!("FEASIBLEFLOW_PROFILE: per-dispatch times are the wgpu executor's; this step ran on the native one");
        return Ok(());
    };
    let mut each = gpu.profile(nn, 3)?;
    // The optimizer's dispatches (global norm, AdamW, EMA) follow the tape's, numbered on.
    let opt = programs[2];
    for (i, (label, _)) in opt.dispatches().enumerate() {
        opt.submit_one(&nn.ctx, i, 1);
        nn.ctx.wait()?;
        let t = Instant::now();
        opt.submit_one(&nn.ctx, i, 3);
        nn.ctx.wait()?;
        each.push((label, t.elapsed().as_secs_f64() / 3.0));
    }
    let mut top: Vec<(usize, &str, f64)> = each.iter().enumerate().map(|(i, (l, s))| (i, *l, *s)).collect();
    top.sort_by(|a, b| b.2.total_cmp(&a.2));
    let grids: Vec<(u32, u32, u32)> = programs.iter().flat_map(|p| p.dispatches().map(|d| d.1)).collect();
    for (i, l, s) in top.iter().take(20) {
        let g = grids[*i];
        eprintln!("dispatch {i} {l} ({}x{}x{} workgroups): {:.2} ms", g.0, g.1, g.2, s * 1e3);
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
    Ok(())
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

impl std::fmt::Display for CrossTerm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Cross term on {} batches (rows with t > r: {:.0} %): |(t - r) C| / |V_A| = {:.4}, |C| / |J_A without it| = {:.3}, share of the JVP's part of the target = {:.3}",
            self.batches,
            100.0 * self.rows_share,
            self.target_ratio,
            self.jvp_ratio,
            self.target_jvp_share
        )
    }
}

/// `CrossTerm` of `model` on the first `batches` batches of `samples` (their epoch-0 queries and
/// candidates, the step streams of training).
pub fn cross_term(nn: &Nn, model: Model, samples: &[Sample], batches: usize) -> Result<CrossTerm, TrainError> {
    let cfg = model.cfg().clone();
    if !cfg.variant.joint() {
        return Err(TrainError::NoCrossTerm(cfg.variant.name()));
    }
    let b = cfg.train.batch;
    let need = b.max(cfg.model.modes);
    if samples.len() < need {
        return Err(TrainError::TooFewToTime { what: "measuring the cross term", need });
    }
    let mut s = Supervised::new(nn, &cfg, model, samples, 0, 4)?;
    s.prepare_epoch(nn, 0, cfg.seed, &mut |_| {})?;
    let (tape, vars) = s.model.planner.training_tape(b, false);
    let without = Compiled::compile(nn, &tape.finish()?, &s.model.store, Mode::Forward, &|_| false, 1)?;
    let n = (samples.len() / b).min(batches).max(1);
    let mut out = CrossTerm { batches: n, ..Default::default() };
    let (mut rows_on, mut rows_all) = (0usize, 0usize);
    for i in 0..n {
        let batch: Vec<usize> = (i * b..(i + 1) * b).collect();
        let rng = || Rng::stream(cfg.seed ^ salt::STEP, i as u64);
        let g = (&s.trainer.tape, &s.vars);
        if let Some(c) = cross_batch(nn, &s, g, (&without, &vars), &batch, &rng)? {
            out.target_ratio += c.target_ratio;
            out.jvp_ratio += c.jvp_ratio;
            out.target_jvp_share += c.target_jvp_share;
            rows_on += (c.rows_share * b as f64).round() as usize;
        }
        rows_all += b;
    }
    let nb = n as f64;
    out.target_ratio /= nb;
    out.jvp_ratio /= nb;
    out.target_jvp_share /= nb;
    out.rows_share = rows_on as f64 / rows_all.max(1) as f64;
    Ok(out)
}

/// The cross term on one batch: the tape `with` it and the same inputs (`rng`'s draws)
/// `without` it, forward only. None when no row of the batch has t > r. `rows_share` is the
/// batch's share of rows with t > r, `batches` 1.
pub(super) fn cross_batch(
    nn: &Nn,
    s: &Supervised,
    with: (&Compiled, &TrainVars),
    without: (&Compiled, &TrainVars),
    batch: &[usize],
    rng: &dyn Fn() -> Rng,
) -> Result<Option<CrossTerm>, TrainError> {
    let norm = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
    let b = batch.len();
    let (g, v) = with;
    s.write_to(nn, g, v, batch, &mut rng())?;
    g.submit(nn, 0);
    let (jw, h, a1, a0) = (g.read(nn, v.j_action)?, g.read(nn, v.h)?, g.read(nn, v.source)?, g.read(nn, v.action)?);
    let (wo, wv) = without;
    s.write_to(nn, wo, wv, batch, &mut rng())?;
    wo.submit(nn, 0);
    let jo = wo.read(nn, wv.j_action)?;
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
    if c.is_empty() {
        return Ok(None);
    }
    Ok(Some(CrossTerm {
        batches: 1,
        rows_share: (c.len() / ACTION_DIM) as f64 / b as f64,
        target_ratio: norm(&tc) / norm(&va).max(1e-12),
        jvp_ratio: norm(&c) / norm(&jn).max(1e-12),
        target_jvp_share: norm(&tc) / norm(&tj).max(1e-12),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{AdapterRequest, GpuContext};
    use crate::model::Variant;
    use crate::model::plan::PlanOptions;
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
        let model = fresh_model(&nn, &samples, &cfg).unwrap();
        let mut s = Supervised::new(&nn, &cfg, model, &samples, 0, 4).unwrap();
        s.prepare_epoch(&nn, 0, 1, &mut |_| {}).unwrap();
        let read = |t: &crate::nn::Flat| t.read(&nn.ctx).unwrap();
        let mut prev_p = read(&s.model.store.params);
        let mut prev_e = prev_p.clone();
        for (step, decay) in [(0u64, 0.1f64), (1, 2.0 / 11.0)] {
            let batch: Vec<usize> = (0..cfg.train.batch).map(|i| (i + step as usize) % samples.len()).collect();
            s.write(&nn, &batch, &mut Rng::new(step)).unwrap();
            s.trainer.submit(&nn, 1e-2);
            let (p, e) = (read(&s.model.store.params), read(s.model.store.ema.as_ref().unwrap()));
            for r in s.model.store.group_runs() {
                let span = r.offset..r.offset + r.len;
                if r.group == groups::SCALE {
                    assert_eq!(e[span.clone()], prev_e[span], "the scale keeps no EMA");
                    continue;
                }
                assert!(p[span.clone()] != prev_p[span.clone()], "{} trains", r.group);
                for i in span {
                    let want = decay * prev_e[i] as f64 + (1.0 - decay) * p[i] as f64;
                    assert!(
                        (e[i] as f64 - want).abs() <= 1e-5 * (1.0 + want.abs()),
                        "{} [{i}]: {} vs {want}",
                        r.group,
                        e[i]
                    );
                }
            }
            (prev_p, prev_e) = (p, e);
        }
        // Planning reads the EMA weights only: live weights set to garbage change nothing, the
        // EMA set to them changes the plans.
        let scenes: Vec<(&Observation, u64)> = s.items[..2].iter().zip(0..).map(|(it, i)| (&it.obs, i)).collect();
        let opts = PlanOptions::default();
        let before = s.planning.run(&nn, &s.model, &scenes, opts).unwrap();
        s.model.store.params.write(&nn.ctx, &vec![0.25; s.model.store.len()]).unwrap();
        let live_changed = s.planning.run(&nn, &s.model, &scenes, opts).unwrap();
        assert_eq!(before[1].actions, live_changed[1].actions);
        assert_eq!(before[1].scores, live_changed[1].scores);
        copy_live_to_ema(&nn, &s.model.store, &|_| true).unwrap();
        let ema_changed = s.planning.run(&nn, &s.model, &scenes, opts).unwrap();
        assert!(before[1].actions != ema_changed[1].actions);
    }
}
