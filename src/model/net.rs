//! The FeasibleFlow networks, written once on the nn tape, and the three tapes built from them:
//! the supervised training step, one planning step, and the field decoder over query poses.
//!
//! Shape letters: B samples of a training batch, R scenes of a planning batch, K modes, D field
//! slice width (F is 8 x D per sample), Qe encoder queries per step, Qd decoder queries per step,
//! P semantic points per sample.
//!
//! - scene context X = fuse([ego MLP, agents, lanes, boundary set encoders]) (obs.rs features);
//! - BEV semantic head: (X, point) -> 3 logits; cross-entropy;
//! - field codec: DeepSets encoder over [phi(q), onehot(c)] with mean pooling per step and a
//!   final LayerNorm -> f_tau; implicit decoder (f_tau, phi(q)) -> 5 logits, CE / ln 5; the
//!   encoder's EMA copy gives the stop-gradient endpoint F_0;
//! - field velocity u_F(F_t, emb t, emb (t - r), X) and field condition h(F);
//! - action velocity u_A(A_t, h, emb t, emb (t - r), X, onehot m);
//! - imitation ranker (X, candidate, onehot m) -> logit; focal BCE on the min-ADE candidate.
//!
//! The MeanFlow targets: y_s = sg(V_s - (t - r) J_s), J_s the output tangent along (V_F, V_A,
//! dr = 0, dt = 1), computed with the L1 loss in one kernel (tape `meanflow_loss`); the action's passes through h(F_t + e V_F) for the joint variants (the cross
//! term), while `static` feeds h the detached one-step endpoint (no tangent) and `m0` has no h.

use super::action::ACTION_DIM;
use super::arr::{FIELD_FEATURES, OutcomeRanker, RankInputs, RankWeights};
use super::config::{Config, Variant};
use super::obs::{AGENT_FEATURES, BOUNDARY_FEATURES, EGO_FEATURES, SEM_CLASSES, lane_features};
use super::proxy::{XY_COORDS, xy_columns};
use crate::feasibility::NUM_CLASSES;
use crate::nn::ops::embed::Embedding;
use crate::nn::ops::norm::LayerNorm;
use crate::nn::ops::policy::{GaussianBounds, PPO_EPS};
use crate::nn::{Activation, Mlp, MlpOptions, ParamId, ParamLayout, SetEncoder, Tape, Var, Weights};
use crate::scene::sample::PLAN_STEPS;
use crate::util::Rng;

/// phi(q) = [x / 32, y / 32, sin psi, cos psi].
pub const POSE_FEATURES: usize = 4;
/// The encoder's element: phi(q) and the one-hot class.
pub const QUERY_FEATURES: usize = POSE_FEATURES + NUM_CLASSES;

/// Parameter groups (the optimizer's units: learning rate, freezing, EMA).
pub mod groups {
    pub const CONTEXT: &str = "context";
    pub const ENCODER: &str = "codec.encoder";
    pub const DECODER: &str = "codec.decoder";
    pub const FIELD: &str = "field";
    pub const ACTION: &str = "action";
    pub const RANKER: &str = "ranker";
    /// Pareto-ReinFlow's exploration scale (m2 carries it frozen at post.sigma0; m3 trains it).
    pub const SCALE: &str = "scale";
}

/// The field codec.
#[derive(Clone, Debug)]
pub struct Codec {
    pub enc: SetEncoder,
    pub enc_norm: LayerNorm,
    pub dec: Mlp,
}

/// Every network of the planner.
#[derive(Clone, Debug)]
pub struct Planner {
    pub cfg: Config,
    pub ego: Mlp,
    pub agents: SetEncoder,
    pub lanes: SetEncoder,
    pub boundary: SetEncoder,
    pub fuse: Mlp,
    pub sem: Mlp,
    pub codec: Option<Codec>,
    pub field_flow: Option<Mlp>,
    pub field_cond: Option<Mlp>,
    pub action_flow: Mlp,
    pub imitation: Mlp,
    /// The outcome ranker (variant m2): γ^g, γ^TTC, γ^EP from X, the candidate and the field's
    /// tails at the candidate's poses.
    pub outcome: Option<OutcomeRanker>,
    /// The proxy policy's exploration scale s [16] (sigma = bounded sigmoid of s), with the
    /// outcome ranker: inference never reads it.
    pub scale: Option<ParamId>,
    pub time: Embedding,
}

/// The post-training tape (Pareto-ReinFlow) over R' scene rows of K candidates.
#[derive(Clone, Debug)]
pub struct PostVars {
    pub ctx: ContextVars,
    /// F_1 [R', 8 D], A_1 [R' K, 24], modes [R' K, K], t and t - r per candidate [R' K] (1).
    pub field: Var,
    pub action: Var,
    pub mode: Var,
    pub t_k: Var,
    pub h_k: Var,
    /// t = t - r = 1 per scene row [R', 1] (endpoint-aware variants: the field velocity's clock).
    pub t_row: Option<Var>,
    /// The explored xy increments [R' K, 16], the behaviour log-probabilities and advantages
    /// [R' K, 1] (constants).
    pub explored: Var,
    pub logp_b: Var,
    pub adv: Var,
    /// Outputs: mu = A_1 - u_A (the clean one-step action) and log pi(explored | mu, sigma).
    pub mu: Var,
    pub logp: Var,
}

/// Inputs of the scene context for `rows` samples.
#[derive(Clone, Copy, Debug)]
pub struct ContextVars {
    pub ego: Var,
    pub agents: Var,
    pub agent_mask: Var,
    pub lanes: Var,
    pub lane_mask: Var,
    pub boundary: Var,
    pub boundary_mask: Var,
}

/// The training tape's inputs and the outputs tests look at.
#[derive(Clone, Copy, Debug)]
pub struct TrainVars {
    pub ctx: ContextVars,
    /// [B P, 2], [B P, 1] labels, [B P, 1] weights.
    pub sem_points: Var,
    pub sem_labels: Var,
    pub sem_weights: Var,
    /// Field codec (variants with a field): [B 8 Qe, 9], [B 8, Qe], [B 8 Qd, 4], [B 8 Qd, 1] x 2.
    pub enc_queries: Option<Var>,
    pub enc_mask: Option<Var>,
    pub dec_queries: Option<Var>,
    pub dec_labels: Option<Var>,
    pub dec_weights: Option<Var>,
    /// Field source F_1 [B, 8 D].
    pub field_noise: Option<Var>,
    /// t, t - r and ones, [B, 1] each.
    pub t: Var,
    pub h: Var,
    pub ones: Var,
    /// Expert action A_0, source A_1, mode one-hot [B, K].
    pub action: Var,
    pub source: Var,
    pub mode: Var,
    /// Candidates [B K, 24] with their mode one-hots [B K, K] and min-ADE labels [B, K].
    pub candidates: Var,
    pub candidate_modes: Var,
    pub candidate_labels: Var,
    /// m2: the field's tails at each candidate's poses [B K, 32] and the exact outcome labels.
    pub candidate_tails: Option<Var>,
    pub rank: Option<RankInputs>,
    /// Outputs: the action velocity, its condition h (None for m0), the field velocity.
    pub u_action: Var,
    /// J_A, the action velocity's tangent along the path, as a value (diagnostics read it).
    pub j_action: Var,
    pub cond: Option<Var>,
    pub u_field: Option<Var>,
}

/// One planning step's inputs and outputs for R scenes and K modes.
#[derive(Clone, Copy, Debug)]
pub struct PlanVars {
    pub ctx: ContextVars,
    /// F_t [R, 8 D] (variants with a field).
    pub field: Option<Var>,
    /// A_t [R K, 24], modes [R K, K].
    pub action: Var,
    pub mode: Var,
    /// t and t - r per scene [R, 1] and per candidate [R K, 1].
    pub t: Var,
    pub h: Var,
    pub t_k: Var,
    pub h_k: Var,
    /// Outputs: F_r = F_t - (t - r) u_F, A_r likewise, the EMA imitation score of A_r, X.
    pub field_next: Option<Var>,
    pub action_next: Var,
    pub score: Var,
    pub context: Var,
}

/// Every network's MLPs are padded to multiples of 4 at their ends (the vec4 kernels).
fn mlp(layout: &mut ParamLayout, name: &str, widths: &[usize], rng: &mut Rng) -> Mlp {
    Mlp::padded(layout, name, widths, MlpOptions::plain(Activation::Silu), rng)
}

fn set_encoder(
    layout: &mut ParamLayout,
    name: &str,
    phi: &[usize],
    rho: &[usize],
    max_pool: bool,
    rng: &mut Rng,
) -> SetEncoder {
    SetEncoder {
        phi: mlp(layout, &format!("{name}.phi"), phi, rng),
        rho: mlp(layout, &format!("{name}.rho"), rho, rng),
        max_pool,
    }
}

fn flow_mlp(
    layout: &mut ParamLayout,
    name: &str,
    inp: usize,
    hidden: usize,
    layers: usize,
    out: usize,
    rng: &mut Rng,
) -> Mlp {
    let mut w = vec![inp];
    w.extend(std::iter::repeat_n(hidden, layers + 1));
    w.push(out);
    let opts = MlpOptions { act: Activation::Silu, residual: true, layernorm: true };
    Mlp::padded(layout, name, &w, opts, rng)
}

impl Planner {
    /// Builds every network into `layout` (parameter groups as in `groups`).
    pub fn new(cfg: &Config, layout: &mut ParamLayout, rng: &mut Rng) -> Self {
        let m = &cfg.model;
        let (ctx, hid, d, k) = (m.context, m.hidden, m.field, m.modes);
        layout.set_group(groups::CONTEXT);
        let ego = mlp(layout, "ctx.ego", &[EGO_FEATURES, hid, ctx], rng);
        let set = |l: &mut ParamLayout, name: &str, inp: usize, rng: &mut Rng| {
            set_encoder(l, name, &[inp, hid, hid], &[hid, ctx], true, rng)
        };
        let agents = set(layout, "ctx.agents", AGENT_FEATURES, rng);
        let lanes = set(layout, "ctx.lanes", lane_features(cfg.obs.lane_points), rng);
        let boundary = set(layout, "ctx.boundary", BOUNDARY_FEATURES, rng);
        let fuse = mlp(layout, "ctx.fuse", &[4 * ctx, hid, ctx], rng);
        let sem = mlp(layout, "sem", &[ctx + 2, hid, hid, SEM_CLASSES], rng);
        // Frequencies from 16 down to 0.5 rad per unit of t, plus t and t - r themselves: the
        // average velocity of a deterministic expert is smooth in t (docs/MODEL.md).
        let time = Embedding { half: m.time_embed / 2, max_period: 32.0, scale: 16.0 };
        let temb = 2 * m.time_embed + 2;
        let has_field = cfg.variant.has_field();
        let (codec, field_flow, field_cond) = if has_field {
            layout.set_group(groups::ENCODER);
            let ch = m.codec_hidden;
            let enc = set_encoder(layout, "codec.enc", &[QUERY_FEATURES, ch, ch], &[ch, d], false, rng);
            let enc_norm = LayerNorm::new(layout, "codec.enc.norm", d);
            layout.set_group(groups::DECODER);
            let dec = mlp(layout, "codec.dec", &[d + POSE_FEATURES, ch, ch, NUM_CLASSES], rng);
            layout.set_group(groups::FIELD);
            let uf = flow_mlp(
                layout,
                "field.u",
                PLAN_STEPS * d + temb + ctx,
                m.flow_hidden,
                m.flow_layers,
                PLAN_STEPS * d,
                rng,
            );
            let h = mlp(layout, "field.h", &[PLAN_STEPS * d, hid, m.field_cond], rng);
            (Some(Codec { enc, enc_norm, dec }), Some(uf), Some(h))
        } else {
            (None, None, None)
        };
        layout.set_group(groups::ACTION);
        let cond_w = if has_field { m.field_cond } else { 0 };
        let action_flow = flow_mlp(
            layout,
            "action.u",
            ACTION_DIM + cond_w + temb + ctx + k,
            m.flow_hidden,
            m.flow_layers,
            ACTION_DIM,
            rng,
        );
        layout.set_group(groups::RANKER);
        let imitation = mlp(layout, "ranker.imitation", &[ctx + ACTION_DIM + k, hid, hid, 1], rng);
        let outcome = cfg
            .variant
            .has_outcome_ranker()
            .then(|| OutcomeRanker::new(layout, "ranker.outcome", ctx, hid, has_field, rng));
        let scale = cfg.variant.has_outcome_ranker().then(|| {
            layout.set_group(groups::SCALE);
            let s0 = GaussianBounds::DEFAULT.logit_of(cfg.post.sigma0) as f32;
            layout.add("policy.scale", &[XY_COORDS], vec![s0; XY_COORDS])
        });
        layout.set_group(crate::nn::params::DEFAULT_GROUP);
        Self {
            cfg: cfg.clone(),
            ego,
            agents,
            lanes,
            boundary,
            fuse,
            sem,
            codec,
            field_flow,
            field_cond,
            action_flow,
            imitation,
            outcome,
            scale,
            time,
        }
    }

    pub fn d(&self) -> usize {
        self.cfg.model.field
    }

    pub fn k(&self) -> usize {
        self.cfg.model.modes
    }

    pub fn context_inputs(&self, t: &mut Tape, rows: usize) -> ContextVars {
        let o = &self.cfg.obs;
        ContextVars {
            ego: t.input("ego", rows, EGO_FEATURES, false),
            agents: t.input("agents", rows * o.agents, AGENT_FEATURES, false),
            agent_mask: t.input("agent mask", rows, o.agents, false),
            lanes: t.input("lanes", rows * o.lanes, lane_features(o.lane_points), false),
            lane_mask: t.input("lane mask", rows, o.lanes, false),
            boundary: t.input("boundary", rows * o.boundary_points, BOUNDARY_FEATURES, false),
            boundary_mask: t.input("boundary mask", rows, o.boundary_points, false),
        }
    }

    /// X [rows, context].
    pub fn context(&self, t: &mut Tape, v: &ContextVars, w: Weights) -> Var {
        let e = self.ego.forward(t, v.ego, w);
        let a = self.agents.forward(t, v.agents, v.agent_mask, w);
        let l = self.lanes.forward(t, v.lanes, v.lane_mask, w);
        let b = self.boundary.forward(t, v.boundary, v.boundary_mask, w);
        let joined = t.concat(&[e, a, l, b]);
        self.fuse.forward(t, joined, w)
    }

    /// The field slices f [rows, D] of encoder sets [rows Qe, 9] under `mask` [rows, Qe].
    fn encode(&self, t: &mut Tape, q: Var, mask: Var, w: Weights) -> Var {
        let c = self.codec.as_ref().expect("a field variant");
        let f = c.enc.forward(t, q, mask, w);
        t.layernorm(f, &c.enc_norm, w, "codec.enc.norm")
    }

    /// Decoder logits [rows per, 5] of slices f [rows, D] at `per` query poses each [rows per, 4].
    pub fn decode(&self, t: &mut Tape, f: Var, q: Var, per: usize, w: Weights) -> Var {
        let c = self.codec.as_ref().expect("a field variant");
        let fr = t.repeat(f, per);
        let x = t.concat(&[fr, q]);
        c.dec.forward(t, x, w)
    }

    /// The clock's features: embeddings of t and t - r, and the two values themselves (their
    /// tangents, when they have one, flow through all four).
    fn clock(&self, t: &mut Tape, tv: Var, hv: Var) -> Var {
        let te = t.embed(tv, self.time);
        let he = t.embed(hv, self.time);
        t.concat(&[te, he, tv, hv])
    }

    /// u_F(F, r, t; X) from the clock's features.
    fn field_velocity(&self, t: &mut Tape, f: Var, clock: Var, x: Var, w: Weights) -> Var {
        let inp = t.concat(&[f, clock, x]);
        self.field_flow.as_ref().expect("a field variant").forward(t, inp, w)
    }

    #[allow(clippy::too_many_arguments)]
    fn action_velocity(
        &self,
        t: &mut Tape,
        a: Var,
        cond: Option<Var>,
        clock: Var,
        x: Var,
        mode: Var,
        w: Weights,
    ) -> Var {
        let mut parts = vec![a];
        parts.extend(cond);
        parts.extend([clock, x, mode]);
        let inp = t.concat(&parts);
        self.action_flow.forward(t, inp, w)
    }

    /// The endpoint-aware condition's input F̂_0(F_t) = F_t - t u_F(F_t, 0, t) for the training
    /// tape, with its full tangent along the path (V_F, dt = 1): V_F - u_F - t J, J the JVP of
    /// u_F(F_t, 0, t) along (V_F, dt = d(t - 0) = 1). Its value is detached, so the action loss
    /// trains h but never u_F (the field transport stays action-independent).
    fn endpoint_estimate(&self, t: &mut Tape, ft: Var, t1: Var, tt: Var, ones: Var, x: Var) -> Var {
        let c0 = self.clock(t, t1, t1);
        let u0 = self.field_velocity(t, ft, c0, x, Weights::Live);
        let fhat = t.scaled_add(ft, tt, u0, -1.0);
        // scaled_add treats t as a constant: its tangent is V_F - t J; add -u_F (dt = 1).
        let partial = t.tangent_of(fhat);
        let u0c = t.no_tangent(u0);
        let u0c = t.detach(u0c);
        let tangent = t.scaled_add(partial, ones, u0c, -1.0);
        let value = t.detach(fhat);
        let value = t.no_tangent(value);
        t.with_tangent(value, tangent)
    }

    fn imitation_score(&self, t: &mut Tape, x: Var, cand: Var, mode: Var, w: Weights) -> Var {
        let inp = t.concat(&[x, cand, mode]);
        self.imitation.forward(t, inp, w)
    }

    /// The supervised training tape for a batch of `b` (the losses of the objective, weighted
    /// by the config's lambdas). `cross` = false drops the field tangent into h (tests measure
    /// the cross term with it).
    pub fn training_tape(&self, b: usize, cross: bool) -> (Tape, TrainVars) {
        let cfg = &self.cfg;
        let tr = &cfg.train;
        let (d, k) = (self.d(), self.k());
        let fd = PLAN_STEPS * d;
        let mut t = Tape::new();
        let ctx = self.context_inputs(&mut t, b);
        let p = tr.sem_points;
        let sem_points = t.input("sem points", b * p, 2, false);
        let sem_labels = t.input("sem labels", b * p, 1, false);
        let sem_weights = t.input("sem weights", b * p, 1, false);
        let tt = t.input("t", b, 1, false);
        let h = t.input("t - r", b, 1, false);
        let ones = t.input("ones", b, 1, false);
        let action = t.input("expert action", b, ACTION_DIM, false);
        let source = t.input("action source", b, ACTION_DIM, false);
        let mode = t.input("mode", b, k, false);
        let candidates = t.input("candidates", b * k, ACTION_DIM, false);
        let candidate_modes = t.input("candidate modes", b * k, k, false);
        let candidate_labels = t.input("candidate labels", b, k, false);

        let x = self.context(&mut t, &ctx, Weights::Live);
        // BEV semantics at sampled points.
        let xr = t.repeat(x, p);
        let si = t.concat(&[xr, sem_points]);
        let sz = self.sem.forward(&mut t, si, Weights::Live);
        t.cross_entropy_loss("sem", sz, sem_labels, sem_weights, false, tr.lambda.sem);

        // The shared clock: embeddings of t and t - r, each with tangent 1.
        let t1 = t.with_tangent(tt, ones);
        let h1 = t.with_tangent(h, ones);
        let clock = self.clock(&mut t, t1, h1);

        let (mut enc_queries, mut enc_mask, mut dec_queries, mut dec_labels, mut dec_weights) =
            (None, None, None, None, None);
        let (mut field_noise, mut u_field, mut cond) = (None, None, None);
        if cfg.variant.has_field() {
            let (qe, qd) = (tr.queries_per_step, tr.decoder_per_step());
            let eq = t.input("encoder queries", b * PLAN_STEPS * qe, QUERY_FEATURES, false);
            let em = t.input("encoder mask", b * PLAN_STEPS, qe, false);
            let dq = t.input("decoder queries", b * PLAN_STEPS * qd, POSE_FEATURES, false);
            let dl = t.input("decoder labels", b * PLAN_STEPS * qd, 1, false);
            let dw = t.input("decoder weights", b * PLAN_STEPS * qd, 1, false);
            let f1 = t.input("field source", b, fd, false);
            // Reconstruction by the online encoder.
            let f = self.encode(&mut t, eq, em, Weights::Live);
            let logits = self.decode(&mut t, f, dq, qd, Weights::Live);
            t.cross_entropy_loss("codec", logits, dl, dw, true, tr.lambda.codec);
            // The stop-gradient endpoint from the EMA encoder.
            let f0 = self.encode(&mut t, eq, em, Weights::Ema);
            let f0 = t.detach(f0);
            let f0 = t.reshape(f0, b, fd);
            let vf = t.scaled_add(f1, ones, f0, -1.0);
            let ft = t.scaled_add(f0, tt, vf, 1.0);
            let ft = t.with_tangent(ft, vf);
            // The study option: the field losses do not reach the shared context.
            let xf = if cfg.model.detach_field_context { t.detach(x) } else { x };
            let uf = self.field_velocity(&mut t, ft, clock, xf, Weights::Live);
            // Target sg(V_F - (t - r) J_F) and the L1 loss in one kernel.
            t.meanflow_loss("field", uf, vf, h, true, true, tr.lambda.field);
            let hcond = self.field_cond.as_ref().expect("a field variant");
            cond = Some(match cfg.variant {
                Variant::Static => {
                    // The one-step endpoint F_1 - u_F(F_1, 0, 1), detached and without tangent.
                    let c1 = self.clock(&mut t, ones, ones);
                    let u1 = self.field_velocity(&mut t, f1, c1, xf, Weights::Live);
                    let fhat = t.scaled_add(f1, ones, u1, -1.0);
                    let fhat = t.detach(fhat);
                    let fhat = t.no_tangent(fhat);
                    hcond.forward(&mut t, fhat, Weights::Live)
                }
                v if v.endpoint() => {
                    let fhat = self.endpoint_estimate(&mut t, ft, t1, tt, ones, xf);
                    let src = if cross { fhat } else { t.no_tangent(fhat) };
                    hcond.forward(&mut t, src, Weights::Live)
                }
                _ => {
                    let src = if cross { ft } else { t.no_tangent(ft) };
                    hcond.forward(&mut t, src, Weights::Live)
                }
            });
            (enc_queries, enc_mask, dec_queries, dec_labels, dec_weights) =
                (Some(eq), Some(em), Some(dq), Some(dl), Some(dw));
            field_noise = Some(f1);
            u_field = Some(uf);
        }
        // Action transport on the same clock.
        let va = t.scaled_add(source, ones, action, -1.0);
        let at = t.scaled_add(action, tt, va, 1.0);
        let at = t.with_tangent(at, va);
        let ua = self.action_velocity(&mut t, at, cond, clock, x, mode, Weights::Live);
        t.meanflow_loss("action", ua, va, h, true, true, tr.lambda.action);
        let j_action = t.tangent_of(ua);

        // Imitation ranker on this epoch's candidates; with the outcome ranker (m2) the selection
        // loss is L_rank = 1/2 [L_anchor + 1/3 (L_g + L_TTC + L_EP)].
        let xk = t.repeat(x, k);
        let s = self.imitation_score(&mut t, xk, candidates, candidate_modes, Weights::Live);
        let s = t.reshape(s, b, k);
        let (mut candidate_tails, mut rank) = (None, None);
        let anchor_weight = match &self.outcome {
            Some(o) => {
                let w = RankWeights::of(tr.lambda.rank);
                let tails = o.field.then(|| t.input("candidate tails", b * k, FIELD_FEATURES, false));
                let gamma = o.forward(&mut t, xk, candidates, tails, Weights::Live);
                let inputs = RankInputs::new(&mut t, b, k);
                inputs.record(&mut t, gamma, w.component);
                (candidate_tails, rank) = (tails, Some(inputs));
                w.anchor
            }
            None => tr.lambda.rank,
        };
        t.focal_loss("anchor", s, candidate_labels, tr.focal_alpha, tr.focal_gamma, anchor_weight);

        let vars = TrainVars {
            ctx,
            sem_points,
            sem_labels,
            sem_weights,
            enc_queries,
            enc_mask,
            dec_queries,
            dec_labels,
            dec_weights,
            field_noise,
            t: tt,
            h,
            ones,
            action,
            source,
            mode,
            candidates,
            candidate_modes,
            candidate_labels,
            candidate_tails,
            rank,
            u_action: ua,
            j_action,
            cond,
            u_field,
        };
        (t, vars)
    }

    /// One planning step for `r` scenes: (F_t, A_t) -> (F_r, A_r) with r = t - h, and the EMA
    /// imitation score of A_r. One step from (r, t) = (0, 1) is the paper's inference. Every
    /// network reads its EMA weights (what training keeps for inference).
    pub fn plan_tape(&self, r: usize) -> (Tape, PlanVars) {
        let w = Weights::Ema;
        let (d, k) = (self.d(), self.k());
        let mut t = Tape::new();
        let ctx = self.context_inputs(&mut t, r);
        let action = t.input("action state", r * k, ACTION_DIM, false);
        let mode = t.input("modes", r * k, k, false);
        let tt = t.input("t", r, 1, false);
        let h = t.input("t - r", r, 1, false);
        let t_k = t.input("t per candidate", r * k, 1, false);
        let h_k = t.input("t - r per candidate", r * k, 1, false);
        let x = self.context(&mut t, &ctx, w);
        let (mut field, mut field_next, mut cond) = (None, None, None);
        if self.cfg.variant.has_field() {
            let f = t.input("field state", r, PLAN_STEPS * d, false);
            let c = self.clock(&mut t, tt, h);
            let uf = self.field_velocity(&mut t, f, c, x, w);
            let next = t.scaled_add(f, h, uf, -1.0);
            let hcond = self.field_cond.as_ref().expect("a field variant");
            let c = match self.cfg.variant {
                // The endpoint estimate F_t - t u_F (at one step from t = 1: F_1 - u_F(F_1, 0, 1)).
                Variant::Static => {
                    let fhat = t.scaled_add(f, tt, uf, -1.0);
                    hcond.forward(&mut t, fhat, w)
                }
                // F_t - t u_F(F_t, 0, t): the interval from 0 whatever the step.
                v if v.endpoint() => {
                    let c0 = self.clock(&mut t, tt, tt);
                    let u0 = self.field_velocity(&mut t, f, c0, x, w);
                    let fhat = t.scaled_add(f, tt, u0, -1.0);
                    hcond.forward(&mut t, fhat, w)
                }
                _ => hcond.forward(&mut t, f, w),
            };
            cond = Some(t.repeat(c, k));
            field = Some(f);
            field_next = Some(next);
        }
        let xk = t.repeat(x, k);
        let ck = self.clock(&mut t, t_k, h_k);
        let ua = self.action_velocity(&mut t, action, cond, ck, xk, mode, w);
        let action_next = t.scaled_add(action, h_k, ua, -1.0);
        let score = self.imitation_score(&mut t, xk, action_next, mode, w);
        let vars =
            PlanVars { ctx, field, action, mode, t: tt, h, t_k, h_k, field_next, action_next, score, context: x };
        (t, vars)
    }

    /// The encoder (`w`: the EMA copy gives the space the field MeanFlow transports to) over
    /// `rows` sets of `per` queries: (tape, queries [rows per, 9], mask [rows, per], field slices
    /// [rows, D]).
    pub fn encode_tape(&self, rows: usize, per: usize, w: Weights) -> (Tape, Var, Var, Var) {
        let mut t = Tape::new();
        let q = t.input("encoder queries", rows * per, QUERY_FEATURES, false);
        let m = t.input("encoder mask", rows, per, false);
        let f = self.encode(&mut t, q, m, w);
        (t, q, m, f)
    }

    /// Pareto-ReinFlow's tape over `rows` scene rows (the plan tape's action path at t = h = 1,
    /// live weights: post-training starts them from the source's EMA, which m2 plans with; no
    /// imitation score): mu, its xy log-probability under the proxy policy, and
    /// the clipped objective. Variants with the outcome ranker (and so a field) only.
    pub fn post_tape(&self, rows: usize) -> (Tape, PostVars) {
        let (d, k) = (self.d(), self.k());
        let scale = self.scale.expect("post-training needs the m2/m3 exploration scale");
        let hcond = self.field_cond.as_ref().expect("a field variant");
        let mut t = Tape::new();
        let ctx = self.context_inputs(&mut t, rows);
        let field = t.input("field state", rows, PLAN_STEPS * d, false);
        let action = t.input("action source", rows * k, ACTION_DIM, false);
        let mode = t.input("modes", rows * k, k, false);
        let t_k = t.input("t per candidate", rows * k, 1, false);
        let h_k = t.input("t - r per candidate", rows * k, 1, false);
        let explored = t.input("explored xy", rows * k, XY_COORDS, false);
        let logp_b = t.input("behaviour log-probability", rows * k, 1, false);
        let adv = t.input("advantages", rows * k, 1, false);
        let w = Weights::Live;
        let x = self.context(&mut t, &ctx, w);
        let mut t_row = None;
        let c = if self.cfg.variant.endpoint() {
            // F̂_0 = F_1 - u_F(F_1, 0, 1), as the plan tape at one step.
            let ones = t.input("t per scene row", rows, 1, false);
            let c1 = self.clock(&mut t, ones, ones);
            let u1 = self.field_velocity(&mut t, field, c1, x, w);
            let fhat = t.scaled_add(field, ones, u1, -1.0);
            t_row = Some(ones);
            hcond.forward(&mut t, fhat, w)
        } else {
            hcond.forward(&mut t, field, w)
        };
        let cond = Some(t.repeat(c, k));
        let xk = t.repeat(x, k);
        let ck = self.clock(&mut t, t_k, h_k);
        let ua = self.action_velocity(&mut t, action, cond, ck, xk, mode, w);
        let mu = t.scaled_add(action, h_k, ua, -1.0);
        let xy = xy_columns(&mut t, mu);
        let s = t.param(scale, Weights::Live, "exploration scale");
        let logp = t.gaussian_log_prob(xy, s, explored, GaussianBounds::DEFAULT);
        t.ppo_loss("ppo", logp, logp_b, adv, PPO_EPS, 1.0);
        let vars = PostVars { ctx, field, action, mode, t_k, h_k, t_row, explored, logp_b, adv, mu, logp };
        (t, vars)
    }

    /// The outcome ranker (EMA weights) for `rows` candidates: (tape, context [rows, ctx],
    /// candidates [rows, 24], tails [rows, 32] when the ranker reads the field, γ [rows, 3]).
    pub fn outcome_tape(&self, rows: usize) -> Option<(Tape, Var, Var, Option<Var>, Var)> {
        let o = self.outcome.as_ref()?;
        let mut t = Tape::new();
        let x = t.input("context", rows, self.cfg.model.context, false);
        let c = t.input("candidates", rows, ACTION_DIM, false);
        let tails = o.field.then(|| t.input("candidate tails", rows, FIELD_FEATURES, false));
        let g = o.forward(&mut t, x, c, tails, Weights::Ema);
        Some((t, x, c, tails, g))
    }

    /// Decoder logits (EMA weights, as every inference tape) for `rows` field slices [rows, D]
    /// at `per` poses each: (tape, f, q, logits).
    pub fn decode_tape(&self, rows: usize, per: usize) -> (Tape, Var, Var, Var) {
        let mut t = Tape::new();
        let f = t.input("field slices", rows, self.d(), false);
        let q = t.input("query poses", rows * per, POSE_FEATURES, false);
        let z = self.decode(&mut t, f, q, per, Weights::Ema);
        (t, f, q, z)
    }
}
