//! Pareto-ReinFlow's policy terms: the diagonal-Gaussian log-probability under a bounded scale
//! and PPO's clipped objective. The f64 reference against hand-computed values and central
//! differences; the GPU kernels against it on sizes that are not multiples of the workgroup
//! (gradients accumulating, a shared and a per-row scale, no advantage at all); the tape's
//! whole-network check of a small MLP feeding a free scale parameter, the log-probability and
//! the objective; and the free parameter trained by its own group's learning rate.

mod nn_common;

use nn_common::*;

use feasibleflow::nn::check::Check;
use feasibleflow::nn::ops::loss::record_reduce;
use feasibleflow::nn::ops::policy::{
    self, GaussianBounds, PPO_EPS, record_gaussian_log_prob, record_gaussian_log_prob_backward, record_ppo_loss,
    reference,
};
use feasibleflow::nn::ref_cpu::{dot, to_f64};
use feasibleflow::nn::tape::cpu::{CpuTape, Feed};
use feasibleflow::nn::{
    Activation, AdamWConfig, GroupSetting, Mlp, OptimConfig, ParamLayout, ParamStore, Program, Tape, Tensor, Trainer,
    Var, Weights,
};
use feasibleflow::util::Rng;

/// f32 GPU against the f64 reference: exp / log in f32 and sums of up to ~70 rows.
const GPU_TOL: f64 = 2e-4;
/// Hand-computed values are written to 8 digits.
const HAND: f64 = 1e-8;
/// The 8 x 2 xy coordinates of an action.
const XY: usize = 16;
/// Bounds that make sigma(0) = 1 exactly, for hand computation.
const UNIT: GaussianBounds = GaussianBounds { min: 0.5, max: 1.5 };

fn near(what: &str, got: f64, want: f64, tol: f64) {
    assert!((got - want).abs() <= tol, "{what}: {got} vs {want}");
}

#[test]
fn log_probability_by_hand_and_against_central_differences() {
    // sigma(0) = 1: logp = -(1 + 4) / 2 - 2 ln(2 pi) / 2.
    let lp = reference::gaussian_log_prob(&[0.0, 0.0], &[0.0, 0.0], &[1.0, 2.0], 2, UNIT);
    near("logp at sigma 1", lp[0], -2.5 - 1.837_877_07, HAND);
    // s = ln 3: sigmoid 0.75, sigma 1.25; a - mu = 1.25, e = 1: -1/2 - ln 1.25 - ln(2 pi) / 2.
    let lp = reference::gaussian_log_prob(&[0.5], &[3f64.ln()], &[1.75], 1, UNIT);
    near("logp at sigma 1.25", lp[0], -0.5 - 0.223_143_55 - 0.918_938_53, HAND);
    near("the middle of the default bounds", GaussianBounds::DEFAULT.logit_of(0.155), 0.0, 1e-6);
    near("logit round trip", reference::sigma(UNIT.logit_of(0.7), UNIT), 0.7, 1e-12);

    let mut rng = Rng::new(81);
    let (n, c) = (5, 3);
    let b = GaussianBounds::DEFAULT;
    let mu = randn(&mut rng, n * c);
    let a: Vec<f64> = mu.iter().map(|m| m + 0.2 * rng.normal()).collect();
    let dl = randn(&mut rng, n);
    for s_rows in [1, n] {
        let s = randn(&mut rng, s_rows * c);
        let (dmu, ds) = reference::gaussian_log_prob_backward(&dl, &mu, &s, &a, c, b);
        assert_eq!(ds.len(), s_rows * c);
        fd_grad("dmu", &mu, &dmu, |m| dot(&dl, &reference::gaussian_log_prob(m, &s, &a, c, b)));
        fd_grad("ds", &s, &ds, |s| dot(&dl, &reference::gaussian_log_prob(&mu, s, &a, c, b)));
    }
}

/// One item per regime: (rho, alpha) -> (min term, dL/dlogp before the 1/M).
///   inside the clip, alpha > 0:   rho 1.1, alpha 0.5  -> 0.55, unclipped: -0.55
///   above it, alpha > 0:          rho 1.5, alpha 0.5  -> min(0.75, 0.6) = 0.6 clipped: 0
///   below it, alpha < 0:          rho 0.5, alpha -0.5 -> min(-0.25, -0.4) = -0.4 clipped: 0
///   below it, alpha > 0:          rho 0.5, alpha 0.5  -> min(0.25, 0.4) = 0.25 unclipped: -0.25
///   above it, alpha < 0:          rho 1.5, alpha -0.5 -> min(-0.75, -0.6) = -0.75 unclipped: 0.75
///   alpha = 0:                    dropped from the mean
const REGIMES: [(f64, f64); 6] = [(1.1, 0.5), (1.5, 0.5), (0.5, -0.5), (0.5, 0.5), (1.5, -0.5), (1.3, 0.0)];

fn regimes(logp: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let lb = logp.iter().zip(REGIMES).map(|(l, (rho, _))| l - rho.ln()).collect();
    (lb, REGIMES.iter().map(|r| r.1).collect())
}

#[test]
fn clipped_objective_by_hand_inside_and_outside_the_clip() {
    let logp = [-1.0, 0.5, 2.0, -3.0, 0.0, 1.0];
    let (lb, adv) = regimes(&logp);
    // The paper's eps in f64 (PPO_EPS widened from f32 is 0.2 + 3e-9, visible at 1e-12).
    assert_eq!(PPO_EPS, 0.2f32);
    let eps = 0.2;
    let (l, d) = reference::ppo_loss(&logp, &lb, &adv, eps);
    // M = 5: L = -(0.55 + 0.6 - 0.4 + 0.25 - 0.75) / 5.
    near("L", l, -0.25 / 5.0, 1e-12);
    let want = [-0.55 / 5.0, 0.0, 0.0, -0.25 / 5.0, 0.75 / 5.0, 0.0];
    for (k, (g, w)) in d.iter().zip(want).enumerate() {
        near(&format!("dL/dlogp[{k}]"), *g, w, 1e-12);
    }
    fd_grad("ppo", &logp, &d, |lp| reference::ppo_loss(lp, &lb, &adv, eps).0);
    near("clip fraction", reference::clip_fraction(&logp, &lb, &adv, eps), 0.8, 1e-12);
    // Inside the clip alone the objective is -mean(rho alpha), gradient -rho alpha / M.
    let (l, d) = reference::ppo_loss(&logp[..1], &lb[..1], &adv[..1], eps);
    near("inside", l, -0.55, 1e-12);
    near("inside gradient", d[0], -0.55, 1e-12);
    // No non-zero advantage: zero loss and zero gradient, whatever the ratios.
    let (l, d) = reference::ppo_loss(&logp, &lb, &[0.0; 6], eps);
    assert_eq!((l, d), (0.0, vec![0.0; 6]));
    assert_eq!(reference::clip_fraction(&logp, &lb, &[0.0; 6], eps), 0.0);
}

#[test]
fn gpu_kernels_match_the_reference_on_awkward_sizes() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(82);
    let t = |name, r, c, v: &[f64]| Tensor::from_host(ctx, name, r, c, &f32v(v)).unwrap();
    let b = GaussianBounds::DEFAULT;
    // f32 inputs seen by both sides.
    let r32 = |v: Vec<f64>| to_f64(&f32v(&v));
    for (n, c, s_rows) in [(67, XY, 1), (13, 5, 13), (1, XY, 1)] {
        let mu = r32(randn(&mut rng, n * c));
        let a = r32(mu.iter().map(|m| m + 0.15 * rng.normal()).collect());
        let s = r32((0..s_rows * c).map(|_| rng.normal() * 0.7).collect());
        let dl = r32(randn(&mut rng, n));
        // The gradients start non-zero: the backward must add into them.
        let (dmu0, ds0) = (r32(randn(&mut rng, n * c)), r32(randn(&mut rng, s_rows * c)));
        let (gmu, gs, ga, gdl) = (t("mu", n, c, &mu), t("s", s_rows, c, &s), t("a", n, c, &a), t("dl", n, 1, &dl));
        let (gdmu, gds) = (t("dmu", n, c, &dmu0), t("ds", s_rows, c, &ds0));
        let logp = Tensor::zeros(ctx, "logp", n, 1);
        let mut prog = Program::new();
        record_gaussian_log_prob(&nn, &mut prog, &logp, &gmu, &gs, &ga, b).unwrap();
        record_gaussian_log_prob_backward(&nn, &mut prog, Some(&gdmu), Some(&gds), &gdl, &gmu, &gs, &ga, b).unwrap();
        prog.submit(ctx);
        let what = format!("N {n} C {c} scale rows {s_rows}");
        close(&format!("{what} logp"), &read(&nn, &logp), &reference::gaussian_log_prob(&mu, &s, &a, c, b), GPU_TOL);
        let (dmu, ds) = reference::gaussian_log_prob_backward(&dl, &mu, &s, &a, c, b);
        let plus = |x: &[f64], y: &[f64]| -> Vec<f64> { x.iter().zip(y).map(|(p, q)| p + q).collect() };
        close(&format!("{what} dmu"), &read(&nn, &gdmu), &plus(&dmu0, &dmu), GPU_TOL);
        close(&format!("{what} ds"), &read(&nn, &gds), &plus(&ds0, &ds), GPU_TOL);
    }
    // The objective over more items than one workgroup's stride, a third of them inactive.
    let total = Tensor::zeros(ctx, "total", 1, 1);
    for n in [131, 6, 1] {
        let logp = r32(randn(&mut rng, n));
        let rho = [0.5f64, 0.9, 1.1, 1.5];
        let lb = r32(logp.iter().map(|l| l - rho[rng.below(4)].ln()).collect());
        let adv: Vec<f64> = r32((0..n).map(|i| if i % 3 == 1 { 0.0 } else { rng.range(-1.0, 1.0) }).collect());
        for (case, adv) in [("mixed", adv.clone()), ("no advantage", vec![0.0; n])] {
            let (dl, items) = (t("dl", n, 1, &vec![7.0; n]), t("items", n, 1, &vec![7.0; n]));
            let mut prog = Program::new();
            let (glp, glb, gadv) = (t("logp", n, 1, &logp), t("logp_b", n, 1, &lb), t("adv", n, 1, &adv));
            record_ppo_loss(&nn, &mut prog, &dl, &items, &glp, &glb, &gadv, PPO_EPS).unwrap();
            record_reduce(&nn, &mut prog, &total, &items, false, 0).unwrap();
            prog.submit(ctx);
            let (l, d) = reference::ppo_loss(&logp, &lb, &adv, PPO_EPS as f64);
            close(&format!("ppo N {n} {case} loss"), &read(&nn, &total), &[l], GPU_TOL);
            close(&format!("ppo N {n} {case} dlogp"), &read(&nn, &dl), &d, GPU_TOL);
            if case == "no advantage" {
                assert!(read(&nn, &dl).iter().chain(&read(&nn, &items)).all(|&x| x == 0.0), "exact zeros");
            }
        }
    }
}

#[test]
fn both_shaders_use_the_host_workgroup_size() {
    // gaussian.wgsl is dispatched by rows / WG, ppo.wgsl as one workgroup of WG.
    let decl = format!("const WG: u32 = {}u;", policy::WG);
    for (name, src) in [("gaussian.wgsl", policy::NN_GAUSSIAN), ("ppo.wgsl", policy::NN_PPO)] {
        assert!(src.contains(&decl), "{name} should declare `{decl}`");
    }
}

/// The post-training head in miniature: mu = MLP(x) + an EMA-read offset + a live-read bias
/// (group "ranker", frozen in the optimizer test), a free scale vector read as a parameter,
/// log-probabilities of fixed actions and the clipped objective.
struct Head {
    tape: Tape,
    x: Var,
    a: Var,
    logp_b: Var,
    adv: Var,
    logp: Var,
    scale: Var,
    layout: ParamLayout,
    groups: [&'static str; 3],
}

fn head(rows: usize, rng: &mut Rng) -> Head {
    let groups = ["action", "scale", "ranker"];
    let b = GaussianBounds::DEFAULT;
    let mut layout = ParamLayout::new();
    layout.set_group(groups[0]);
    let net = Mlp::new(&mut layout, "action.u", &[7, 13, XY], Activation::Silu, false, rng);
    for v in layout.values.iter_mut().filter(|v| **v == 0.0) {
        *v = rng.normal_f32() * 0.1;
    }
    layout.set_group(groups[1]);
    let init: Vec<f32> = (0..XY).map(|i| (b.logit_of(0.08 + 0.01 * i as f64) + 0.1 * rng.normal()) as f32).collect();
    let sid = layout.add("policy.scale", &[XY], init);
    layout.set_group(groups[2]);
    let oid = layout.add("ranker.offset", &[XY], (0..XY).map(|_| rng.normal_f32() * 0.05).collect());
    let bid = layout.add("ranker.bias", &[XY], (0..XY).map(|_| rng.normal_f32() * 0.05).collect());
    let mut t = Tape::new();
    let x = t.input("x", rows, 7, false);
    let a = t.input("actions", rows, XY, false);
    let logp_b = t.input("behaviour logp", rows, 1, false);
    let adv = t.input("advantages", rows, 1, false);
    let mu = net.forward(&mut t, x, Weights::Live);
    let offset = t.param(oid, Weights::Ema, "offset");
    let offset = t.repeat(offset, rows);
    let mu = t.add(mu, offset);
    let bias = t.param(bid, Weights::Live, "bias");
    let bias = t.repeat(bias, rows);
    let mu = t.add(mu, bias);
    let scale = t.param(sid, Weights::Live, "scale");
    let logp = t.gaussian_log_prob(mu, scale, a, b);
    t.ppo_loss("post", logp, logp_b, adv, PPO_EPS, 1.0);
    Head { tape: t.finish().unwrap(), x, a, logp_b, adv, logp, scale, layout, groups }
}

/// A feed with actions near the means and behaviour log-probabilities that put each item in
/// one of the clip regimes (away from the kinks).
fn feed(h: &Head, rows: usize, params: &[f64], ema: &[f64], rng: &mut Rng) -> Feed {
    let mut f = Feed::new();
    f.set(h.x, to_f64(&f32v(&randn(rng, rows * 7))));
    f.set(h.logp_b, vec![0.0; rows]).set(h.adv, vec![0.0; rows]);
    f.set(h.a, vec![0.0; rows * XY]);
    let cpu = CpuTape::new(&h.tape);
    let mu_of = |f: &Feed| {
        let fwd = cpu.forward(params, ema, f, None).unwrap();
        let node = h.tape.nodes()[h.logp.index()].op.inputs()[0];
        fwd.value(node).to_vec()
    };
    let mu = mu_of(&f);
    let a: Vec<f64> = mu.iter().map(|m| (m + 0.1 * rng.normal()) as f32 as f64).collect();
    f.set(h.a, a);
    let logp = cpu.forward(params, ema, &f, None).unwrap().value(h.logp).to_vec();
    let (lb, adv): (Vec<f64>, Vec<f64>) = (0..rows)
        .map(|i| {
            let (rho, al) = REGIMES[i % REGIMES.len()];
            ((logp[i] - rho.ln()) as f32 as f64, al)
        })
        .unzip();
    f.set(h.logp_b, lb).set(h.adv, adv);
    f
}

#[test]
fn tape_whole_network_with_a_free_scale_and_the_clipped_objective() {
    let mut rng = Rng::new(83);
    let rows = 11;
    let h = head(rows, &mut rng);
    let params = to_f64(&h.layout.values);
    let ema32: Vec<f32> = h.layout.values.iter().map(|v| v * 0.7 - 0.01).collect();
    let ema = to_f64(&ema32);
    let f = feed(&h, rows, &params, &ema, &mut rng);
    let check =
        Check { tape: &h.tape, params: params.clone(), ema: ema.clone(), feed: f.clone(), trainable: &|_| true };
    // Every action, scale and bias parameter (the EMA read is no parameter of the loss).
    let n = check.gradients(1000, &mut rng).unwrap();
    assert_eq!(n, 7 * 13 + 13 + 13 * XY + XY + XY + XY);
    let cpu = CpuTape::new(&h.tape);
    let fwd = cpu.forward(&params, &ema, &f, None).unwrap();
    let g = cpu.backward(&params, &ema, &fwd, &|_| true);
    let spec = |name: &str| h.layout.specs.iter().find(|s| s.name == name).unwrap().id;
    let (sid, oid) = (spec("policy.scale"), spec("ranker.offset"));
    assert!(g.params[sid.offset..sid.offset + XY].iter().all(|&x| x != 0.0), "the scale learns");
    assert!(g.params[oid.offset..oid.offset + XY].iter().all(|&x| x == 0.0), "EMA reads get no gradient");
    assert!(!g.nodes[h.scale.index()].is_empty(), "the scale node carries a gradient");
    assert!(fwd.losses[0] != 0.0);
    check.gpu(&nn(), &h.layout, Some(&ema32)).unwrap();
    check.native(&nn(), &h.layout, Some(&ema32)).unwrap();
    // No advantage: zero loss, zero gradient everywhere.
    let mut f0 = f.clone();
    f0.set(h.adv, vec![0.0; rows]);
    let fwd = cpu.forward(&params, &ema, &f0, None).unwrap();
    assert_eq!(fwd.losses[0], 0.0);
    assert!(cpu.backward(&params, &ema, &fwd, &|_| true).params.iter().all(|&x| x == 0.0));
}

#[test]
fn the_free_parameter_follows_its_groups_learning_rate_and_freezing() {
    let nn = nn();
    let mut rng = Rng::new(84);
    let rows = 9;
    let h = head(rows, &mut rng);
    let mut store = ParamStore::upload(&nn.ctx, &h.layout).unwrap();
    store.enable_ema(&nn.ctx);
    let p = to_f64(&h.layout.values);
    let f = feed(&h, rows, &p, &p, &mut rng);
    let [action, scale, ranker] = h.groups;
    // The paper's post-training rates: 1e-5 for the action MeanFlow, 3e-4 for the scale.
    let lr = 1e-5f32;
    let setting = |lr_scale, trainable| GroupSetting { lr_scale, trainable, ema_decay: 0.0 };
    let cfg = OptimConfig::new(AdamWConfig::default())
        .group(action, setting(1.0, true))
        .group(scale, setting(30.0, true))
        .group(ranker, setting(1.0, false));
    let mut trainer = Trainer::new(&nn, &h.tape, &store, cfg, 2).unwrap();
    for (v, d) in f.values() {
        trainer.tape.write(&nn, *v, &f32v(d)).unwrap();
    }
    trainer.submit(&nn, lr);
    let after = to_f64(&store.params.read(&nn.ctx).unwrap());
    let cpu = CpuTape::new(&h.tape);
    let g = cpu.backward(&p, &p, &cpu.forward(&p, &p, &f, None).unwrap(), &|_| true).params;
    // AdamW's first step moves every parameter with a clear gradient by its rate against the
    // gradient's sign (m / sqrt(v) = sign g); the frozen group does not move at all.
    for s in &h.layout.specs {
        let rate = match s.group.as_str() {
            "action" => lr as f64,
            "scale" => 30.0 * lr as f64,
            _ => 0.0,
        };
        for i in s.id.offset..s.id.offset + s.id.len {
            let moved = after[i] - p[i];
            if rate == 0.0 {
                assert_eq!(moved, 0.0, "{} is frozen", s.name);
            } else if g[i].abs() > 1e-4 {
                // f32 parameters: the step is resolved to ~1e-7 of the value.
                near(&format!("{}[{}]", s.name, i - s.id.offset), moved, -rate * g[i].signum(), 2e-7);
            }
        }
    }
    let sid = h.layout.specs.iter().find(|s| s.name == "policy.scale").unwrap().id;
    assert!((sid.offset..sid.offset + XY).all(|i| after[i] != p[i]), "every scale coordinate moved");
    let bid = h.layout.specs.iter().find(|s| s.name == "ranker.bias").unwrap().id;
    assert!((bid.offset..bid.offset + XY).all(|i| g[i] != 0.0), "the frozen bias has a gradient it must ignore");
}

#[test]
fn bad_shapes_tangents_and_bounds_are_one_line_tape_errors() {
    let b = GaussianBounds::DEFAULT;
    let err = |build: &dyn Fn(&mut Tape)| {
        let mut t = Tape::new();
        build(&mut t);
        let e = t.finish().unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e}");
        e
    };
    let e = err(&|t| {
        let (mu, s, a) = (t.input("mu", 5, 4, false), t.input("s", 2, 4, false), t.input("a", 5, 4, false));
        t.gaussian_log_prob(mu, s, a, b);
    });
    assert!(e.contains("gaussian scale logits") && e.contains("1x4 or 5x4") && e.contains("2x4"), "{e}");
    let e = err(&|t| {
        let (mu, s, a) = (t.input("mu", 5, 4, true), t.input("s", 1, 4, false), t.input("a", 5, 4, false));
        t.gaussian_log_prob(mu, s, a, b);
    });
    assert!(e.contains("'mu'") && e.contains("no tangent"), "{e}");
    let e = err(&|t| {
        let (mu, s, a) = (t.input("mu", 5, 4, false), t.input("s", 1, 4, false), t.input("a", 5, 3, false));
        t.gaussian_log_prob(mu, s, a, b);
    });
    assert!(e.contains("mean and actions"), "{e}");
    let e = err(&|t| {
        let (mu, s, a) = (t.input("mu", 5, 4, false), t.input("s", 1, 4, false), t.input("a", 5, 4, false));
        t.gaussian_log_prob(mu, s, a, GaussianBounds { min: 0.0, max: 1.0 });
    });
    assert!(e.contains("scale bounds"), "{e}");
    let e = err(&|t| {
        let (lp, lb, adv) = (t.input("logp", 5, 1, false), t.input("logp_b", 5, 1, false), t.input("adv", 4, 1, false));
        t.ppo_loss("post", lp, lb, adv, PPO_EPS, 1.0);
    });
    assert!(e.contains("ppo advantages") && e.contains("5x1"), "{e}");
    let e = err(&|t| {
        t.param(feasibleflow::nn::ParamId { offset: 0, len: 0 }, Weights::Live, "empty");
    });
    assert!(e.contains("parameter value"), "{e}");
}
