//! Embedding, LayerNorm, masked pooling and the classification / ranking losses: CPU reference
//! against central differences in f64 (tangent and backward), GPU against the CPU reference on
//! sizes that are not multiples of the 64-wide workgroup.

mod nn_common;

use nn_common::*;

use feasibleflow::nn::ops::classify::{record_cross_entropy, record_focal_bce, record_rank_loss};
use feasibleflow::nn::ops::embed::{Embedding, record_embed_backward, record_embed_forward};
use feasibleflow::nn::ops::linear::SPLIT_MIN_WORK;
use feasibleflow::nn::ops::loss::record_reduce;
use feasibleflow::nn::ops::norm::{LayerNorm, record_layernorm_backward, record_layernorm_forward};
use feasibleflow::nn::ops::pool::{POOL_WORK, pool_splits, record_pool_backward, record_pool_forward};
use feasibleflow::nn::ref_cpu::{self, dot, to_f64};
use feasibleflow::nn::{ParamLayout, ParamStore, Program, Tensor};
use feasibleflow::util::Rng;

/// f32 GPU against f64 CPU: transcendental functions and short sums in f32.
const GPU_TOL: f64 = 2e-4;

#[test]
fn cpu_references_match_central_differences() {
    let mut rng = Rng::new(31);
    // Embedding.
    let (half, mp, sc) = (5, 100.0, 3.0);
    let s = randn(&mut rng, 4);
    let ts = randn(&mut rng, 4);
    let de = randn(&mut rng, 4 * 2 * half);
    let (_, te) = ref_cpu::embed_forward(&s, Some(&ts), half, mp, sc);
    fd_tangent("embed tangent", &s, &ts, &te, |s| ref_cpu::embed_forward(s, None, half, mp, sc).0);
    let ds = ref_cpu::embed_backward(&de, &s, half, mp, sc);
    fd_grad("embed ds", &s, &ds, |s| dot(&de, &ref_cpu::embed_forward(s, None, half, mp, sc).0));
    // LayerNorm: input, gain and bias.
    let (r, c, eps) = (3, 7, 1e-5);
    let x = randn(&mut rng, r * c);
    let tx = randn(&mut rng, r * c);
    let g = randn(&mut rng, c);
    let b = randn(&mut rng, c);
    let dy = randn(&mut rng, r * c);
    let (_, ty, _) = ref_cpu::layernorm_forward(&x, Some(&tx), &g, &b, eps);
    fd_tangent("layernorm tangent", &x, &tx, &ty, |x| ref_cpu::layernorm_forward(x, None, &g, &b, eps).0);
    let (dx, dg, db) = ref_cpu::layernorm_backward(&dy, &x, &g, eps);
    fd_grad("layernorm dx", &x, &dx, |x| dot(&dy, &ref_cpu::layernorm_forward(x, None, &g, &b, eps).0));
    fd_grad("layernorm dg", &g, &dg, |g| dot(&dy, &ref_cpu::layernorm_forward(&x, None, g, &b, eps).0));
    fd_grad("layernorm db", &b, &db, |b| dot(&dy, &ref_cpu::layernorm_forward(&x, None, &g, b, eps).0));
    // Pooling (one set fully masked).
    let (n, c) = (5, 3);
    let mask = [1., 0., 1., 1., 0., 0., 0., 0., 0., 0., 1., 1., 1., 1., 1.];
    let x = randn(&mut rng, 3 * n * c);
    let tx = randn(&mut rng, 3 * n * c);
    let dy = randn(&mut rng, 3 * c);
    for max in [false, true] {
        let (_, ty, arg) = ref_cpu::pool_forward(&x, Some(&tx), &mask, n, c, max);
        fd_tangent("pool tangent", &x, &tx, &ty, |x| ref_cpu::pool_forward(x, None, &mask, n, c, max).0);
        let dx = ref_cpu::pool_backward(&dy, &arg, &mask, n, c, max);
        fd_grad("pool dx", &x, &dx, |x| dot(&dy, &ref_cpu::pool_forward(x, None, &mask, n, c, max).0));
    }
    // Losses.
    let z = randn(&mut rng, 4 * 5);
    let labels = [3, 0, 4, 1];
    for per_ln_k in [false, true] {
        let (_, dz) = ref_cpu::cross_entropy(&z, &labels, 5, per_ln_k);
        fd_grad("cross-entropy", &z, &dz, |z| ref_cpu::cross_entropy(z, &labels, 5, per_ln_k).0);
    }
    let y: Vec<f64> = (0..20).map(|i| (i % 3 == 0) as u8 as f64).collect();
    let (_, dz) = ref_cpu::focal_bce(&z, &y, 0.25, 2.0);
    fd_grad("focal", &z, &dz, |z| ref_cpu::focal_bce(z, &y, 0.25, 2.0).0);
    let sv: Vec<f64> = (0..12).map(|i| ((i * 7) % 5) as f64 * 0.3).collect();
    let gate: Vec<f64> = (0..12).map(|i| (i % 4) as f64 * 0.25).collect();
    let gamma = randn(&mut rng, 12);
    for gt in [None, Some(&gate[..])] {
        let (_, dg) = ref_cpu::rank_loss(&gamma, &sv, gt, 6);
        fd_grad("rank", &gamma, &dg, |g| ref_cpu::rank_loss(g, &sv, gt, 6).0);
    }
}

#[test]
fn gpu_embedding_and_layernorm_match_cpu() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(32);
    let rows = 67;
    let t = |name, r, c, v: &[f64]| Tensor::from_host(ctx, name, r, c, &f32v(v)).unwrap();
    let emb = Embedding { half: 9, max_period: 1000.0, scale: 10.0 };
    let s: Vec<f64> = (0..rows).map(|_| rng.f64()).collect();
    let ts = randn(&mut rng, rows);
    let de = randn(&mut rng, rows * 18);
    let (gs, gts, gde) = (t("s", rows, 1, &s), t("ts", rows, 1, &ts), t("de", rows, 18, &de));
    let (e, te, ds) =
        (Tensor::zeros(ctx, "e", rows, 18), Tensor::zeros(ctx, "te", rows, 18), Tensor::zeros(ctx, "ds", rows, 1));
    let mut prog = Program::new();
    record_embed_forward(&nn, &mut prog, &e, &te, &gs, Some(&gts), emb).unwrap();
    record_embed_backward(&nn, &mut prog, &ds, &gde, &gs, emb).unwrap();
    prog.submit(ctx);
    let (re, rte) = ref_cpu::embed_forward(&s, Some(&ts), 9, 1000.0, 10.0);
    close("embed", &read(&nn, &e), &re, GPU_TOL);
    close("embed tangent", &read(&nn, &te), &rte, GPU_TOL);
    // ds sums 18 terms of size up to 10 |de|.
    close("embed ds", &read(&nn, &ds), &ref_cpu::embed_backward(&de, &s, 9, 1000.0, 10.0), 10.0 * GPU_TOL);

    let c = 13;
    let mut layout = ParamLayout::new();
    let ln = LayerNorm::new(&mut layout, "ln", c);
    for v in &mut layout.values {
        *v += rng.normal_f32() * 0.3;
    }
    let store = ParamStore::upload(ctx, &layout).unwrap();
    let p = to_f64(&layout.values);
    let (g, b) = (&p[ln.gain.offset..ln.gain.offset + c], &p[ln.bias.offset..ln.bias.offset + c]);
    let (x, tx, dy) = (randn(&mut rng, rows * c), randn(&mut rng, rows * c), randn(&mut rng, rows * c));
    let (gx, gtx, gdy) = (t("x", rows, c, &x), t("tx", rows, c, &tx), t("dy", rows, c, &dy));
    let (y, ty, st, dx) = (
        Tensor::zeros(ctx, "y", rows, c),
        Tensor::zeros(ctx, "ty", rows, c),
        Tensor::zeros(ctx, "stats", rows, 2),
        Tensor::zeros(ctx, "dx", rows, c),
    );
    // dx adds into what it holds, like every backward.
    let dx0 = randn(&mut rng, rows * c);
    dx.write(ctx, &f32v(&dx0)).unwrap();
    let mut prog = Program::new();
    record_layernorm_forward(&nn, &mut prog, &y, &ty, &st, &gx, Some(&gtx), store.params.gpu(), &ln).unwrap();
    record_layernorm_backward(&nn, &mut prog, &dx, store.grads.gpu(), &gdy, &gx, &st, store.params.gpu(), &ln).unwrap();
    prog.submit(ctx);
    let (ry, rty, _) = ref_cpu::layernorm_forward(&x, Some(&tx), g, b, 1e-5);
    let (rdx, rdg, rdb) = ref_cpu::layernorm_backward(&dy, &x, g, 1e-5);
    close("layernorm y", &read(&nn, &y), &ry, GPU_TOL);
    close("layernorm ty", &read(&nn, &ty), &rty, GPU_TOL);
    let rdx: Vec<f64> = rdx.iter().zip(&dx0).map(|(a, b)| a + b).collect();
    close("layernorm dx (accumulated)", &read(&nn, &dx), &rdx, GPU_TOL);
    let grads = read(&nn, store.grads.gpu());
    close("layernorm dg", &grads[ln.gain.offset..ln.gain.offset + c], &rdg, GPU_TOL);
    close("layernorm db", &grads[ln.bias.offset..ln.bias.offset + c], &rdb, GPU_TOL);
}

#[test]
fn gpu_pooling_matches_cpu() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(33);
    let (sets, n, c) = (11, 7, 9);
    let mut mask: Vec<f64> = (0..sets * n).map(|_| rng.chance(0.6) as u8 as f64).collect();
    mask[..n].fill(0.0);
    let (x, tx, dy) = (randn(&mut rng, sets * n * c), randn(&mut rng, sets * n * c), randn(&mut rng, sets * c));
    let t = |name, r, cc, v: &[f64]| Tensor::from_host(ctx, name, r, cc, &f32v(v)).unwrap();
    let (gx, gtx, gm, gdy) =
        (t("x", sets * n, c, &x), t("tx", sets * n, c, &tx), t("m", sets, n, &mask), t("dy", sets, c, &dy));
    for max in [false, true] {
        let z = |name, r, cc| Tensor::zeros(ctx, name, r, cc);
        let (y, ty, arg, dx) = (z("y", sets, c), z("ty", sets, c), z("arg", sets, c), z("dx", sets * n, c));
        let mut prog = Program::new();
        record_pool_forward(&nn, &mut prog, &y, &ty, &arg, &gx, Some(&gtx), &gm, max).unwrap();
        record_pool_backward(&nn, &mut prog, &dx, &gdy, &arg, &gm, max).unwrap();
        prog.submit(ctx);
        let (ry, rty, rarg) = ref_cpu::pool_forward(&x, Some(&tx), &mask, n, c, max);
        close(&format!("pool max={max} y"), &read(&nn, &y), &ry, GPU_TOL);
        close(&format!("pool max={max} ty"), &read(&nn, &ty), &rty, GPU_TOL);
        close(
            &format!("pool max={max} dx"),
            &read(&nn, &dx),
            &ref_cpu::pool_backward(&dy, &rarg, &mask, n, c, max),
            GPU_TOL,
        );
    }
}

/// Few sets of many elements split the pooling over the elements (partials, then
/// pool_combine.wgsl in split order; the mean backward split the same way): both modes, with
/// and without tangent, against the reference, on one set, an empty set, ties within and across
/// splits (the first maximum wins) and element counts that are not multiples of the split.
#[test]
fn gpu_split_pooling_matches_cpu() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(35);
    // Splits need SPLIT_MIN_WORK: the first three split, the last two do not.
    for (sets, n, c) in [(1, 90_001, 3), (3, 17_501, 5), (2, 131_072, 1), (1, 1, 1), (2, 64, 1)] {
        let mut mask: Vec<f64> = (0..sets * n).map(|_| rng.chance(0.6) as u8 as f64).collect();
        if sets > 1 {
            mask[n..2 * n].fill(0.0);
        }
        // Half-integers: many ties, so the first maximum must win across splits too.
        let x: Vec<f64> = (0..sets * n * c).map(|_| (rng.normal() * 2.0).round() / 2.0).collect();
        let (tx, dy) = (randn(&mut rng, sets * n * c), randn(&mut rng, sets * c));
        let t = |name, r, cc, v: &[f64]| Tensor::from_host(ctx, name, r, cc, &f32v(v)).unwrap();
        let (gx, gtx, gm, gdy) =
            (t("x", sets * n, c, &x), t("tx", sets * n, c, &tx), t("m", sets, n, &mask), t("dy", sets, c, &dy));
        let splits = pool_splits(&nn, &gm, c).1;
        assert_eq!(splits > 1, sets * n * c * POOL_WORK >= SPLIT_MIN_WORK, "{sets}x{n}x{c}: {splits} splits");
        for (max, tangent) in [(false, true), (true, true), (false, false), (true, false)] {
            let what = format!("pool {sets}x{n}x{c} ({splits} splits) max={max} tangent={tangent}");
            let z = |name, r, cc| Tensor::zeros(ctx, name, r, cc);
            let (y, ty, arg, dx) = (z("y", sets, c), z("ty", sets, c), z("arg", sets, c), z("dx", sets * n, c));
            let mut prog = Program::new();
            record_pool_forward(&nn, &mut prog, &y, &ty, &arg, &gx, tangent.then_some(&gtx), &gm, max).unwrap();
            record_pool_backward(&nn, &mut prog, &dx, &gdy, &arg, &gm, max).unwrap();
            prog.submit(ctx);
            let (ry, rty, rarg) = ref_cpu::pool_forward(&x, tangent.then_some(&tx[..]), &mask, n, c, max);
            close(&format!("{what} y"), &read(&nn, &y), &ry, GPU_TOL);
            if tangent {
                close(&format!("{what} ty"), &read(&nn, &ty), &rty, GPU_TOL);
            }
            close(
                &format!("{what} dx"),
                &read(&nn, &dx),
                &ref_cpu::pool_backward(&dy, &rarg, &mask, n, c, max),
                GPU_TOL,
            );
        }
    }
}

#[test]
fn gpu_classification_and_ranking_losses_match_cpu() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(34);
    let t = |name, r, c, v: &[f64]| Tensor::from_host(ctx, name, r, c, &f32v(v)).unwrap();
    let total = Tensor::zeros(ctx, "total", 1, 1);
    let (b, k) = (71, 6);
    let z = randn(&mut rng, b * k);
    let labels: Vec<usize> = (0..b).map(|_| rng.below(k)).collect();
    let lf: Vec<f64> = labels.iter().map(|&l| l as f64).collect();
    let (gz, gl) = (t("z", b, k, &z), t("labels", b, 1, &lf));
    for per_ln_k in [false, true] {
        let (dz, item) = (Tensor::zeros(ctx, "dz", b, k), Tensor::zeros(ctx, "item", b, 1));
        let mut prog = Program::new();
        record_cross_entropy(&nn, &mut prog, &dz, &item, &gz, &gl, per_ln_k).unwrap();
        record_reduce(&nn, &mut prog, &total, &item, false, 0).unwrap();
        prog.submit(ctx);
        let (l, rdz) = ref_cpu::cross_entropy(&z, &labels, k, per_ln_k);
        close("cross-entropy", &read(&nn, &total), &[l], GPU_TOL);
        close("cross-entropy dz", &read(&nn, &dz), &rdz, GPU_TOL);
    }
    let y: Vec<f64> = (0..b * k).map(|_| rng.chance(0.3) as u8 as f64).collect();
    let (dz, item) = (Tensor::zeros(ctx, "dz", b, k), Tensor::zeros(ctx, "item", b, k));
    let mut prog = Program::new();
    record_focal_bce(&nn, &mut prog, &dz, &item, &gz, &t("y", b, k, &y), 0.25, 2.0).unwrap();
    record_reduce(&nn, &mut prog, &total, &item, false, 0).unwrap();
    prog.submit(ctx);
    let (l, rdz) = ref_cpu::focal_bce(&z, &y, 0.25, 2.0);
    close("focal", &read(&nn, &total), &[l], GPU_TOL);
    close("focal dz", &read(&nn, &dz), &rdz, GPU_TOL);
    let (sets, n) = (67, 9);
    let gamma = randn(&mut rng, sets * n);
    let s: Vec<f64> = (0..sets * n).map(|_| rng.below(4) as f64 * 0.5).collect();
    let g: Vec<f64> = (0..sets * n).map(|_| rng.below(3) as f64 * 0.5).collect();
    for gated in [false, true] {
        let (dg, item) = (Tensor::zeros(ctx, "dg", sets, n), Tensor::zeros(ctx, "item", sets, 1));
        let gg = t("g", sets, n, &g);
        let mut prog = Program::new();
        record_rank_loss(
            &nn,
            &mut prog,
            &dg,
            &item,
            &t("gamma", sets, n, &gamma),
            &t("s", sets, n, &s),
            gated.then_some(&gg),
        )
        .unwrap();
        record_reduce(&nn, &mut prog, &total, &item, false, 0).unwrap();
        prog.submit(ctx);
        let (l, rdg) = ref_cpu::rank_loss(&gamma, &s, gated.then_some(&g[..]), n);
        close(&format!("rank gated={gated}"), &read(&nn, &total), &[l], GPU_TOL);
        close(&format!("rank gated={gated} dgamma"), &read(&nn, &dg), &rdg, GPU_TOL);
    }
}
