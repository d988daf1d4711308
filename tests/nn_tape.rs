//! The tape: networks written once as their forward, checked whole. A residual MLP with
//! LayerNorm, a set encoder with masked pooling and a concatenation (plus every other op and
//! loss) against central differences in f64, the adjoint identity, and the GPU against the f64
//! twin node by node; a MeanFlow-style tape (tangent_of, detach, with_tangent, no_tangent, EMA
//! weights, frozen groups); and the sticky shape errors.

mod nn_common;

use feasibleflow::nn::check::Check;
use feasibleflow::nn::ops::embed::Embedding;
use feasibleflow::nn::ref_cpu::to_f64;
use feasibleflow::nn::tape::cpu::{CpuTape, Feed};
use feasibleflow::nn::{Activation, LinearLayer, Mlp, MlpOptions, ParamLayout, SetEncoder, Tape, Weights};

use feasibleflow::util::Rng;
use nn_common::*;

const B: usize = 7;
const N: usize = 5;

fn rand32(rng: &mut Rng, n: usize) -> Vec<f64> {
    to_f64(&f32v(&randn(rng, n)))
}

/// The composite network: ego MLP (LayerNorm, residual), set encoder (masked mean pool),
/// concatenation, a column block, a repeat, a time embedding, a scaled add, and three heads with
/// a regression, a weighted cross-entropy and a focal loss. Returns the tape, its feed and the
/// regression head's output.
fn composite(layout: &mut ParamLayout, rng: &mut Rng) -> (Tape, Feed, feasibleflow::nn::Var) {
    let opts = MlpOptions { act: Activation::Gelu, residual: true, layernorm: true };
    let ego = Mlp::with_options(layout, "ego", &[6, 20, 20, 20, 16], opts, rng);
    let set = SetEncoder::new(layout, "set", &[5, 18, 12], &[12, 12], MlpOptions::plain(Activation::Silu), false, rng);
    let head = Mlp::with_options(layout, "head", &[16 + 12 + 8, 24, 24, 3], opts, rng);
    let cls = LinearLayer::new(layout, "cls", 24, 4, Activation::Identity, false, 1.0, rng);
    let foc = LinearLayer::new(layout, "focal", 10, 2, Activation::Identity, false, 1.0, rng);
    // Non-zero LayerNorm gains and biases and linear biases exercise every parameter path.
    for v in layout.values.iter_mut() {
        if *v == 0.0 || *v == 1.0 {
            *v += rng.normal_f32() * 0.2;
        }
    }
    let mut t = Tape::new();
    let e = t.input_with_grad("ego", B, 6, true);
    let s = t.input("set", B * N, 5, true);
    let mask = t.input("mask", B, N, false);
    let time = t.input("time", B, 1, true);
    let scale = t.input("scale", B * 2, 1, false);
    let target = t.input("target", B * 2, 3, false);
    let labels = t.input("labels", B * 2, 1, false);
    let weights = t.input("weights", B * 2, 1, false);
    let flabels = t.input("focal labels", B, 2, false);
    let he = ego.forward(&mut t, e, Weights::Live);
    let hs = set.forward(&mut t, s, mask, Weights::Live);
    let emb = t.embed(time, Embedding { half: 4, max_period: 100.0, scale: 3.0 });
    let joined = t.concat(&[he, hs, emb]);
    let twice = t.add(joined, joined);
    let rep = t.repeat(twice, 2);
    let out = head.forward(&mut t, rep, Weights::Live);
    let shifted = t.scaled_add(out, scale, out, 0.5);
    t.regression_loss("mse", shifted, target, false, 0.7);
    // The hidden features of the head feed a classifier: the tape reads an inner node.
    let inner = head_hidden(&mut t, &head, rep);
    let z = t.linear(inner, &cls, Weights::Live, "cls");
    t.cross_entropy_loss("ce", z, labels, weights, true, 0.4);
    let block = t.columns(joined, 3, 10);
    let fz = t.linear(block, &foc, Weights::Live, "focal");
    t.focal_loss("focal", fz, flabels, 0.25, 2.0, 0.3);
    let t = t.finish().unwrap();
    let mut feed = Feed::new();
    feed.set(e, rand32(rng, B * 6)).set_tangent(e, rand32(rng, B * 6));
    feed.set(s, rand32(rng, B * N * 5)).set_tangent(s, rand32(rng, B * N * 5));
    let mut m: Vec<f64> = (0..B * N).map(|_| rng.chance(0.6) as u8 as f64).collect();
    m[N..2 * N].fill(0.0);
    feed.set(mask, m);
    feed.set(time, (0..B).map(|_| rng.f64() as f32 as f64).collect());
    feed.set_tangent(time, vec![1.0; B]);
    feed.set(scale, rand32(rng, B * 2));
    feed.set(target, rand32(rng, B * 2 * 3));
    feed.set(labels, (0..B * 2).map(|_| rng.below(4) as f64).collect());
    feed.set(weights, (0..B * 2).map(|i| if i % 5 == 0 { 0.0 } else { 1.0 / (B * 2) as f64 }).collect());
    feed.set(flabels, (0..B * 2).map(|_| rng.chance(0.5) as u8 as f64).collect());
    (t, feed, out)
}

/// The head's last hidden features (the input of its final layer), recomputed on the tape.
fn head_hidden(t: &mut Tape, head: &Mlp, x: feasibleflow::nn::Var) -> feasibleflow::nn::Var {
    let hidden = Mlp {
        layers: head.layers[..2].to_vec(),
        norms: head.norms[..2].to_vec(),
        skip: head.skip[..2].to_vec(),
        in_pad: 0,
        out_keep: head.layers[1].out,
    };
    hidden.forward(t, x, Weights::Live)
}

#[test]
fn composite_network_matches_central_differences_adjoint_and_gpu() {
    let mut rng = Rng::new(71);
    let mut layout = ParamLayout::new();
    let (t, feed, out) = composite(&mut layout, &mut rng);
    let p = to_f64(&layout.values);
    let check = Check { tape: &t, params: p.clone(), ema: p, feed, trainable: &|_| true };
    let n = check.gradients(300, &mut rng).unwrap();
    assert!(n > 300, "parameters and the ego input were compared ({n})");
    assert!(check.tangents().unwrap() > 20);
    check.adjoint(out, &mut rng).unwrap();
    let nn = nn();
    let worst = check.gpu(&nn, &layout, None).unwrap();
    let worst_native = check.native(&nn, &layout, None).unwrap();
    assert!(worst_native > 0.0, "the native executor and the twin differ by rounding, not by nothing");
    assert!(worst > 0.0, "GPU and twin differ by rounding, not by nothing");
}

#[test]
fn the_gpu_comparison_catches_one_changed_weight() {
    // The twin's parameters differ from the GPU's in one weight by 1 %: some node must disagree.
    let mut rng = Rng::new(72);
    let mut layout = ParamLayout::new();
    let (t, feed, _) = composite(&mut layout, &mut rng);
    let mut p = to_f64(&layout.values);
    let i = p.iter().position(|v| v.abs() > 0.5).unwrap();
    p[i] *= 1.01;
    let check = Check { tape: &t, params: p.clone(), ema: p, feed, trainable: &|_| true };
    let e = check.gpu(&nn(), &layout, None).unwrap_err();
    assert!(e.contains("GPU") && e.contains("twin"), "{e}");
    let e = check.native(&nn(), &layout, None).unwrap_err();
    assert!(e.contains("native") && e.contains("twin"), "{e}");
}

/// A MeanFlow-style step: u = net(z, t) with z's tangent seeded by with_tangent, the target
/// v - h du/dt (tangent_of), an EMA-weight branch with no tangent, a frozen group.
#[test]
fn meanflow_tape_with_stop_gradients_ema_and_frozen_group() {
    let mut rng = Rng::new(73);
    let mut layout = ParamLayout::new();
    layout.set_group("frozen");
    let cond = Mlp::new(&mut layout, "cond", &[3, 9, 4], Activation::Silu, false, &mut rng);
    layout.set_group("net");
    let net = Mlp::new(&mut layout, "net", &[4 + 4 + 1, 17, 17, 4], Activation::Silu, true, &mut rng);
    let rows = 11;
    let mut t = Tape::new();
    let z0 = t.input("z0", rows, 4, false);
    let vel = t.input("v", rows, 4, false);
    let tt = t.input("t", rows, 1, false);
    let ones = t.input("ones", rows, 1, false);
    let h = t.input("h", rows, 1, false);
    let c = t.input("c", rows, 3, false);
    let zt = t.scaled_add(z0, tt, vel, 1.0);
    let zt = t.with_tangent(zt, vel);
    let tt1 = t.with_tangent(tt, ones);
    let cf = cond.forward(&mut t, c, Weights::Ema);
    let cf = t.no_tangent(cf);
    let x = t.concat(&[zt, cf, tt1]);
    let u = net.forward(&mut t, x, Weights::Live);
    let du = t.tangent_of(u);
    let target = t.scaled_add(vel, h, du, -1.0);
    let target = t.detach(target);
    t.regression_loss("meanflow", u, target, true, 1.0);
    let t = t.finish().unwrap();
    assert!(t.has_tangent(u) && !t.has_tangent(du) && !t.has_tangent(cf));
    let mut feed = Feed::new();
    for (v, k) in [(z0, 4), (vel, 4), (c, 3)] {
        feed.set(v, rand32(&mut rng, rows * k));
    }
    feed.set(tt, (0..rows).map(|_| rng.f64() as f32 as f64).collect());
    feed.set(ones, vec![1.0; rows]);
    feed.set(h, (0..rows).map(|_| rng.f64() as f32 as f64).collect());
    let p = to_f64(&layout.values);
    let ema: Vec<f32> = layout.values.iter().map(|v| v * 0.9 + 0.01).collect();
    let frozen_ids: Vec<_> = cond.layers.iter().flat_map(|l| [l.w, l.b]).collect();
    let trainable = move |id| !frozen_ids.contains(&id);
    let check = Check { tape: &t, params: p, ema: to_f64(&ema), feed, trainable: &trainable };
    check.gradients(200, &mut rng).unwrap();
    let nn = nn();
    check.gpu(&nn, &layout, Some(&ema)).unwrap();
    check.native(&nn, &layout, Some(&ema)).unwrap();
    // The frozen conditioner and the EMA branch get no parameter gradient.
    let base = CpuTape::new(&t).forward(&check.params, &check.ema, &check.feed, None).unwrap();
    let g = CpuTape::new(&t).backward(&check.params, &check.ema, &base, &trainable);
    for l in &cond.layers {
        assert!(g.params[l.w.offset..l.w.offset + l.w.len].iter().all(|&x| x == 0.0));
    }
    assert!(g.params.iter().any(|&x| x != 0.0));
    // The JVP is the derivative along the path: advancing t by e moves z_t by e v.
    let at = |e: f64| {
        let mut f = check.feed.clone();
        f.set(tt, check.feed.value(tt).unwrap().iter().map(|x| x + e).collect());
        CpuTape::new(&t).forward(&check.params, &check.ema, &f, None).unwrap().values[u.index()].clone()
    };
    let (a, b) = (at(1e-6), at(-1e-6));
    let fd: Vec<f64> = a.iter().zip(&b).map(|(x, y)| (x - y) / 2e-6).collect();
    close("du/dt along the path", &base.tangents[u.index()], &fd, 1e-6);
}

#[test]
fn shape_errors_are_sticky_one_line_errors() {
    let mut rng = Rng::new(74);
    let mut layout = ParamLayout::new();
    let net = Mlp::new(&mut layout, "net", &[4, 8, 2], Activation::Relu, false, &mut rng);
    let mut t = Tape::new();
    let x = t.input("x", 5, 3, false);
    let y = net.forward(&mut t, x, Weights::Live);
    let z = t.add(y, y);
    let _ = t.concat(&[z, x]);
    let e = t.finish().unwrap_err().to_string();
    assert!(e.contains("linear input width") && e.contains("expected 4") && e.contains("got 3"), "{e}");
    assert!(!e.contains('\n'), "{e}");
    let mut t = Tape::new();
    let x = t.input("x", 5, 3, false);
    let _ = t.tangent_of(x);
    assert!(t.finish().unwrap_err().to_string().contains("tangent_of"));
    let mut t = Tape::new();
    let x = t.input("x", 5, 3, true);
    let m = t.input("mask", 2, 2, false);
    let _ = t.pool(x, m, false);
    assert!(t.finish().unwrap_err().to_string().contains("pool input rows"));
}

/// A mean-pooling set encoder applies phi's last (affine) layer after the pooling: the same
/// function as pooling phi's outputs, values and tangents, for every set with a kept element
/// (an empty set gives rho(b) instead of rho(0)).
#[test]
fn mean_set_encoder_pools_before_its_last_affine_layer() {
    let mut rng = Rng::new(31);
    let mut layout = ParamLayout::new();
    let set = SetEncoder::new(
        &mut layout,
        "set",
        &[5, 18, 12],
        &[12, 7],
        MlpOptions::plain(Activation::Silu),
        false,
        &mut rng,
    );
    for v in layout.values.iter_mut() {
        *v += rng.normal_f32() * 0.1;
    }
    assert!(set.phi.last_layer_is_affine());
    let build = |fast: bool| {
        let mut t = Tape::new();
        let x = t.input("set", B * N, 5, true);
        let mask = t.input("mask", B, N, false);
        let y = if fast {
            set.forward(&mut t, x, mask, Weights::Live)
        } else {
            let h = set.phi.forward(&mut t, x, Weights::Live);
            let pooled = t.pool(h, mask, false);
            set.rho.forward(&mut t, pooled, Weights::Live)
        };
        (t.finish().unwrap(), x, mask, y)
    };
    let (fast, x, mask, y) = build(true);
    let (slow, x2, mask2, y2) = build(false);
    let mut m: Vec<f64> = (0..B * N).map(|_| rng.chance(0.6) as u8 as f64).collect();
    for s in 0..B {
        m[s * N] = 1.0;
    }
    let (xv, xt) = (rand32(&mut rng, B * N * 5), rand32(&mut rng, B * N * 5));
    let params = to_f64(&layout.values);
    let run = |t: &Tape, x, mask| {
        let mut f = Feed::new();
        f.set(x, xv.clone()).set_tangent(x, xt.clone()).set(mask, m.clone());
        CpuTape::new(t).forward(&params, &params, &f, None).unwrap()
    };
    let (a, b) = (run(&fast, x, mask), run(&slow, x2, mask2));
    // f64 on both sides: the two orders differ by rounding alone.
    close("values", &a.values[y.index()], &b.values[y2.index()], 1e-12);
    close("tangents", &a.tangents[y.index()], &b.tangents[y2.index()], 1e-12);
    assert!(fast.nodes().len() == slow.nodes().len(), "the same ops, reordered");
}
