//! Planning: K candidates per scene from one MeanFlow step at (r, t) = (0, 1) (or N steps of the
//! joint state), their EMA imitation scores, and selection. Scene j's sources (one per mode,
//! and the field source) come from `Rng::stream(seed, j)`, so a plan does not depend on how
//! scenes are batched. Also the field decoder over poses (predicted feasibility).

use super::action::ACTION_DIM;
use super::arr::{ArrChoice, FIELD_FEATURES, Outcome, arr_select, field_features, imitation_choice};
use super::net::{ContextVars, POSE_FEATURES, PlanVars};
use super::obs::Observation;
use super::runtime::Model;
use super::tails::softmax5;
use crate::nn::tape::Compiled;
use crate::nn::tape::gpu::Mode;
use crate::nn::{Nn, NnError, Var};
use crate::scene::sample::{PLAN_STEPS, Pose};
use crate::util::Rng;

/// Salt of the extra field sources of `Planning::run_averaged`.
pub const FIELD_DRAW_SALT: u64 = 0xf1_d2a3;

/// How sources are drawn and how many steps are taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanOptions {
    /// MeanFlow steps from t = 1 to 0 (1: the paper's one-step inference).
    pub steps: usize,
    /// Use the mixture's means instead of one draw per mode.
    pub source_mean: bool,
    pub seed: u64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self { steps: 1, source_mean: false, seed: 0 }
    }
}

/// One scene's candidates.
#[derive(Clone, Debug)]
pub struct Candidates {
    /// K normalized actions.
    pub actions: Vec<[f64; ACTION_DIM]>,
    pub plans: Vec<[Pose; PLAN_STEPS]>,
    /// EMA imitation ranker scores (logits).
    pub scores: Vec<f32>,
    /// The field state after the last step, [8 D] (empty without a field).
    pub field: Vec<f32>,
    /// The scene context X [context] the candidates were generated from.
    pub context: Vec<f32>,
}

impl Candidates {
    /// The imitation ranker's pick: the highest score (the first on ties).
    pub fn imitation_choice(&self) -> usize {
        imitation_choice(&self.scores)
    }
}

/// The one-hot modes of `rows` scenes' K candidates [rows K, K]: candidate m of every scene
/// is mode m.
pub fn mode_onehots(rows: usize, k: usize) -> Vec<f32> {
    let mut modes = vec![0f32; rows * k * k];
    for (i, m) in modes.chunks_mut(k).enumerate() {
        m[i % k] = 1.0;
    }
    modes
}

/// Writes the context inputs of `obs` (padded by repeating the last) into `g`.
pub fn write_context(nn: &Nn, g: &Compiled, v: &ContextVars, obs: &[&Observation], rows: usize) -> Result<(), NnError> {
    let pick = |i: usize| obs[i.min(obs.len() - 1)];
    let cat = |f: &dyn Fn(&Observation) -> &Vec<f32>| -> Vec<f32> {
        (0..rows).flat_map(|i| f(pick(i)).iter().copied()).collect()
    };
    g.write(nn, v.ego, &cat(&|o| &o.ego))?;
    g.write(nn, v.agents, &cat(&|o| &o.agents))?;
    g.write(nn, v.agent_mask, &cat(&|o| &o.agent_mask))?;
    g.write(nn, v.lanes, &cat(&|o| &o.lanes))?;
    g.write(nn, v.lane_mask, &cat(&|o| &o.lane_mask))?;
    g.write(nn, v.boundary, &cat(&|o| &o.boundary))?;
    g.write(nn, v.boundary_mask, &cat(&|o| &o.boundary_mask))
}

/// The planning tape compiled for `rows` scenes.
pub struct Planning {
    tape: Compiled,
    vars: PlanVars,
    rows: usize,
}

impl Planning {
    pub fn new(nn: &Nn, model: &Model, rows: usize) -> Result<Self, NnError> {
        let (t, vars) = model.planner.plan_tape(rows);
        let t = t.finish()?;
        let tape = Compiled::compile(nn, &t, &model.store, Mode::Forward, &|_| false, 1)?;
        Ok(Self { tape, vars, rows })
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Candidates for `scenes` (at most `rows`): (observation, scene index for the sources).
    pub fn run(
        &self,
        nn: &Nn,
        model: &Model,
        scenes: &[(&Observation, u64)],
        opts: PlanOptions,
    ) -> Result<Vec<Candidates>, NnError> {
        assert!(!scenes.is_empty() && scenes.len() <= self.rows, "1..=rows scenes per batch");
        let (k, d) = (model.planner.k(), model.planner.d());
        let fd = PLAN_STEPS * d;
        // Sources per scene: the field's, then one per mode.
        let mut field = vec![0f32; scenes.len() * fd];
        let mut action = vec![0f32; scenes.len() * k * ACTION_DIM];
        for (i, &(_, index)) in scenes.iter().enumerate() {
            let mut rng = Rng::stream(opts.seed, index);
            for x in &mut field[i * fd..(i + 1) * fd] {
                *x = rng.normal_f32();
            }
            for m in 0..k {
                let a = if opts.source_mean { model.gmm.mean(m).to_vec() } else { model.gmm.sample(m, &mut rng) };
                let o = (i * k + m) * ACTION_DIM;
                for (dst, src) in action[o..o + ACTION_DIM].iter_mut().zip(&a) {
                    *dst = *src as f32;
                }
            }
        }
        let obs: Vec<&Observation> = scenes.iter().map(|s| s.0).collect();
        self.run_from(nn, model, &obs, &field, &action, opts.steps)
    }

    /// `run` with each scene's actions (and imitation scores, field endpoints) averaged over
    /// `draws` field sources, the action sources held: draw 0 is `run`'s own field source, draw
    /// d > 0 comes from `Rng::stream(seed ^ FIELD_DRAW_SALT ^ d, scene)`. A study of how much
    /// the one-step action depends on F_1 (docs/RESULTS.md), not the paper's inference.
    pub fn run_averaged(
        &self,
        nn: &Nn,
        model: &Model,
        scenes: &[(&Observation, u64)],
        opts: PlanOptions,
        draws: usize,
    ) -> Result<Vec<Candidates>, NnError> {
        let mut acc = self.run(nn, model, scenes, opts)?;
        if draws <= 1 || !model.cfg().variant.has_field() {
            return Ok(acc);
        }
        let (k, fd) = (model.planner.k(), PLAN_STEPS * model.planner.d());
        // The action sources of `run`: its field draw comes first in each scene's stream.
        let mut action = vec![0f32; scenes.len() * k * ACTION_DIM];
        for (i, &(_, index)) in scenes.iter().enumerate() {
            let mut rng = Rng::stream(opts.seed, index);
            (0..fd).for_each(|_| {
                rng.normal_f32();
            });
            for m in 0..k {
                let a = if opts.source_mean { model.gmm.mean(m).to_vec() } else { model.gmm.sample(m, &mut rng) };
                let o = (i * k + m) * ACTION_DIM;
                for (dst, src) in action[o..o + ACTION_DIM].iter_mut().zip(&a) {
                    *dst = *src as f32;
                }
            }
        }
        let obs: Vec<&Observation> = scenes.iter().map(|s| s.0).collect();
        for d in 1..draws as u64 {
            let field: Vec<f32> = scenes
                .iter()
                .flat_map(|&(_, index)| {
                    let mut rng = Rng::stream(opts.seed ^ FIELD_DRAW_SALT ^ d, index);
                    (0..fd).map(move |_| rng.normal_f32())
                })
                .collect();
            let c = self.run_from(nn, model, &obs, &field, &action, opts.steps)?;
            for (a, b) in acc.iter_mut().zip(c) {
                for (x, y) in a.actions.iter_mut().zip(&b.actions) {
                    x.iter_mut().zip(y).for_each(|(p, q)| *p += q);
                }
                a.scores.iter_mut().zip(&b.scores).for_each(|(p, q)| *p += q);
                a.field.iter_mut().zip(&b.field).for_each(|(p, q)| *p += q);
            }
        }
        let n = draws as f64;
        for c in &mut acc {
            c.actions.iter_mut().flatten().for_each(|x| *x /= n);
            c.scores.iter_mut().for_each(|x| *x /= n as f32);
            c.field.iter_mut().for_each(|x| *x /= n as f32);
            c.plans = c.actions.iter().map(|a| model.norm.poses(a)).collect();
        }
        Ok(acc)
    }

    /// Candidates from given sources: `field` [scenes, 8 D] (ignored without a field) and
    /// `action` [scenes K, 24] (mode m of scene i at row i K + m), `steps` MeanFlow steps.
    pub fn run_from(
        &self,
        nn: &Nn,
        model: &Model,
        obs: &[&Observation],
        field: &[f32],
        action: &[f32],
        steps: usize,
    ) -> Result<Vec<Candidates>, NnError> {
        assert!(!obs.is_empty() && obs.len() <= self.rows, "1..=rows scenes per batch");
        let (r, k, d) = (self.rows, model.planner.k(), model.planner.d());
        let fd = PLAN_STEPS * d;
        let n_scenes = obs.len();
        assert_eq!(action.len(), n_scenes * k * ACTION_DIM, "one action source per scene and mode");
        let g = &self.tape;
        let v = &self.vars;
        write_context(nn, g, &v.ctx, obs, r)?;
        g.write(nn, v.mode, &mode_onehots(r, k))?;
        // Padding rows repeat the last scene's sources.
        let pad = |src: &[f32], per: usize| -> Vec<f32> {
            (0..r)
                .flat_map(|i| src[i.min(n_scenes - 1) * per..(i.min(n_scenes - 1) + 1) * per].iter().copied())
                .collect()
        };
        let mut action = pad(action, k * ACTION_DIM);
        let mut field = if v.field.is_some() {
            assert_eq!(field.len(), n_scenes * fd, "one field source per scene");
            pad(field, fd)
        } else {
            Vec::new()
        };
        let n = steps.max(1);
        let h = 1.0 / n as f32;
        g.write(nn, v.h, &vec![h; r])?;
        g.write(nn, v.h_k, &vec![h; r * k])?;
        for step in (1..=n).rev() {
            let t = step as f32 / n as f32;
            g.write(nn, v.t, &vec![t; r])?;
            g.write(nn, v.t_k, &vec![t; r * k])?;
            g.write(nn, v.action, &action)?;
            if let Some(f) = v.field {
                g.write(nn, f, &field)?;
            }
            g.submit(nn, 0);
            action = g.read(nn, v.action_next)?;
            if let Some(f) = v.field_next {
                field = g.read(nn, f)?;
            }
        }
        let scores = g.read(nn, v.score)?;
        let x = g.read(nn, v.context)?;
        let cw = model.cfg().model.context;
        Ok((0..n_scenes)
            .map(|i| {
                let actions: Vec<[f64; ACTION_DIM]> =
                    (0..k).map(|m| std::array::from_fn(|j| action[(i * k + m) * ACTION_DIM + j] as f64)).collect();
                let plans = actions.iter().map(|a| model.norm.poses(a)).collect();
                Candidates {
                    actions,
                    plans,
                    scores: scores[i * k..(i + 1) * k].to_vec(),
                    field: if v.field.is_some() { field[i * fd..(i + 1) * fd].to_vec() } else { Vec::new() },
                    context: x[i * cw..(i + 1) * cw].to_vec(),
                }
            })
            .collect())
    }
}

/// The outcome ranker at planning time (variant m2): the predicted field read at every
/// candidate's poses (the decoder's tails), then γ^g, γ^TTC, γ^EP per candidate (EMA weights).
/// The field features are the same host computation training feeds the ranker.
pub struct OutcomePredictor {
    decoder: FieldDecoder,
    tape: Compiled,
    x: Var,
    c: Var,
    tails: Option<Var>,
    gamma: Var,
    scenes: usize,
}

impl OutcomePredictor {
    /// For batches of up to `scenes` scenes; None when the model has no outcome ranker.
    pub fn new(nn: &Nn, model: &Model, scenes: usize) -> Result<Option<Self>, NnError> {
        let k = model.planner.k();
        let Some((t, x, c, tails, gamma)) = model.planner.outcome_tape(scenes * k) else {
            return Ok(None);
        };
        let tape = Compiled::compile(nn, &t.finish()?, &model.store, Mode::Forward, &|_| false, 1)?;
        let decoder = FieldDecoder::new(nn, model, scenes * PLAN_STEPS, k)?;
        Ok(Some(Self { decoder, tape, x, c, tails, gamma, scenes }))
    }

    /// Field features [K][32] of every scene's candidates (any number of scenes, decoded in
    /// batches of `scenes`): slice τ of the scene's field endpoint decoded at each candidate's
    /// pose τ.
    pub fn tails(
        &self,
        nn: &Nn,
        model: &Model,
        cands: &[Candidates],
    ) -> Result<Vec<Vec<[f32; FIELD_FEATURES]>>, NnError> {
        let mut out = Vec::with_capacity(cands.len());
        for part in cands.chunks(self.scenes) {
            out.extend(self.tails_batch(nn, model, part)?);
        }
        Ok(out)
    }

    fn tails_batch(
        &self,
        nn: &Nn,
        model: &Model,
        cands: &[Candidates],
    ) -> Result<Vec<Vec<[f32; FIELD_FEATURES]>>, NnError> {
        let (k, d) = (model.planner.k(), model.planner.d());
        let pick = |i: usize| &cands[i.min(cands.len() - 1)];
        let mut f = Vec::with_capacity(self.scenes * PLAN_STEPS * d);
        let mut poses = Vec::with_capacity(self.scenes * PLAN_STEPS * k);
        for i in 0..self.scenes {
            let c = pick(i);
            assert_eq!(c.field.len(), PLAN_STEPS * d, "the outcome ranker reads the field endpoint");
            f.extend_from_slice(&c.field);
            for step in 0..PLAN_STEPS {
                poses.extend((0..k).map(|m| c.plans[m][step]));
            }
        }
        let p = self.decoder.probabilities(nn, &f, &poses)?;
        Ok((0..cands.len())
            .map(|i| {
                (0..k)
                    .map(|m| {
                        let per: Vec<[f32; 5]> =
                            (0..PLAN_STEPS).map(|step| p[(i * PLAN_STEPS + step) * k + m]).collect();
                        field_features(&per)
                    })
                    .collect()
            })
            .collect())
    }

    /// Predicted outcomes of every scene's K candidates (any number of scenes), given their
    /// field features.
    pub fn predict(
        &self,
        nn: &Nn,
        model: &Model,
        cands: &[Candidates],
        tails: &[Vec<[f32; FIELD_FEATURES]>],
    ) -> Result<Vec<Vec<Outcome>>, NnError> {
        assert_eq!(tails.len(), cands.len(), "field features for every scene");
        let mut out = Vec::with_capacity(cands.len());
        for (part, t) in cands.chunks(self.scenes).zip(tails.chunks(self.scenes)) {
            out.extend(self.predict_batch(nn, model, part, t)?);
        }
        Ok(out)
    }

    fn predict_batch(
        &self,
        nn: &Nn,
        model: &Model,
        cands: &[Candidates],
        tails: &[Vec<[f32; FIELD_FEATURES]>],
    ) -> Result<Vec<Vec<Outcome>>, NnError> {
        let k = model.planner.k();
        let pick = |i: usize| i.min(cands.len() - 1);
        let (mut x, mut c, mut ft) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..self.scenes {
            let j = pick(i);
            for m in 0..k {
                x.extend_from_slice(&cands[j].context);
                c.extend(cands[j].actions[m].iter().map(|&v| v as f32));
                ft.extend_from_slice(&tails[j][m]);
            }
        }
        self.tape.write(nn, self.x, &x)?;
        self.tape.write(nn, self.c, &c)?;
        if let Some(t) = self.tails {
            self.tape.write(nn, t, &ft)?;
        }
        self.tape.submit(nn, 0);
        let g = self.tape.read(nn, self.gamma)?;
        Ok((0..cands.len())
            .map(|i| (0..k).map(|m| Outcome::from_gamma(&g[(i * k + m) * 3..(i * k + m + 1) * 3])).collect())
            .collect())
    }

    /// ARR's choice per scene (`plan --select arr`), any number of scenes.
    pub fn select(&self, nn: &Nn, model: &Model, cands: &[Candidates]) -> Result<Vec<ArrChoice>, NnError> {
        let tails = self.tails(nn, model, cands)?;
        let pred = self.predict(nn, model, cands, &tails)?;
        Ok(cands.iter().zip(&pred).map(|(c, p)| arr_select(&c.scores, p)).collect())
    }
}

/// phi(q) of a pose.
pub fn pose_features(p: &Pose) -> [f32; POSE_FEATURES] {
    let s = super::obs::POS_SCALE;
    [(p.x / s) as f32, (p.y / s) as f32, p.heading.sin() as f32, p.heading.cos() as f32]
}

/// The field decoder over `per` poses for each of `rows` field slices.
pub struct FieldDecoder {
    tape: Compiled,
    f: Var,
    q: Var,
    z: Var,
    rows: usize,
    per: usize,
}

impl FieldDecoder {
    pub fn new(nn: &Nn, model: &Model, rows: usize, per: usize) -> Result<Self, NnError> {
        let (t, f, q, z) = model.planner.decode_tape(rows, per);
        let tape = Compiled::compile(nn, &t.finish()?, &model.store, Mode::Forward, &|_| false, 1)?;
        Ok(Self { tape, f, q, z, rows, per })
    }

    /// Class probabilities [rows per, 5] of slices `f` [rows, D] at poses [rows per].
    pub fn probabilities(&self, nn: &Nn, f: &[f32], poses: &[Pose]) -> Result<Vec<[f32; 5]>, NnError> {
        assert_eq!(poses.len(), self.rows * self.per, "one pose per decoder row");
        self.tape.write(nn, self.f, f)?;
        let q: Vec<f32> = poses.iter().flat_map(pose_features).collect();
        self.tape.write(nn, self.q, &q)?;
        self.tape.submit(nn, 0);
        let z = self.tape.read(nn, self.z)?;
        Ok(z.chunks(5).map(softmax5).collect())
    }
}
