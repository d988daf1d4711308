//! The whole planner on a tiny configuration, per variant: the supervised objective's gradients
//! against central differences in f64 (the MeanFlow targets held fixed, as the stop-gradient
//! says), the JVPs against central differences along the shared clock (t and t - r advanced,
//! so F_t and A_t move along V_F and V_A), the GPU against the f64 twin node by node, and the
//! cross term: non-zero for m1 and m1e (whose condition's tangent includes u_F's own JVP, checked
//! by the same finite differences along the clock), exactly absent for static.

mod nn_common;

use feasibleflow::model::net::{POSE_FEATURES, QUERY_FEATURES, TrainVars};
use feasibleflow::model::obs::{AGENT_FEATURES, BOUNDARY_FEATURES, EGO_FEATURES, lane_features};
use feasibleflow::model::{Config, Planner, Variant};
use feasibleflow::nn::check::{Check, FD_STEP};
use feasibleflow::nn::ref_cpu::to_f64;
use feasibleflow::nn::tape::cpu::{CpuTape, Feed};
use feasibleflow::nn::{ParamLayout, Tape, Var};
use feasibleflow::util::Rng;
use nn_common::*;

const B: usize = 2;

fn values(rng: &mut Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.normal() as f32 as f64).collect()
}

fn mask(rng: &mut Rng, sets: usize, n: usize) -> Vec<f64> {
    (0..sets * n).map(|i| if i % n == 0 || rng.chance(0.6) { 1.0 } else { 0.0 }).collect()
}

fn onehots(rows: usize, k: usize, pick: impl Fn(usize) -> usize) -> Vec<f64> {
    (0..rows * k).map(|i| (i % k == pick(i / k)) as u8 as f64).collect()
}

/// A random but valid feed of the training tape.
fn feed(cfg: &Config, t: &Tape, v: &TrainVars, rng: &mut Rng) -> Feed {
    let (o, tr, k) = (&cfg.obs, &cfg.train, cfg.model.modes);
    let mut f = Feed::new();
    f.set(v.ctx.ego, values(rng, B * EGO_FEATURES));
    f.set(v.ctx.agents, values(rng, B * o.agents * AGENT_FEATURES));
    f.set(v.ctx.agent_mask, mask(rng, B, o.agents));
    f.set(v.ctx.lanes, values(rng, B * o.lanes * lane_features(o.lane_points)));
    f.set(v.ctx.lane_mask, mask(rng, B, o.lanes));
    f.set(v.ctx.boundary, values(rng, B * o.boundary_points * BOUNDARY_FEATURES));
    f.set(v.ctx.boundary_mask, mask(rng, B, o.boundary_points));
    let p = tr.sem_points;
    f.set(v.sem_points, values(rng, B * p * 2));
    f.set(v.sem_labels, (0..B * p).map(|_| rng.below(3) as f64).collect());
    f.set(v.sem_weights, vec![1.0 / (B * p) as f64; B * p]);
    let ts: Vec<f64> = (0..B).map(|_| (0.2 + 0.6 * rng.f64()) as f32 as f64).collect();
    let hs: Vec<f64> = ts.iter().map(|t| (t * 0.5) as f32 as f64).collect();
    f.set(v.t, ts).set(v.h, hs).set(v.ones, vec![1.0; B]);
    f.set(v.action, values(rng, B * 24)).set(v.source, values(rng, B * 24));
    f.set(v.mode, onehots(B, k, |r| r % k));
    f.set(v.candidates, values(rng, B * k * 24));
    f.set(v.candidate_modes, onehots(B * k, k, |r| r % k));
    f.set(v.candidate_labels, onehots(B, k, |r| (r + 1) % k));
    if let Some(eq) = v.enc_queries {
        let qe = tr.queries_per_step;
        let qd = tr.decoder_per_step();
        let rows = t.rows(eq);
        let q: Vec<f64> = (0..rows)
            .flat_map(|_| {
                let mut r: Vec<f64> = values(rng, POSE_FEATURES);
                let c = rng.below(5);
                r.extend((0..5).map(|j| (j == c) as u8 as f64));
                r
            })
            .collect();
        assert_eq!(q.len(), rows * QUERY_FEATURES);
        f.set(eq, q);
        f.set(v.enc_mask.unwrap(), mask(rng, B * 8, qe));
        f.set(v.dec_queries.unwrap(), values(rng, B * 8 * qd * POSE_FEATURES));
        f.set(v.dec_labels.unwrap(), (0..B * 8 * qd).map(|_| rng.below(5) as f64).collect());
        f.set(v.dec_weights.unwrap(), (0..B * 8 * qd).map(|i| if i % 7 == 3 { 0.0 } else { 0.01 }).collect());
        f.set(v.field_noise.unwrap(), values(rng, B * 8 * cfg.model.field));
    }
    if let Some(ct) = v.candidate_tails {
        // Tails of the field at the candidates' poses: monotone probabilities in [0, 1].
        let tails: Vec<f64> = (0..B * k * 8)
            .flat_map(|_| {
                let mut p: Vec<f64> = (0..4).map(|_| rng.f64() as f32 as f64).collect();
                p.sort_by(|a, b| b.total_cmp(a));
                p
            })
            .collect();
        f.set(ct, tails);
    }
    if let Some(r) = &v.rank {
        // Outcomes with ties, zero gates and spread, so every pair weight case occurs.
        let g: Vec<f64> = (0..B * k).map(|i| if i % 3 == 0 { 0.0 } else { 1.0 }).collect();
        let ttc: Vec<f64> = (0..B * k).map(|_| rng.below(2) as f64).collect();
        let ep: Vec<f64> = (0..B * k).map(|_| rng.f64() as f32 as f64).collect();
        f.set(r.g, g).set(r.ttc, ttc).set(r.ep, ep);
    }
    f
}

struct Setup {
    cfg: Config,
    layout: ParamLayout,
    tape: Tape,
    vars: TrainVars,
    feed: Feed,
    params: Vec<f64>,
    ema: Vec<f64>,
}

fn setup(variant: Variant, cross: bool, seed: u64) -> Setup {
    let mut cfg = Config::preset("tiny").unwrap();
    cfg.variant = variant;
    let mut rng = Rng::new(seed);
    let mut layout = ParamLayout::new();
    let planner = Planner::new(&cfg, &mut layout, &mut rng);
    for v in layout.values.iter_mut() {
        if *v == 0.0 || *v == 1.0 {
            *v += rng.normal_f32() * 0.1;
        }
    }
    let (tape, vars) = planner.training_tape(B, cross);
    let tape = tape.finish().unwrap();
    let feed = feed(&cfg, &tape, &vars, &mut rng);
    let params = to_f64(&layout.values);
    let ema: Vec<f64> = layout.values.iter().map(|v| (v * 0.8 + 0.02) as f64).collect();
    Setup { cfg, layout, tape, vars, feed, params, ema }
}

impl Setup {
    fn check(&self) -> Check<'_> {
        Check {
            tape: &self.tape,
            params: self.params.clone(),
            ema: self.ema.clone(),
            feed: self.feed.clone(),
            trainable: &|_| true,
        }
    }

    fn forward(&self, feed: &Feed) -> feasibleflow::nn::tape::cpu::Forward {
        CpuTape::new(&self.tape).forward(&self.params, &self.ema, feed, None).unwrap()
    }

    /// Values of `v` with the clock advanced by e (t and t - r both: r is fixed).
    fn along_clock(&self, v: Var, e: f64) -> Vec<f64> {
        let mut f = self.feed.clone();
        for w in [self.vars.t, self.vars.h] {
            f.set(w, self.feed.value(w).unwrap().iter().map(|x| x + e).collect());
        }
        self.forward(&f).values[v.index()].clone()
    }
}

fn clock_jvp_matches(s: &Setup, v: Var, what: &str) {
    let base = s.forward(&s.feed);
    let (p, m) = (s.along_clock(v, FD_STEP), s.along_clock(v, -FD_STEP));
    let fd: Vec<f64> = p.iter().zip(&m).map(|(a, b)| (a - b) / (2.0 * FD_STEP)).collect();
    close(what, &base.tangents[v.index()], &fd, 1e-6);
}

#[test]
fn whole_model_gradients_jvps_and_gpu_per_variant() {
    let nn = nn();
    for (i, variant) in
        [Variant::M1, Variant::Static, Variant::M0, Variant::M2, Variant::M1e, Variant::M2e].into_iter().enumerate()
    {
        let s = setup(variant, true, 100 + i as u64);
        let check = s.check();
        let n = check.gradients(150, &mut Rng::new(7)).unwrap_or_else(|e| panic!("{variant:?}: {e}"));
        assert_eq!(n, 150, "{variant:?}");
        clock_jvp_matches(&s, s.vars.u_action, &format!("{variant:?} J_A"));
        if let Some(uf) = s.vars.u_field {
            clock_jvp_matches(&s, uf, &format!("{variant:?} J_F"));
        }
        let ema32: Vec<f32> = s.ema.iter().map(|&v| v as f32).collect();
        check.gpu(&nn, &s.layout, Some(&ema32)).unwrap_or_else(|e| panic!("{variant:?}: {e}"));
        check.native(&nn, &s.layout, Some(&ema32)).unwrap_or_else(|e| panic!("{variant:?}: {e}"));
        assert_eq!(s.vars.cond.is_some(), variant.has_field());
        assert_eq!(s.vars.rank.is_some(), variant.has_outcome_ranker());
        let _ = &s.cfg;
    }
}

#[test]
fn cross_term_is_nonzero_for_m1_and_absent_for_static() {
    let with = setup(Variant::M1, true, 200);
    let without = setup(Variant::M1, false, 200);
    let ua = with.vars.u_action.index();
    let (a, b) = (with.forward(&with.feed).tangents[ua].clone(), without.forward(&without.feed).tangents[ua].clone());
    let cross: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(cross > 1e-3 * scale, "m1: J_A through h(F_t) changes the action JVP ({cross:e} of {scale:e})");
    assert!(with.tape.has_tangent(with.vars.cond.unwrap()), "m1: h(F_t) carries the field tangent");
    // m1e: h(F_t - t u_F(F_t, 0, t)) carries the endpoint estimate's tangent.
    let (e1, e0) = (setup(Variant::M1e, true, 202), setup(Variant::M1e, false, 202));
    let ua = e1.vars.u_action.index();
    let (a, b) = (e1.forward(&e1.feed).tangents[ua].clone(), e0.forward(&e0.feed).tangents[ua].clone());
    let cross: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(cross > 1e-3 * scale, "m1e: the endpoint condition's tangent reaches J_A ({cross:e} of {scale:e})");
    // Static: h reads the detached one-step endpoint, which carries no tangent at all, so the
    // action JVP has no field term to lose.
    let st = setup(Variant::Static, true, 201);
    assert!(!st.tape.has_tangent(st.vars.cond.unwrap()));
    let st2 = setup(Variant::Static, false, 201);
    let ua = st.vars.u_action.index();
    assert_eq!(
        st.forward(&st.feed).tangents[ua],
        st2.forward(&st2.feed).tangents[ua],
        "static: cross term exactly zero"
    );
}
