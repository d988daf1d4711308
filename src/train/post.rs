//! Pareto-ReinFlow post-training (paper section IV-E): variant m3 from an m2 run.
//!
//! The behaviour policy is the source checkpoint's EMA weights (what the source plans with),
//! fixed for the whole run, with the exploration scale sigma_b = `post.sigma0`; the online policy
//! starts as a copy of it. Per update, for each of R scenes:
//! 1. sources: one field state, `post.sources` action sources per mode; the behaviour means
//!    mu_b of every (source, mode) from the same field state;
//! 2. the reference: the frozen ARR's pick among the first clean set of K candidates (the clean
//!    outputs of the first source of every mode, the paper's rule);
//! 3. 2K exploratory actions: each mu_b with its xy increments perturbed by sigma_b (.) eps;
//!    the exact evaluator on the 2K plans and the reference, safety-first relative feedback
//!    (`pareto`) and the centred advantages alpha;
//! 4. one AdamW step of the clipped objective on log pi_theta / pi_b over the 16 xy coordinates,
//!    updating only the action MeanFlow (and its EMA, which m3 plans with) and the exploration
//!    scale (every other group frozen, the rankers included, so their EMA copies are the
//!    source's).
//!
//! Inference afterwards is unchanged: one clean step, K candidates, ARR. Every draw comes from
//! `Rng::stream(seed ^ salt, step or epoch)`, so `--resume` from an epoch checkpoint goes on
//! exactly as the uninterrupted run.

use std::path::Path;
use std::time::Instant;

use super::data::{self, Item};
use super::pareto::{Feedback, advantages};
use super::{Event, FORMAT_1_RESUME, Summary, Validation, checkpoint_path, metrics, split, validate};
use crate::eval::slate::score_slates;
use crate::model::action::ACTION_DIM;
use crate::model::config::{Config, Variant};
use crate::model::net::{PostVars, groups};
use crate::model::obs::Observation;
use crate::model::plan::{OutcomePredictor, Planning, mode_onehots, write_context};
use crate::model::proxy::{XY_COORDS, explore, xy_of};
use crate::model::plan::Candidates;
use crate::model::runtime::{Model, Progress, copy_ema_to_live};
use crate::nn::ops::policy::{GaussianBounds, PPO_EPS, reference};
use crate::nn::tape::gpu::{GpuTape, Mode};
use crate::nn::{AdamWConfig, GroupSetting, Nn, NnError, OptimConfig, Trainer};
use crate::scene::Sample;
use crate::scene::model::{PLAN_STEPS, Pose};
use crate::util::Rng;

/// Salts of post-training's random streams.
mod salt {
    pub const ORDER: u64 = 0x6_0000;
    pub const STEP: u64 = 0x6_1000;
}

/// The names of the columns post-training logs (the objective, then its diagnostics: `dmu` is
/// the mean |mu_theta - mu_b| over the batch's explored xy coordinates, normalised units).
pub const COLUMNS: [&str; 8] = ["ppo", "adv_mean", "active", "clip", "dmu", "ref_pdms", "explore_pdms", "sigma"];

/// Checks that `source` can be post-trained: a planner checkpoint of variant m2 (or m2e).
pub fn check_source(cfg: &Config, source: &Path) -> Result<(), String> {
    match cfg.variant {
        v if v.post_target().is_some() => Ok(()),
        v if v.post_trained() => Err(format!(
            "{}: already post-trained (variant {}); post-train its {} source",
            source.display(),
            v.name(),
            v.post_source().map_or("m2", |s| s.name())
        )),
        v => Err(format!(
            "{}: variant {} has no outcome ranker, so no ARR reference; post-training starts from an m2 (or m2e) run",
            source.display(),
            v.name()
        )),
    }
}

/// The m3 configuration of an m2 source (m3e of m2e): its own, the post-trained variant, then
/// `--set` overrides.
pub fn resolve(source: &Config, sets: &[String]) -> Result<Config, String> {
    let target = source.variant.post_target().unwrap_or(Variant::M3);
    let mut all = vec![format!("variant=\"{}\"", target.name())];
    all.extend(sets.iter().cloned());
    let cfg = Config::resolve(None, Some(&source.to_toml()), &all)?;
    if cfg.model != source.model || cfg.obs != source.obs {
        return Err("posttrain: the network sizes come from the source checkpoint and cannot change".into());
    }
    Ok(cfg)
}

/// Writes s = logit(sigma) into the model's exploration scale (live weights).
fn set_scale(nn: &Nn, model: &Model, sigma: f64) -> Result<(), NnError> {
    let id = model.planner.scale.expect("m2/m3 carry the scale");
    let mut p = model.store.params.read(&nn.ctx)?;
    let s = GaussianBounds::DEFAULT.logit_of(sigma) as f32;
    p[id.offset..id.offset + id.len].fill(s);
    model.store.params.write(&nn.ctx, &p)
}

/// The online scale sigma (mean over the 16 coordinates).
fn read_sigma(nn: &Nn, model: &Model) -> Result<f64, NnError> {
    let id = model.planner.scale.expect("m2/m3 carry the scale");
    let p = model.store.params.read(&nn.ctx)?;
    let b = GaussianBounds::DEFAULT;
    Ok(p[id.offset..id.offset + id.len].iter().map(|&s| reference::sigma(s as f64, b)).sum::<f64>() / id.len as f64)
}

fn optim(cfg: &Config) -> OptimConfig {
    let p = &cfg.post;
    let frozen = GroupSetting { trainable: false, ..Default::default() };
    let mut o = OptimConfig::new(AdamWConfig {
        weight_decay: cfg.train.weight_decay,
        clip: cfg.train.clip,
        ..Default::default()
    })
    .with_ema_warmup(cfg.train.ema_warmup);
    for g in [groups::CONTEXT, groups::ENCODER, groups::DECODER, groups::FIELD, groups::RANKER] {
        o = o.group(g, frozen);
    }
    o = o.group(groups::ACTION, GroupSetting { ema_decay: cfg.train.ema_generator, ..Default::default() });
    let scale = (p.scale_lr / p.lr) as f32;
    o.group(groups::SCALE, if scale > 0.0 { GroupSetting { lr_scale: scale, ..Default::default() } } else { frozen })
}

/// One update's host data: the tape inputs and what the progress line reports.
pub struct Batch {
    field: Vec<f32>,
    action: Vec<f32>,
    /// The behaviour means mu_b [R' K, 24] (row (j s + source) K + m).
    pub mu_b: Vec<f32>,
    /// Per scene: the first clean set of K candidates and the index ARR picked as reference.
    pub reference_slates: Vec<(Candidates, usize)>,
    explored: Vec<f32>,
    logp_b: Vec<f32>,
    adv: Vec<f32>,
    adv_mean: f64,
    active: f64,
    ref_pdms: f64,
    explore_pdms: f64,
}

/// The fixed behaviour policy and the frozen ARR that picks the reference.
struct Behaviour {
    model: Model,
    tape: GpuTape,
    planning: Planning,
    arr: OutcomePredictor,
}

struct Ctx<'a> {
    cfg: &'a Config,
    vars: &'a PostVars,
    items: &'a [Item],
    samples: &'a [Sample],
}

impl Ctx<'_> {
    /// Writes the scene rows (each scene repeated `sources` times) and the constant clock.
    fn write_common(
        &self,
        nn: &Nn,
        g: &GpuTape,
        batch: &[usize],
        field: &[f32],
        action: &[f32],
    ) -> Result<(), NnError> {
        let v = self.vars;
        let (s, k) = (self.cfg.post.sources, self.cfg.model.modes);
        let rows = batch.len() * s;
        let obs: Vec<&Observation> = batch.iter().flat_map(|&i| std::iter::repeat_n(&self.items[i].obs, s)).collect();
        write_context(nn, g, &v.ctx, &obs, rows)?;
        g.write(nn, v.field, field)?;
        g.write(nn, v.action, action)?;
        g.write(nn, v.mode, &mode_onehots(rows, k))?;
        g.write(nn, v.t_k, &vec![1.0; rows * k])?;
        g.write(nn, v.h_k, &vec![1.0; rows * k])?;
        if let Some(t) = v.t_row {
            g.write(nn, t, &vec![1.0; rows])?;
        }
        Ok(())
    }

    /// Steps 1-3 of the module doc for `batch`.
    pub fn prepare(&self, nn: &Nn, b: &Behaviour, batch: &[usize], step: u64) -> Result<Batch, String> {
        let e = |e: NnError| e.to_string();
        let (cfg, v) = (self.cfg, self.vars);
        let (s, k, fd) = (cfg.post.sources, cfg.model.modes, PLAN_STEPS * cfg.model.field);
        let mut rng = Rng::stream(cfg.seed ^ salt::STEP, step);
        // 1. Sources (one field state per scene, `s` draws per mode) and the behaviour means.
        let mut field = Vec::with_capacity(batch.len() * s * fd);
        let mut action = Vec::with_capacity(batch.len() * s * k * ACTION_DIM);
        for _ in batch {
            let f: Vec<f32> = (0..fd).map(|_| rng.normal_f32()).collect();
            for _ in 0..s {
                field.extend_from_slice(&f);
                for m in 0..k {
                    action.extend(b.model.gmm.sample(m, &mut rng).iter().map(|&x| x as f32));
                }
            }
        }
        let n = batch.len() * s * k;
        self.write_common(nn, &b.tape, batch, &field, &action).map_err(e)?;
        b.tape.write(nn, v.explored, &vec![0.0; n * XY_COORDS]).map_err(e)?;
        b.tape.write(nn, v.logp_b, &vec![0.0; n]).map_err(e)?;
        b.tape.write(nn, v.adv, &vec![0.0; n]).map_err(e)?;
        b.tape.submit(nn, 0);
        let mu = b.tape.read(nn, v.mu).map_err(e)?;
        // 2. The references: the frozen ARR on the first clean set of K candidates of each scene
        // (its field state and the first source of every mode, one step of the behaviour model).
        let obs: Vec<&Observation> = batch.iter().map(|&i| &self.items[i].obs).collect();
        let (first_field, first_action): (Vec<f32>, Vec<f32>) = {
            let per = s * k * ACTION_DIM;
            let f = (0..batch.len()).flat_map(|j| field[j * s * fd..j * s * fd + fd].iter().copied()).collect();
            let a = (0..batch.len()).flat_map(|j| action[j * per..j * per + k * ACTION_DIM].iter().copied()).collect();
            (f, a)
        };
        let slate = b.planning.run_from(nn, &b.model, &obs, &first_field, &first_action, 1).map_err(e)?;
        let picks = b.arr.select(nn, &b.model, &slate).map_err(e)?;
        let references: Vec<[Pose; PLAN_STEPS]> = slate.iter().zip(&picks).map(|(c, a)| c.plans[a.choice]).collect();
        let reference_slates: Vec<(Candidates, usize)> = slate.into_iter().zip(picks).map(|(c, a)| (c, a.choice)).collect();
        let sigma =
            [reference::sigma(GaussianBounds::DEFAULT.logit_of(cfg.post.sigma0), GaussianBounds::DEFAULT); XY_COORDS];
        let mut explored_actions = Vec::with_capacity(n);
        let mut explored = Vec::with_capacity(n * XY_COORDS);
        for row in mu.chunks(ACTION_DIM) {
            let m: [f64; ACTION_DIM] = std::array::from_fn(|j| row[j] as f64);
            let a = explore(&m, &sigma, &mut rng);
            explored.extend(xy_of(&a).iter().map(|&x| x as f32));
            explored_actions.push(a);
        }
        // The behaviour log-probabilities of the explored actions, by the same kernels.
        b.tape.write(nn, v.explored, &explored).map_err(e)?;
        b.tape.submit(nn, 0);
        let logp_b = b.tape.read(nn, v.logp).map_err(e)?;
        // 3. Exact feedback: the 2K explored plans and the reference per scene.
        let per = s * k;
        let plans: Vec<Vec<[Pose; PLAN_STEPS]>> = (0..batch.len())
            .map(|j| {
                let mut p: Vec<[Pose; PLAN_STEPS]> =
                    explored_actions[j * per..(j + 1) * per].iter().map(|a| b.model.norm.poses(a)).collect();
                p.push(references[j]);
                p
            })
            .collect();
        let refs: Vec<&Sample> = batch.iter().map(|&i| &self.samples[i]).collect();
        let scores = score_slates(&refs, 0, |j| plans[j].clone()).map_err(|e| e.to_string())?;
        let (mut adv, mut adv_sum, mut active, mut ref_pdms, mut explore_pdms) =
            (Vec::with_capacity(n), 0.0, 0.0, 0.0, 0.0);
        for sc in &scores {
            let fb: Vec<Feedback> = sc.iter().map(Feedback::of).collect();
            let a = advantages(&fb[..per], &fb[per]);
            adv_sum += a.mean();
            active += a.active_share();
            ref_pdms += sc[per].pdms;
            explore_pdms += sc[..per].iter().map(|x| x.pdms).sum::<f64>() / per as f64;
            adv.extend(a.alpha.iter().map(|&x| x as f32));
        }
        let r = batch.len() as f64;
        Ok(Batch {
            field,
            action,
            mu_b: mu,
            reference_slates,
            explored,
            logp_b,
            adv,
            adv_mean: adv_sum / r,
            active: active / r,
            ref_pdms: 100.0 * ref_pdms / r,
            explore_pdms: 100.0 * explore_pdms / r,
        })
    }
}

/// The online trainer, the tape's variables and the behaviour side, for `cfg.post.batch` scenes.
fn setup(nn: &Nn, cfg: &Config, behaviour: Model, online: &Model) -> Result<(Trainer, PostVars, Behaviour), String> {
    let e = |e: NnError| e.to_string();
    let r = cfg.post.batch;
    let (tape, vars) = online.planner.post_tape(r * cfg.post.sources);
    let tape = tape.finish().map_err(e)?;
    let history = cfg.post.log_every.max(1) * 2;
    let trainer = Trainer::new(nn, &tape, &online.store, optim(cfg), history).map_err(e)?;
    let b = Behaviour {
        tape: GpuTape::compile(nn, &tape, &behaviour.store, Mode::Forward, &|_| false, 1).map_err(e)?,
        planning: Planning::new(nn, &behaviour, r).map_err(e)?,
        arr: OutcomePredictor::new(nn, &behaviour, r).map_err(e)?.ok_or("the source has no outcome ranker")?,
        model: behaviour,
    };
    Ok((trainer, vars, b))
}

/// One update after the host work: the inputs written and the step submitted.
fn update(nn: &Nn, ctx: &Ctx, trainer: &mut Trainer, batch: &[usize], d: &Batch, lr: f32) -> Result<(), NnError> {
    let v = ctx.vars;
    ctx.write_common(nn, &trainer.tape, batch, &d.field, &d.action)?;
    trainer.tape.write(nn, v.explored, &d.explored)?;
    trainer.tape.write(nn, v.logp_b, &d.logp_b)?;
    trainer.tape.write(nn, v.adv, &d.adv)?;
    trainer.submit(nn, lr);
    Ok(())
}

/// Seconds per post-training update (median of `reps` after one warm-up: the references,
/// exploration, exact scoring and the step) for an m2 configuration `m2`, on a fresh model
/// and the first scenes of `samples`: what `ablate` estimates m3 with.
pub fn time_updates(nn: &Nn, samples: &[Sample], m2: &Config, reps: usize) -> Result<f64, String> {
    let cfg = resolve(m2, &[])?;
    let r = cfg.post.batch;
    if samples.len() < r.max(m2.model.modes) {
        return Err(format!("timing an update needs at least {} scenes", r.max(m2.model.modes)));
    }
    let (norm, gmm) = data::fit_source(samples, m2)?;
    let fresh = || Model::new(nn, m2, gmm.clone(), norm.clone()).map_err(|e| e.to_string());
    let (behaviour, online) = (fresh()?, fresh()?);
    let items = data::prepare(samples, &cfg, &online.norm, &online.gmm);
    let (mut trainer, vars, b) = setup(nn, &cfg, behaviour, &online)?;
    let ctx = Ctx { cfg: &cfg, vars: &vars, items: &items, samples };
    let batch: Vec<usize> = (0..r).collect();
    let mut times = Vec::with_capacity(reps);
    for i in 0..=reps {
        let t = Instant::now();
        let d = ctx.prepare(nn, &b, &batch, i as u64)?;
        update(nn, &ctx, &mut trainer, &batch, &d, cfg.post.lr as f32).map_err(|e| e.to_string())?;
        nn.ctx.wait().map_err(|e| e.to_string())?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// Post-trains the m2 checkpoint `source` on `samples` into `out` (created by the caller) with
/// `cfg` (variant m3, from `resolve`), or resumes the run there.
#[allow(clippy::too_many_arguments)]
pub fn run(
    nn: &Nn,
    samples: &[Sample],
    source: &Path,
    cfg: &Config,
    out: &Path,
    resume: bool,
    stop_after: Option<u64>,
    events: &mut dyn FnMut(Event),
) -> Result<Summary, String> {
    let started = Instant::now();
    if !cfg.variant.post_trained() {
        return Err("posttrain writes variant m3 (or m3e)".into());
    }
    let (train_set, val_set) = split(samples, cfg.train.val_scenes);
    let r = cfg.post.batch;
    if train_set.len() < r {
        return Err(format!(
            "{} training scenes (after {} held out); need at least post.batch ({r})",
            train_set.len(),
            val_set.len()
        ));
    }
    let (behaviour, _) = Model::load(nn, source, None).map_err(|e| e.to_string())?;
    check_source(behaviour.cfg(), source)?;
    if behaviour.cfg().variant.post_target() != Some(cfg.variant) {
        return Err(format!(
            "{}: variant {} post-trains into {}, not {}",
            source.display(),
            behaviour.cfg().variant.name(),
            behaviour.cfg().variant.post_target().map_or("-", |v| v.name()),
            cfg.variant.name()
        ));
    }
    // The behaviour policy is what the source plans with: its EMA weights.
    copy_ema_to_live(nn, &behaviour.store).map_err(|e| e.to_string())?;
    if behaviour.cfg().model != cfg.model || behaviour.cfg().obs != cfg.obs {
        return Err(format!("{}: its network sizes differ from the post-training run's", source.display()));
    }
    set_scale(nn, &behaviour, cfg.post.sigma0).map_err(|e| e.to_string())?;
    let ckpt = checkpoint_path(out);
    let (online, progress) = if resume {
        if Model::format_of(&ckpt).map_err(|e| e.to_string())? == 1 {
            return Err(format!("{}: {}", ckpt.display(), FORMAT_1_RESUME));
        }
        Model::load(nn, &ckpt, Some(cfg)).map_err(|e| e.to_string())?
    } else {
        let (mut m, _) = Model::load(nn, source, None).map_err(|e| e.to_string())?;
        copy_ema_to_live(nn, &m.store).map_err(|e| e.to_string())?;
        m.planner.cfg = cfg.clone();
        set_scale(nn, &m, cfg.post.sigma0).map_err(|e| e.to_string())?;
        // A new optimizer: AdamW's moments start from zero.
        let zeros = vec![0f32; m.store.len()];
        m.store.m.write(&nn.ctx, &zeros).map_err(|e| e.to_string())?;
        m.store.v.write(&nn.ctx, &zeros).map_err(|e| e.to_string())?;
        (m, Progress::default())
    };
    if online.gmm.to_flat() != behaviour.gmm.to_flat() {
        return Err(format!("{} was not post-trained from {}", ckpt.display(), source.display()));
    }
    let steps_per_epoch = (train_set.len() / r) as u64;
    let total = steps_per_epoch * cfg.post.epochs as u64;
    if progress.step % steps_per_epoch != 0 || progress.step > total {
        return Err(format!("the checkpoint is at step {}, not at an epoch boundary of this run", progress.step));
    }
    let items = data::prepare(train_set, cfg, &online.norm, &online.gmm);
    let val_items = data::prepare(val_set, cfg, &online.norm, &online.gmm);
    let (mut trainer, vars, b) = setup(nn, cfg, behaviour, &online)?;
    trainer.step = progress.step;
    let val_planning = Planning::new(nn, &online, r).map_err(|e| e.to_string())?;
    let val_arr = OutcomePredictor::new(nn, &online, r).map_err(|e| e.to_string())?;
    // The objective is also the "total" column; a linear plot, since advantages go negative.
    let mut log = metrics::Log::open(out, resume, COLUMNS.iter().map(|s| s.to_string()).collect())?
        .plot_as("post-training: objective, advantages, shares, PDMS (x100), sigma", false);
    events(Event::Start {
        train: train_set.len(),
        val: val_set.len(),
        steps_per_epoch,
        total_steps: total,
        first_step: progress.step,
    });
    let ctx = Ctx { cfg, vars: &vars, items: &items, samples: train_set };
    let mut last = Validation::default();
    let end = stop_after.map_or(cfg.post.epochs as u64, |e| e.min(cfg.post.epochs as u64));
    let lr = cfg.post.lr as f32;
    for epoch in progress.step / steps_per_epoch..end {
        let mut order: Vec<usize> = (0..items.len()).collect();
        let mut orng = Rng::stream(cfg.seed ^ salt::ORDER, epoch);
        for i in (1..order.len()).rev() {
            order.swap(i, orng.below(i + 1));
        }
        let mut since = (trainer.step, Instant::now());
        let mut acc = [0.0f64; 4];
        let mut count = 0usize;
        for s in 0..steps_per_epoch as usize {
            let batch = &order[s * r..(s + 1) * r];
            events(Event::Phase("exploring and scoring"));
            let d = ctx.prepare(nn, &b, batch, trainer.step)?;
            update(nn, &ctx, &mut trainer, batch, &d, lr).map_err(|e| e.to_string())?;
            for (a, x) in acc.iter_mut().zip([d.adv_mean, d.active, d.ref_pdms, d.explore_pdms]) {
                *a += x;
            }
            count += 1;
            let step = trainer.step;
            if step % cfg.post.log_every as u64 == 0 || step % steps_per_epoch == 0 {
                let rows = trainer.read_losses(nn).map_err(|e| e.to_string())?;
                let recent: Vec<&(u64, Vec<f32>)> = rows.iter().filter(|x| x.0 > since.0).collect();
                let ppo = recent.iter().map(|x| x.1[0]).sum::<f32>() / recent.len().max(1) as f32;
                // The clip fraction of this step's batch (its ratio before the update).
                let logp = trainer.tape.read(nn, vars.logp).map_err(|e| e.to_string())?;
                let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
                let clip = reference::clip_fraction(&f64s(&logp), &f64s(&d.logp_b), &f64s(&d.adv), PPO_EPS as f64);
                let mu = trainer.tape.read(nn, vars.mu).map_err(|e| e.to_string())?;
                let dmu = mean_xy_gap(&mu, &d.mu_b);
                let sigma = read_sigma(nn, &online).map_err(|e| e.to_string())?;
                let c = count.max(1) as f64;
                let mut means: Vec<(String, f32)> = COLUMNS
                    .iter()
                    .zip([ppo as f64, acc[0] / c, acc[1] / c, clip, dmu, acc[2] / c, acc[3] / c, sigma])
                    .map(|(n, v)| (n.to_string(), v as f32))
                    .collect();
                means.push(("total".into(), ppo));
                let rate = (step - since.0) as f64 / since.1.elapsed().as_secs_f64().max(1e-9);
                log.step(step, epoch + 1, lr, &means, rate);
                events(Event::Step { step, total, losses: &means, steps_per_s: rate });
                since = (step, Instant::now());
                acc = [0.0; 4];
                count = 0;
            }
        }
        events(Event::Phase("validating"));
        last = validate(nn, &online, &val_planning, val_arr.as_ref(), val_set, &val_items, cfg.seed)?;
        log.validation(trainer.step, epoch + 1, &last);
        events(Event::Epoch { epoch: epoch + 1, validation: &last });
        online.save(nn, Progress { step: trainer.step, epoch: epoch + 1 }, &ckpt).map_err(|e| e.to_string())?;
        log.write(out)?;
    }
    Ok(Summary { steps: trainer.step, seconds: started.elapsed().as_secs_f64(), last })
}

/// Mean |a - b| over the xy coordinates of actions [N, 24] (normalised units).
fn mean_xy_gap(a: &[f32], b: &[f32]) -> f64 {
    let xy = |row: &[f32]| xy_of(&std::array::from_fn(|j| row[j] as f64));
    let gaps: Vec<f64> = a
        .chunks(ACTION_DIM)
        .zip(b.chunks(ACTION_DIM))
        .flat_map(|(x, y)| xy(x).into_iter().zip(xy(y)).map(|(p, q)| (p - q).abs()).collect::<Vec<_>>())
        .collect();
    gaps.iter().sum::<f64>() / gaps.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{AdapterRequest, GpuContext};
    use crate::model::arr::arr_select;
    use crate::scene::synth::generate_set;

    /// The paper's reference rule: the frozen ARR's pick among the first clean set of K
    /// candidates, i.e. the clean one-step outputs of the first source of every mode, from the
    /// same field state the 2K explored actions come from.
    #[test]
    fn the_reference_is_the_arr_pick_among_the_first_clean_candidates() {
        let nn = Nn::new(GpuContext::new(&AdapterRequest::default()).expect("an adapter"));
        let samples = generate_set(41, 24);
        let dir = std::env::temp_dir().join(format!("ff-post-ref-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut cfg = Config::preset("tiny").unwrap();
        cfg.variant = Variant::M2e;
        super::super::run(&nn, &samples, &cfg, &dir, false, None, &mut |_| {}).unwrap();
        let m3 = resolve(&cfg, &[]).unwrap();
        assert_eq!(m3.variant, Variant::M3e);
        let load = || {
            let (m, _) = Model::load(&nn, &checkpoint_path(&dir), None).unwrap();
            copy_ema_to_live(&nn, &m.store).unwrap();
            m
        };
        let (behaviour, online) = (load(), load());
        let items = data::prepare(&samples, &m3, &online.norm, &online.gmm);
        let (_trainer, vars, b) = setup(&nn, &m3, behaviour, &online).unwrap();
        let ctx = Ctx { cfg: &m3, vars: &vars, items: &items, samples: &samples };
        let batch: Vec<usize> = (0..m3.post.batch).collect();
        let d = ctx.prepare(&nn, &b, &batch, 5).unwrap();
        let (s, k) = (m3.post.sources, m3.model.modes);
        assert_eq!(d.reference_slates.len(), batch.len());
        for (j, (slate, choice)) in d.reference_slates.iter().enumerate() {
            // Exactly the clean outputs mu_b of source 0 of each mode (same tape weights, same
            // inputs: agreement to f32 rounding).
            for m in 0..k {
                let row = &d.mu_b[((j * s) * k + m) * ACTION_DIM..((j * s) * k + m + 1) * ACTION_DIM];
                for (a, &b) in slate.actions[m].iter().zip(row) {
                    assert!((a - b as f64).abs() <= 1e-5, "scene {j} mode {m}: {a} vs {b}");
                }
            }
            // And not those of the second source.
            let second = &d.mu_b[((j * s + 1) * k) * ACTION_DIM..((j * s + 1) * k + 1) * ACTION_DIM];
            assert!(slate.actions[0].iter().zip(second).any(|(a, &b)| (a - b as f64).abs() > 1e-4));
            // The pick is ARR's on that slate.
            let tails = b.arr.tails(&nn, &b.model, std::slice::from_ref(slate)).unwrap();
            let pred = b.arr.predict(&nn, &b.model, std::slice::from_ref(slate), &tails).unwrap();
            assert_eq!(*choice, arr_select(&slate.scores, &pred[0]).choice, "scene {j}");
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}
