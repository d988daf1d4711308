//! Diagnostics of the joint transport on training batches (`eval --probe N` on a checkpoint;
//! `train.probe_batches = N` logs them at every epoch end into `probe.csv`). Each row is a
//! (key, value):
//!
//! - `shortcut.t=T.true`, `.shuffled`: the action's flow-matching loss |u_A(A_t, h, t, t) − V_A|
//!   (r = t: no JVP in it) at a fixed t, with the field state built from the batch's own F_0 and
//!   from another scene's F_0 (the encoder queries rotated by one scene in the batch). F_0 is
//!   encoded from the logged future's labels, which a planner never sees; at t < 1 F_t still
//!   carries it, at t = 1 (one-step inference) it is noise. The gap shuffled − true is how much
//!   the action has learnt to read the logged future through h(F_t).
//! - `one_step.field_sensitivity`: at (r, t) = (0, 1), the one-step map, the mean L2 movement of
//!   u_A between two draws of the field source F_1 (everything else held), over the mean L2 of
//!   V_A: how much of the one-step action is the field's noise.
//! - `grad.LOSS.GROUP`: the L2 norm of one loss's weighted gradient on one parameter group (the
//!   same batch; before the clip): which loss drives the shared context.
//! - `plan.spread_m`, `plan.min_ade_m.steps=1`, `.steps=2`: the K candidates of one-step
//!   planning (the EMA weights, as validation plans), their mean pairwise distance at the last
//!   pose, and the least ADE to the expert over the K; the same with two MeanFlow steps. The
//!   gap between one and two steps is what the one-step map has not learnt.
//! - `cross.target_share`: |(t − r) C| / |(t − r) J_A|, the cross term's share of the JVP's part
//!   of the action target (joint variants).

use super::data::salt;
use super::error::TrainError;
use super::supervised::{EpochProbe, Supervised, cross_batch};
use crate::geometry::Pose;
use crate::model::action::ACTION_DIM;
use crate::model::config::Lambdas;
use crate::model::net::TrainVars;
use crate::model::plan::PlanOptions;
use crate::nn::tape::Compiled;
use crate::nn::tape::gpu::Mode;
use crate::nn::{Nn, NnError};
use crate::scene::sample::PLAN_STEPS;
use crate::util::Rng;

/// The fixed times of the shortcut probe.
pub const PROBE_TIMES: [f32; 4] = [0.2, 0.5, 0.8, 1.0];

/// The probe's seed salt (its own stream, so probing never moves training's draws).
const PROBE: u64 = 0x5_7000;

/// The compiled tapes of the probe for one model (compiled once, run at every epoch end).
pub struct Prober {
    forward: (Compiled, TrainVars),
    /// The forward tape without the field tangent into h (joint variants: the cross term).
    without: Option<(Compiled, TrainVars)>,
    /// One gradient tape per loss (the others' weights 0).
    grads: Vec<(&'static str, Compiled)>,
    batches: usize,
}

fn one_hot(loss: &str, l: &Lambdas) -> Lambdas {
    let w = |name: &str, v: f32| if name == loss { v } else { 0.0 };
    Lambdas {
        action: w("action", l.action),
        field: w("field", l.field),
        codec: w("codec", l.codec),
        sem: w("sem", l.sem),
        rank: w("anchor", l.rank),
    }
}

fn l2(x: impl Iterator<Item = f64>) -> f64 {
    x.map(|v| v * v).sum::<f64>().sqrt()
}

impl Prober {
    pub fn new(nn: &Nn, s: &Supervised, batches: usize) -> Result<Self, TrainError> {
        let (model, cfg) = (s.model_ref(), s.config());
        let b = cfg.train.batch;
        let store = &model.store;
        let (tape, vars) = model.planner.training_tape(b, true);
        let forward = (Compiled::forward(nn, &tape.finish()?, store)?, vars);
        let without = if cfg.variant.joint() {
            let (tape, vars) = model.planner.training_tape(b, false);
            Some((Compiled::forward(nn, &tape.finish()?, store)?, vars))
        } else {
            None
        };
        let mut losses = vec!["action", "sem", "anchor"];
        if cfg.variant.has_field() {
            losses.extend(["field", "codec"]);
        }
        let mut grads = Vec::new();
        for loss in losses {
            let mut planner = model.planner.clone();
            planner.cfg.train.lambda = one_hot(loss, &cfg.train.lambda);
            let (tape, _) = planner.training_tape(b, true);
            grads.push((loss, Compiled::compile(nn, &tape.finish()?, store, Mode::Train, &|_| true, 1)?));
        }
        Ok(Self { forward, without, grads, batches: batches.min(s.train_len() / b).max(1) })
    }

    /// Every measurement, the mean over the probe's batches (the first `batches` of the
    /// training split, with the epoch's queries and candidates).
    pub fn run(&self, nn: &Nn, s: &Supervised) -> Result<Vec<(String, f64)>, TrainError> {
        let cfg = s.config();
        let b = cfg.train.batch;
        let mut sums: Vec<(String, f64)> = Vec::new();
        let mut add = |k: String, v: f64| match sums.iter_mut().find(|e| e.0 == k) {
            Some(e) => e.1 += v,
            None => sums.push((k, v)),
        };
        for i in 0..self.batches {
            let batch: Vec<usize> = (i * b..(i + 1) * b).collect();
            let rng = || Rng::stream(cfg.seed ^ PROBE, i as u64);
            for (k, v) in self.shortcut(nn, s, &batch, &rng)?.into_iter().chain(candidates(nn, s, &batch)?) {
                add(k, v);
            }
            for (loss, g) in &self.grads {
                s.write_to(nn, g, &self.forward.1, &batch, &mut rng())?;
                g.submit(nn, 0);
                let grad = s.model_ref().store.grads.read(&nn.ctx)?;
                for run in s.model_ref().store.group_runs() {
                    let n = l2(grad[run.offset..run.offset + run.len].iter().map(|&x| x as f64));
                    add(format!("grad.{loss}.{}", run.group), n * n);
                }
            }
            if let Some((without, wv)) = &self.without {
                let (g, v) = &self.forward;
                if let Some(c) = cross_batch(nn, s, (g, v), (without, wv), &batch, &rng)? {
                    add("cross.target_share".into(), c.target_jvp_share);
                }
            }
        }
        let n = self.batches as f64;
        Ok(sums
            .into_iter()
            .map(|(k, v)| if k.starts_with("grad.") { (k, (v / n).sqrt()) } else { (k, v / n) })
            .collect())
    }

    /// The shortcut losses at `PROBE_TIMES` and the one-step map's field sensitivity.
    fn shortcut(
        &self,
        nn: &Nn,
        s: &Supervised,
        batch: &[usize],
        rng: &dyn Fn() -> Rng,
    ) -> Result<Vec<(String, f64)>, TrainError> {
        let (g, v) = (&self.forward.0, &self.forward.1);
        let b = batch.len();
        let Some(eq) = v.enc_queries else { return Ok(Vec::new()) };
        let read_u = |ts: f32, hs: f32| -> Result<Vec<f32>, NnError> {
            g.write(nn, v.t, &vec![ts; b])?;
            g.write(nn, v.h, &vec![hs; b])?;
            g.submit(nn, 0);
            g.read(nn, v.u_action)
        };
        let mut out = Vec::new();
        s.write_to(nn, g, v, batch, &mut rng())?;
        let (a0, a1) = (g.read(nn, v.action)?, g.read(nn, v.source)?);
        let va: Vec<f64> = a1.iter().zip(&a0).map(|(x, y)| (x - y) as f64).collect();
        let loss = |u: &[f32]| u.iter().zip(&va).map(|(&u, &t)| (u as f64 - t).abs()).sum::<f64>() / va.len() as f64;
        let rotated: Vec<usize> = (0..b).map(|r| batch[(r + 1) % b]).collect();
        for &t in &PROBE_TIMES {
            s.write_to(nn, g, v, batch, &mut rng())?;
            let own = loss(&read_u(t, 0.0)?);
            s.write_queries_of(nn, g, v, eq, &rotated)?;
            let shuffled = loss(&read_u(t, 0.0)?);
            out.push((format!("shortcut.t={t}.true"), own));
            out.push((format!("shortcut.t={t}.shuffled"), shuffled));
        }
        // The one-step map under two field sources.
        s.write_to(nn, g, v, batch, &mut rng())?;
        let u1 = read_u(1.0, 1.0)?;
        let mut other = Rng::stream(s.config().seed ^ PROBE ^ 0xf1, batch[0] as u64);
        let n = b * PLAN_STEPS * s.config().model.field;
        let noise: Vec<f32> = (0..n).map(|_| other.normal_f32()).collect();
        g.write(nn, v.field_noise.expect("a field variant"), &noise)?;
        let u2 = read_u(1.0, 1.0)?;
        let rows = |x: &[f64]| x.chunks(ACTION_DIM).map(|r| l2(r.iter().copied())).sum::<f64>() / b as f64;
        let du: Vec<f64> = u1.iter().zip(&u2).map(|(x, y)| (x - y) as f64).collect();
        out.push(("one_step.field_sensitivity".into(), rows(&du) / rows(&va).max(1e-12)));
        Ok(out)
    }
}

/// The candidates' spread and least ADE to the expert, one and two steps (`plan.*`).
fn candidates(nn: &Nn, s: &Supervised, batch: &[usize]) -> Result<Vec<(String, f64)>, TrainError> {
    let (planning, items) = s.planning();
    let scenes: Vec<(&crate::model::obs::Observation, u64)> =
        batch.iter().map(|&i| (&items[i].obs, i as u64)).collect();
    let dist = |a: &Pose, b: &Pose| (a.x - b.x).hypot(a.y - b.y);
    let mut out = Vec::new();
    for steps in [1, 2] {
        let opts = PlanOptions { steps, source_mean: false, seed: s.config().seed ^ PROBE };
        let cands = planning.run(nn, s.model_ref(), &scenes, opts)?;
        let (mut spread, mut ade) = (0.0, 0.0);
        for (c, &i) in cands.iter().zip(batch) {
            let expert = &items[i].expert;
            let ades =
                c.plans.iter().map(|p| p.iter().zip(expert).map(|(a, b)| dist(a, b)).sum::<f64>() / p.len() as f64);
            ade += ades.fold(f64::INFINITY, f64::min);
            let k = c.plans.len();
            let mut pairs = 0.0;
            for a in 0..k {
                for b in a + 1..k {
                    pairs += dist(&c.plans[a][PLAN_STEPS - 1], &c.plans[b][PLAN_STEPS - 1]);
                }
            }
            spread += pairs / (k * (k - 1) / 2).max(1) as f64;
        }
        let n = batch.len() as f64;
        if steps == 1 {
            out.push(("plan.spread_m".to_owned(), spread / n));
        }
        out.push((format!("plan.min_ade_m.steps={steps}"), ade / n));
    }
    Ok(out)
}

impl EpochProbe for Prober {
    fn measure(&self, nn: &Nn, s: &Supervised) -> Result<Vec<(String, f64)>, TrainError> {
        self.run(nn, s)
    }
}

/// The probe of `model` on the first `batches` batches of `samples` with their epoch-0 queries
/// and candidates (what `eval --probe` prints).
pub fn probe(
    nn: &Nn,
    model: crate::model::Model,
    samples: &[crate::scene::Sample],
    batches: usize,
) -> Result<Vec<(String, f64)>, TrainError> {
    let cfg = model.cfg().clone();
    let need = cfg.train.batch.max(cfg.model.modes);
    if samples.len() < need {
        return Err(TrainError::TooFewToTime { what: "probing the model", need });
    }
    let mut s = Supervised::new(nn, &cfg, model, samples, 0, 4)?;
    s.prepare(nn, 0)?;
    let p = Prober::new(nn, &s, batches)?;
    p.run(nn, &s)
}

/// What `eval --cross-term N --probe M` prints after the table, for the planner at `model` (a
/// run directory or checkpoint): the cross term's line, then one line per probe key.
pub fn diagnostics(
    nn: &Nn,
    model: &std::path::Path,
    samples: &[crate::scene::Sample],
    cross_term: Option<usize>,
    probe_batches: Option<u64>,
) -> Result<Vec<String>, TrainError> {
    let load = || crate::model::Model::load(nn, &super::RunDir::checkpoint_of(model), None).map(|m| m.0);
    let mut out = Vec::new();
    if let Some(n) = cross_term {
        out.push(super::cross_term(nn, load()?, samples, n)?.to_string());
    }
    if let Some(n) = probe_batches {
        out.extend(probe(nn, load()?, samples, n as usize)?.iter().map(|(k, v)| format!("probe {k} = {v:.5}")));
    }
    Ok(out)
}

/// `salt::STEP` is training's; the probe must not share it.
const _: () = assert!(PROBE != salt::STEP && PROBE != salt::DECODER_SUBSET);
