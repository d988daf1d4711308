//! Pareto-ReinFlow post-training (paper section IV-E): variant m3 from an m2 run (m3e from m2e).
//!
//! The behaviour policy is the source checkpoint's EMA weights (what the source plans with),
//! fixed for the whole run, with the exploration scale sigma_b = `post.sigma0`; the online
//! policy starts as a copy of it. Per update, for each of R scenes:
//! 1. sources: one field state, `post.sources` action sources per mode; the behaviour means
//!    mu_b of every (source, mode) from that field state;
//! 2. the reference: the frozen ARR's pick among the first clean set of K candidates (the clean
//!    one-step outputs of the first source of every mode: the paper's rule);
//! 3. 2K exploratory actions: each mu_b with its xy increments perturbed by sigma_b (.) eps; the
//!    exact evaluator on the 2K plans and the reference, safety-first relative feedback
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
use super::epochs::{self, Schedule, Step};
use super::error::TrainError;
use super::pareto::{Feedback, advantages};
use super::run_dir::RunDir;
use super::{Event, Summary, split};
use crate::eval::slate::score_slates;
use crate::model::action::ACTION_DIM;
use crate::model::config::{Config, Variant};
use crate::model::net::{PostVars, groups};
use crate::model::obs::Observation;
use crate::model::plan::{Candidates, mode_onehots, write_context};
use crate::model::proxy::{XY_COORDS, explore, xy_of};
use crate::model::runtime::{Model, Progress, copy_ema_to_live};
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::ops::policy::{GaussianBounds, PPO_EPS, reference};
use crate::nn::tape::Compiled;
use crate::nn::tape::gpu::Mode;
use crate::nn::{AdamWConfig, GroupSetting, Nn, NnError, OptimConfig, Trainer};
use crate::scene::Sample;
use crate::scene::sample::{PLAN_STEPS, Pose};
use crate::util::Rng;

/// Salts of post-training's random streams.
mod salt {
    pub const ORDER: u64 = 0x6_0000;
    pub const STEP: u64 = 0x6_1000;
}

/// The names of the columns post-training logs (the objective, then its diagnostics: `dmu` is
/// the mean |mu_theta - mu_b| over the batch's explored xy coordinates, in normalised units:
/// how far the online policy has moved from the behaviour one).
pub const COLUMNS: [&str; 8] = ["ppo", "adv_mean", "active", "clip", "dmu", "ref_pdms", "explore_pdms", "sigma"];

/// The source checkpoint of a post-training run, checked: a regular file, a resumable m2 (or
/// m2e) run's ([`check_source`]), trained on `scenes` (its run's scene digest); its config.
pub fn read_source(source: &std::path::Path, scenes: &std::path::Path) -> Result<Config, TrainError> {
    RunDir::check_regular(source)?;
    let cfg = Model::read_config(source)?;
    check_source(&cfg, source)?;
    if let Some(dir) = source.parent() {
        RunDir::new(if dir.as_os_str().is_empty() { std::path::Path::new(".") } else { dir })
            .check_source_scenes(scenes)?;
    }
    Ok(cfg)
}

/// Checks that `source` can be post-trained: a planner checkpoint of variant m2 (or m2e).
pub fn check_source(cfg: &Config, source: &Path) -> Result<(), TrainError> {
    match cfg.variant {
        v if v.post_target().is_some() => Ok(()),
        v if v.post_trained() => Err(TrainError::AlreadyPostTrained {
            path: source.to_path_buf(),
            variant: v.name(),
            from: v.post_source().map_or("m2", |s| s.name()),
        }),
        v => Err(TrainError::NoArrReference { path: source.to_path_buf(), variant: v.name() }),
    }
}

/// The m3 configuration of an m2 source (m3e of m2e): its own, the post-trained variant, then
/// `--set` overrides.
pub fn resolve(source: &Config, sets: &[String]) -> Result<Config, TrainError> {
    let target = source.variant.post_target().unwrap_or(Variant::M3);
    let mut all = vec![format!("variant=\"{}\"", target.name())];
    all.extend(sets.iter().cloned());
    let cfg = Config::resolve(None, Some(&source.to_toml()), &all)?;
    if cfg.model != source.model || cfg.obs != source.obs {
        return Err(TrainError::PostSizesFixed);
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
struct Batch {
    field: Vec<f32>,
    action: Vec<f32>,
    /// The behaviour means mu_b [R' K, 24] (row (j s + source) K + m).
    mu_b: Vec<f32>,
    /// Per scene: the first clean set of K candidates and the index ARR picked as reference
    /// (kept for the reference-rule test to check against mu_b).
    #[cfg_attr(not(test), allow(dead_code))]
    reference_slates: Vec<(Candidates, usize)>,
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
    tape: Compiled,
    /// ARR on the behaviour model's slates.
    selection: Selection,
}

/// Post-training of the online model on the training split `samples` against the fixed
/// behaviour side.
pub struct Post<'a> {
    cfg: &'a Config,
    online: Model,
    trainer: Trainer,
    vars: PostVars,
    behaviour: Behaviour,
    items: Vec<Item>,
    samples: &'a [Sample],
    /// The last update's host data (its clip fraction is reported) and the sums of
    /// (mean advantage, active share, reference PDMS, explored PDMS) over the updates since
    /// the last report.
    last: Option<Batch>,
    acc: [f64; 4],
    count: usize,
}

impl<'a> Post<'a> {
    /// The online trainer, the tape's variables and the behaviour side, for `cfg.post.batch`
    /// scenes, at optimizer step `step`.
    fn new(
        nn: &Nn,
        cfg: &'a Config,
        behaviour: Model,
        online: Model,
        samples: &'a [Sample],
        step: u64,
    ) -> Result<Self, TrainError> {
        let r = cfg.post.batch;
        let items = data::prepare(samples, cfg, &online.norm, &online.gmm);
        let (tape, vars) = online.planner.post_tape(r * cfg.post.sources);
        let tape = tape.finish()?;
        let history = cfg.post.log_every.max(1) * 2;
        let mut trainer = Trainer::new(nn, &tape, &online.store, optim(cfg), history)?;
        trainer.step = step;
        let behaviour = Behaviour {
            tape: Compiled::compile(nn, &tape, &behaviour.store, Mode::Forward, &|_| false, 1)?,
            selection: Selection::new(nn, &behaviour, SelectOptions::of(behaviour.cfg().variant, cfg.seed, r))?,
            model: behaviour,
        };
        Ok(Self { cfg, online, trainer, vars, behaviour, items, samples, last: None, acc: [0.0; 4], count: 0 })
    }

    /// Writes the scene rows (each scene repeated `sources` times) and the constant clock.
    fn write_common(
        &self,
        nn: &Nn,
        g: &Compiled,
        batch: &[usize],
        field: &[f32],
        action: &[f32],
    ) -> Result<(), NnError> {
        let v = &self.vars;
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
    fn prepare(&self, nn: &Nn, batch: &[usize], step: u64) -> Result<Batch, TrainError> {
        let (cfg, v, b) = (self.cfg, &self.vars, &self.behaviour);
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
        self.write_common(nn, &b.tape, batch, &field, &action)?;
        b.tape.write(nn, v.explored, &vec![0.0; n * XY_COORDS])?;
        b.tape.write(nn, v.logp_b, &vec![0.0; n])?;
        b.tape.write(nn, v.adv, &vec![0.0; n])?;
        b.tape.submit(nn, 0);
        let mu = b.tape.read(nn, v.mu)?;
        // 2. The references: the frozen ARR's pick among the first clean set of K candidates of
        // each scene (its field state and the first source of every mode, one behaviour step).
        let obs: Vec<&Observation> = batch.iter().map(|&i| &self.items[i].obs).collect();
        let per_scene = s * k * ACTION_DIM;
        let first_field: Vec<f32> =
            (0..batch.len()).flat_map(|j| field[j * s * fd..j * s * fd + fd].to_vec()).collect();
        let first_action: Vec<f32> =
            (0..batch.len()).flat_map(|j| action[j * per_scene..j * per_scene + k * ACTION_DIM].to_vec()).collect();
        let slate = b.selection.planning().run_from(nn, &b.model, &obs, &first_field, &first_action, 1)?;
        let refs: Vec<&Sample> = batch.iter().map(|&i| &self.samples[i]).collect();
        let picks = b.selection.choose(nn, &b.model, Selector::Arr, &slate, &refs)?;
        let references: Vec<[Pose; PLAN_STEPS]> = slate.iter().zip(&picks.chosen).map(|(c, &a)| c.plans[a]).collect();
        let reference_slates: Vec<(Candidates, usize)> = slate.into_iter().zip(picks.chosen).collect();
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
        b.tape.write(nn, v.explored, &explored)?;
        b.tape.submit(nn, 0);
        let logp_b = b.tape.read(nn, v.logp)?;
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
        let scores = score_slates(&refs, 0, |j| plans[j].clone())?;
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

    /// One update after the host work: the inputs written and the step submitted.
    fn update(&mut self, nn: &Nn, batch: &[usize], d: &Batch, lr: f32) -> Result<(), NnError> {
        let v = &self.vars;
        self.write_common(nn, &self.trainer.tape, batch, &d.field, &d.action)?;
        self.trainer.tape.write(nn, v.explored, &d.explored)?;
        self.trainer.tape.write(nn, v.logp_b, &d.logp_b)?;
        self.trainer.tape.write(nn, v.adv, &d.adv)?;
        self.trainer.submit(nn, lr);
        Ok(())
    }
}

impl Step for Post<'_> {
    fn model(&self) -> &Model {
        &self.online
    }

    fn position(&self) -> u64 {
        self.trainer.step
    }

    fn columns(&self) -> Vec<String> {
        COLUMNS.iter().map(|s| s.to_string()).collect()
    }

    /// The objective is also the "total" column; a linear plot, since advantages go negative.
    fn plot(&self) -> (&'static str, bool) {
        ("post-training: objective, advantages, shares, PDMS (x100), sigma", false)
    }

    fn step(&mut self, nn: &Nn, epoch: u64, batch: &[usize], events: &mut dyn FnMut(Event)) -> Result<f32, TrainError> {
        events(Event::Phase("exploring and scoring"));
        let _ = epoch;
        let d = self.prepare(nn, batch, self.trainer.step)?;
        let lr = self.cfg.post.lr as f32;
        self.update(nn, batch, &d, lr)?;
        for (a, x) in self.acc.iter_mut().zip([d.adv_mean, d.active, d.ref_pdms, d.explore_pdms]) {
            *a += x;
        }
        self.count += 1;
        self.last = Some(d);
        Ok(lr)
    }

    fn report(&mut self, nn: &Nn, since: u64) -> Result<Vec<(String, f32)>, TrainError> {
        let rows = self.trainer.read_losses(nn)?;
        let recent: Vec<&(u64, Vec<f32>)> = rows.iter().filter(|x| x.0 > since).collect();
        let ppo = recent.iter().map(|x| x.1[0]).sum::<f32>() / recent.len().max(1) as f32;
        // The clip fraction of this step's batch (its ratio before the update).
        let d = self.last.as_ref().expect("a report follows an update");
        let logp = self.trainer.tape.read(nn, self.vars.logp)?;
        let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let clip = reference::clip_fraction(&f64s(&logp), &f64s(&d.logp_b), &f64s(&d.adv), PPO_EPS as f64);
        let dmu = mean_xy_gap(&self.trainer.tape.read(nn, self.vars.mu)?, &d.mu_b);
        let sigma = read_sigma(nn, &self.online)?;
        let (acc, c) = (self.acc, self.count.max(1) as f64);
        let mut means: Vec<(String, f32)> = COLUMNS
            .iter()
            .zip([ppo as f64, acc[0] / c, acc[1] / c, clip, dmu, acc[2] / c, acc[3] / c, sigma])
            .map(|(n, v)| (n.to_string(), v as f32))
            .collect();
        means.push(("total".into(), ppo));
        self.acc = [0.0; 4];
        self.count = 0;
        Ok(means)
    }
}

/// Seconds per post-training update (median of `reps` after one warm-up: the references,
/// exploration, exact scoring and the step) for an m2 configuration `m2`, on a fresh model
/// and the first scenes of `samples`: what `ablate` estimates m3 with.
pub fn time_updates(nn: &Nn, samples: &[Sample], m2: &Config, reps: usize) -> Result<f64, TrainError> {
    let cfg = resolve(m2, &[])?;
    let need = cfg.post.batch.max(m2.model.modes);
    if samples.len() < need {
        return Err(TrainError::TooFewToTime { what: "timing an update", need });
    }
    let (norm, gmm) = data::fit_source(samples, m2)?;
    let fresh = || Model::new(nn, m2, gmm.clone(), norm.clone());
    let mut post = Post::new(nn, &cfg, fresh()?, fresh()?, samples, 0)?;
    let batch: Vec<usize> = (0..cfg.post.batch).collect();
    let mut times = Vec::with_capacity(reps);
    for i in 0..=reps {
        let t = Instant::now();
        post.step(nn, 0, &batch, &mut |_| {})?;
        nn.ctx.wait()?;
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
) -> Result<Summary, TrainError> {
    let started = Instant::now();
    if !cfg.variant.post_trained() {
        return Err(TrainError::PostNotM3);
    }
    let (train_set, val_set) = split(samples, cfg.train.val_scenes);
    let r = cfg.post.batch;
    if train_set.len() < r {
        return Err(TrainError::TooFewPostScenes { train: train_set.len(), val: val_set.len(), batch: r });
    }
    let (behaviour, _) = Model::load(nn, source, None)?;
    check_source(behaviour.cfg(), source)?;
    let target = behaviour.cfg().variant.post_target();
    if target != Some(cfg.variant) {
        return Err(TrainError::PostTargetMismatch {
            path: source.to_path_buf(),
            from: behaviour.cfg().variant.name(),
            target: target.map_or("-", |v| v.name()),
            asked: cfg.variant.name(),
        });
    }
    if behaviour.cfg().model != cfg.model || behaviour.cfg().obs != cfg.obs {
        return Err(TrainError::SourceSizes(source.to_path_buf()));
    }
    // The behaviour policy is what the source plans with: its EMA weights.
    copy_ema_to_live(nn, &behaviour.store)?;
    set_scale(nn, &behaviour, cfg.post.sigma0)?;
    let run = RunDir::new(out);
    let (online, progress) = if resume {
        super::check_resumable(&run.checkpoint())?;
        Model::load(nn, &run.checkpoint(), Some(cfg))?
    } else {
        let (mut m, _) = Model::load(nn, source, None)?;
        copy_ema_to_live(nn, &m.store)?;
        m.planner.cfg = cfg.clone();
        set_scale(nn, &m, cfg.post.sigma0)?;
        // A new optimizer: AdamW's moments start from zero.
        let zeros = vec![0f32; m.store.len()];
        m.store.m.write(&nn.ctx, &zeros)?;
        m.store.v.write(&nn.ctx, &zeros)?;
        (m, Progress::default())
    };
    if online.gmm.to_flat() != behaviour.gmm.to_flat() {
        return Err(TrainError::NotFromSource { run: run.checkpoint(), source_run: source.to_path_buf() });
    }
    let mut post = Post::new(nn, cfg, behaviour, online, train_set, progress.step)?;
    let schedule = Schedule {
        train: train_set,
        val: val_set,
        batch: r,
        epochs: cfg.post.epochs as u64,
        log_every: cfg.post.log_every as u64,
        order_seed: cfg.seed ^ salt::ORDER,
        seed: cfg.seed,
        progress,
        resume,
        stop_after,
        started,
    };
    epochs::run(nn, &mut post, schedule, &run, events)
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
            let (m, _) = Model::load(&nn, &RunDir::new(&dir).checkpoint(), None).unwrap();
            copy_ema_to_live(&nn, &m.store).unwrap();
            m
        };
        let post = Post::new(&nn, &m3, load(), load(), &samples, 0).unwrap();
        let batch: Vec<usize> = (0..m3.post.batch).collect();
        let d = post.prepare(&nn, &batch, 5).unwrap();
        let (s, k) = (m3.post.sources, m3.model.modes);
        assert_eq!(d.reference_slates.len(), batch.len());
        let b = &post.behaviour;
        for (j, (slate, choice)) in d.reference_slates.iter().enumerate() {
            // Exactly the clean outputs mu_b of source 0 of each mode (same weights and inputs,
            // two tapes: agreement to f32 rounding).
            for m in 0..k {
                let row = &d.mu_b[((j * s) * k + m) * ACTION_DIM..((j * s) * k + m + 1) * ACTION_DIM];
                for (a, &b) in slate.actions[m].iter().zip(row) {
                    assert!((a - b as f64).abs() <= 1e-5, "scene {j} mode {m}: {a} vs {b}");
                }
            }
            // Not those of the second source.
            let second = &d.mu_b[((j * s + 1) * k) * ACTION_DIM..((j * s + 1) * k + 1) * ACTION_DIM];
            assert!(slate.actions[0].iter().zip(second).any(|(a, &b)| (a - b as f64).abs() > 1e-4));
            // The pick is ARR's on that slate.
            let p = b.selection.outcomes().unwrap();
            let tails = p.tails(&nn, &b.model, std::slice::from_ref(slate)).unwrap();
            let pred = p.predict(&nn, &b.model, std::slice::from_ref(slate), &tails).unwrap();
            assert_eq!(*choice, arr_select(&slate.scores, &pred[0]).choice, "scene {j}");
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}
