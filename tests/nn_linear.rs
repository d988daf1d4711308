//! The fused linear layer and the MLP: CPU reference against central differences in f64, GPU
//! against the CPU reference on sizes that are not multiples of the workgroup (64 columns) or the
//! row blocks, for every kernel variant and blocking, and the adjoint identity
//! <u, J v> = <J^T u, v> per layer and for a residual MLP.

mod nn_common;

use nn_common::*;

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::nn::check::Check;
use feasibleflow::nn::ops::linear::{
    BackwardIn, ForwardOut, LinearConfig, LinearKernels, SPLIT_MIN_ROWS, SPLIT_MIN_WORK, record_linear_backward,
    record_linear_forward, row_splits, vec4_path,
};
use feasibleflow::nn::ref_cpu::{self, dot, to_f64};
use feasibleflow::nn::tape::cpu::Feed;
use feasibleflow::nn::tape::gpu::{GpuTape, Mode};
use feasibleflow::nn::{Activation, LinearLayer, Mlp, Nn, ParamLayout, ParamStore, Program, Tape, Tensor, Weights};
use feasibleflow::util::Rng;

/// f32 GPU against f64 CPU: sums of up to ~100 products of O(1) terms lose ~1e-5 relative.
const GPU_TOL: f64 = 2e-4;
/// Adjoint identity in f64: only rounding separates the two sides.
const ADJ_TOL_F64: f64 = 1e-10;
/// Adjoint identity in f32 on the GPU: two long reductions computed differently.
const ADJ_TOL_F32: f64 = 1e-4;

const B: usize = 37;
const I: usize = 19;
const O: usize = 71;
/// Widths that take the vec4 kernels (multiples of 4, not of the 64-column workgroup).
const I4: usize = 20;
const O4: usize = 68;

fn layer(layout: &mut ParamLayout, act: Activation, residual: bool, i: usize, o: usize, rng: &mut Rng) -> LinearLayer {
    let l = LinearLayer::new(layout, "l", i, o, act, residual, 1.0, rng);
    // Non-zero biases so the bias path is exercised.
    for v in &mut layout.values[l.b.offset..l.b.offset + o] {
        *v = rng.normal_f32() * 0.3;
    }
    l
}

#[test]
fn cpu_linear_tangent_and_backward_match_central_differences() {
    let mut rng = Rng::new(11);
    let (b, i, o) = (5, 7, 6);
    for act in Activation::ALL {
        for residual in [false, true] {
            let o = if residual { i } else { o };
            let mut layout = ParamLayout::new();
            let l = layer(&mut layout, act, residual, i, o, &mut rng);
            let p = to_f64(&layout.values);
            let x = randn(&mut rng, b * i);
            let tx = randn(&mut rng, b * i);
            let u = randn(&mut rng, b * o);
            let (_, z, ty) = ref_cpu::linear_forward(&l, &p, &x, Some(&tx), b);
            // Tangent: d/de f(x + e tx).
            let shifted = |e: f64| {
                let xs: Vec<f64> = x.iter().zip(&tx).map(|(a, t)| a + e * t).collect();
                ref_cpu::linear_forward(&l, &p, &xs, None, b).0
            };
            let (yp, ym) = (shifted(FD_STEP), shifted(-FD_STEP));
            let fd: Vec<f64> = yp.iter().zip(&ym).map(|(a, c)| (a - c) / (2.0 * FD_STEP)).collect();
            close(&format!("{act:?} residual={residual} tangent"), &ty, &fd, FD_TOL);
            // Backward of L = <u, y> against differences in every input and parameter.
            let mut grads = vec![0.0; p.len()];
            let dx = ref_cpu::linear_backward(&l, &p, &mut grads, &u, &x, &z, b);
            let loss = |p: &[f64], x: &[f64]| dot(&u, &ref_cpu::linear_forward(&l, p, x, None, b).0);
            for k in 0..x.len() {
                let (mut a, mut c) = (x.clone(), x.clone());
                a[k] += FD_STEP;
                c[k] -= FD_STEP;
                let fd = (loss(&p, &a) - loss(&p, &c)) / (2.0 * FD_STEP);
                assert!((dx[k] - fd).abs() <= FD_TOL * fd.abs().max(1.0), "{act:?} dx[{k}] {} vs {fd}", dx[k]);
            }
            for k in 0..p.len() {
                let (mut a, mut c) = (p.clone(), p.clone());
                a[k] += FD_STEP;
                c[k] -= FD_STEP;
                let fd = (loss(&a, &x) - loss(&c, &x)) / (2.0 * FD_STEP);
                assert!(
                    (grads[k] - fd).abs() <= FD_TOL * fd.abs().max(1.0),
                    "{act:?} dparam[{k}] {} vs {fd}",
                    grads[k]
                );
            }
        }
    }
}

#[test]
fn cpu_adjoint_identity_per_layer_and_residual_mlp() {
    let mut rng = Rng::new(12);
    let b = 9;
    for act in Activation::ALL {
        let mut layout = ParamLayout::new();
        let net = Mlp::new(&mut layout, "m", &[5, 13, 13, 13, 3], act, true, &mut rng);
        assert!(net.layers[1].residual && net.layers[2].residual);
        let p = to_f64(&layout.values);
        // The whole MLP through the tape's f64 twin.
        let mut t = Tape::new();
        let x = t.input("x", b, 5, true);
        let y = net.forward(&mut t, x, Weights::Live);
        let t = t.finish().unwrap();
        let mut feed = Feed::new();
        feed.set(x, randn(&mut rng, b * 5)).set_tangent(x, randn(&mut rng, b * 5));
        let check = Check { tape: &t, params: p.clone(), ema: p.clone(), feed, trainable: &|_| true };
        check.adjoint(y, &mut rng).unwrap_or_else(|e| panic!("{act:?} MLP: {e}"));
        // Each layer alone on the reference functions.
        let mut xl = randn(&mut rng, b * 5);
        for (l, layer) in net.layers.iter().enumerate() {
            let tx = randn(&mut rng, xl.len());
            let (y, z, ty) = ref_cpu::linear_forward(layer, &p, &xl, Some(&tx), b);
            let ul = randn(&mut rng, y.len());
            let mut g = vec![0.0; p.len()];
            let jt = ref_cpu::linear_backward(layer, &p, &mut g, &ul, &xl, &z, b);
            let (lhs, rhs) = (dot(&ul, &ty), dot(&jt, &tx));
            assert!(relative(lhs, rhs) < ADJ_TOL_F64, "{act:?} layer {l}: {lhs} vs {rhs}");
            xl = y;
        }
    }
}

#[test]
fn gpu_linear_forward_tangent_backward_match_cpu() {
    let nn = nn();
    let mut rng = Rng::new(13);
    for (act, (ni, no)) in Activation::ALL.iter().flat_map(|&a| [(a, (I, O)), (a, (I4, O4))]) {
        for residual in [false, true] {
            let no = if residual { ni } else { no };
            check_layer(&nn, &mut rng, Case { act, residual, rows: B, ni, no, tangent: true });
        }
    }
}

/// Every kernel variant the adapter runs, each of its forward blockings alone, on sizes that
/// are not multiples of the blocks: rows not a multiple of 8, 16 or 32, column quads not a
/// multiple of 8 lanes x 2, a large case that takes the largest blocking, scalar widths.
#[test]
fn every_kernel_variant_and_blocking_matches_cpu() {
    let mut rng = Rng::new(16);
    let probe = nn();
    for kernels in LinearKernels::ALL {
        if !kernels.runs_on(&probe.ctx) {
            eprintln!("skipping the {} kernels: this adapter has no 8-lane subgroups", kernels.name());
            continue;
        }
        let full = LinearConfig::new(kernels);
        for blocking in &full.forward {
            let cfg = LinearConfig { forward: vec![*blocking], ..full.clone() };
            let nn = Nn::with_linear(GpuContext::new(&AdapterRequest::default()).unwrap(), cfg);
            for (rows, ni, no) in [(B, I4, O4), (B, I, O), (9, 4, 8), (300, 260, 132)] {
                for (act, residual, tangent) in
                    [(Activation::Silu, false, true), (Activation::Gelu, true, true), (Activation::Tanh, false, false)]
                {
                    let no = if residual { ni } else { no };
                    check_layer(&nn, &mut rng, Case { act, residual, rows, ni, no, tangent });
                }
            }
        }
    }
}

/// The split of a reduction over rows: every row in exactly one split, none of fewer than the
/// minimum rows; one split when the work is small, the grid already large enough or the rows
/// too few.
#[test]
fn row_splits_cover_the_rows_once() {
    let big = SPLIT_MIN_WORK;
    assert_eq!(row_splits(big, 0, 1, 16, SPLIT_MIN_ROWS), (0, 1));
    assert_eq!(row_splits(big, 1, 1, 16, SPLIT_MIN_ROWS), (1, 1));
    assert_eq!(row_splits(big, 127, 1, 16, SPLIT_MIN_ROWS), (127, 1));
    assert_eq!(row_splits(big, 5000, 16, 16, SPLIT_MIN_ROWS), (5000, 1));
    assert_eq!(row_splits(big - 1, 27_648, 1, 16, SPLIT_MIN_ROWS), (27_648, 1));
    assert_eq!(row_splits(big, 27_648, 1, 16, SPLIT_MIN_ROWS), (1728, 16));
    for (rows, groups, target) in
        [(128, 1, 16), (1001, 1, 16), (27_648, 1, 264), (300, 3, 16), (4099, 2, 264), (777, 5, 16)]
    {
        let (per, splits) = row_splits(big, rows, groups, target, SPLIT_MIN_ROWS);
        assert!(splits > 1 && per >= SPLIT_MIN_ROWS, "{rows} rows, {groups} groups: {per} x {splits}");
        assert!(per * splits >= rows && (splits - 1) * per < rows, "{rows} rows: {per} x {splits}");
        assert!(groups * splits <= target + groups, "{rows} rows, {groups} groups: {splits} splits");
    }
}

/// Tall inputs into small layers split dW and db over the rows (partials, then split_sum.wgsl in
/// split order), on every kernel variant the adapter runs: against the reference with rows that
/// are not multiples of the split or the blocks (and 1 row, which does not split), odd and vec4
/// widths, dW split alone and with db, every gradient accumulated twice; and the same bytes on a
/// rerun.
#[test]
fn split_weight_and_bias_gradients_match_cpu_and_rerun_bit_identically() {
    let mut rng = Rng::new(17);
    let probe = nn();
    for kernels in LinearKernels::ALL {
        if !kernels.runs_on(&probe.ctx) {
            eprintln!("skipping the {} kernels: this adapter has no 8-lane subgroups", kernels.name());
            continue;
        }
        let nn = Nn::with_linear(GpuContext::new(&AdapterRequest::default()).unwrap(), LinearConfig::new(kernels));
        // (rows, in, out): db and dW split (vec4 and scalar widths), db alone, dW alone, 1 row.
        for (rows, ni, no) in [(16_411, 8, 68), (20_003, 7, 53), (2053, 4, 36), (8191, 128, 4), (1, 4, 8), (1, 3, 5)] {
            for act in [Activation::Silu, Activation::Identity] {
                check_layer(&nn, &mut rng, Case { act, residual: false, rows, ni, no, tangent: true });
            }
        }
        rerun_bit_identical(&nn, &mut rng, 20_203, 16, 52);
    }
}

/// A split backward (act_bias and dW each with their split sum) run twice from cleared
/// gradients gives the same bytes.
fn rerun_bit_identical(nn: &Nn, rng: &mut Rng, rows: usize, ni: usize, no: usize) {
    let ctx = &nn.ctx;
    let mut layout = ParamLayout::new();
    let l = layer(&mut layout, Activation::Gelu, false, ni, no, rng);
    let store = ParamStore::upload(ctx, &layout).unwrap();
    let t = |n, r, c, v: &[f64]| Tensor::from_host(ctx, n, r, c, &f32v(v)).unwrap();
    let (x, z, dy) = (
        t("x", rows, ni, &randn(rng, rows * ni)),
        t("z", rows, no, &randn(rng, rows * no)),
        t("dy", rows, no, &randn(rng, rows * no)),
    );
    let (dz, dx) = (Tensor::zeros(ctx, "dz", rows, no), Tensor::zeros(ctx, "dx", rows, ni));
    let mut prog = Program::new();
    let inp = BackwardIn { dy: &dy, x: &x, z: &z };
    record_linear_backward(nn, &mut prog, Some(&dx), store.grads.gpu(), &dz, inp, store.params.gpu(), &l).unwrap();
    assert_eq!(prog.len(), 5, "{}: act_bias, db sum, dW, dW sum, dx", nn.options.linear.kernels.name());
    let mut runs = Vec::new();
    for _ in 0..2 {
        store.grads.write(ctx, &vec![0.0; store.grads.len()]).unwrap();
        prog.submit(ctx);
        runs.push(store.grads.read(ctx).unwrap().iter().map(|v| v.to_bits()).collect::<Vec<u32>>());
    }
    assert!(runs[0] == runs[1], "{}: a rerun changed the gradient bytes", nn.options.linear.kernels.name());
}

struct Case {
    act: Activation,
    residual: bool,
    rows: usize,
    ni: usize,
    no: usize,
    tangent: bool,
}

/// Forward (with tangent if asked) and backward of one layer, recorded once and run twice,
/// against the f64 reference: the gradients (dx included) hold twice the reference.
fn check_layer(nn: &Nn, rng: &mut Rng, c: Case) {
    let ctx = &nn.ctx;
    let Case { act, residual, rows, ni, no: o, tangent } = c;
    let mut layout = ParamLayout::new();
    let _pad = layout.add("pad", &[3], vec![0.0; 3]);
    let l = layer(&mut layout, act, residual, ni, o, rng);
    let store = ParamStore::upload(ctx, &layout).unwrap();
    let p = to_f64(&layout.values);
    let (x, tx, dy) = (randn(rng, rows * ni), randn(rng, rows * ni), randn(rng, rows * o));
    let t = |n, r, c, v: &[f64]| Tensor::from_host(ctx, n, r, c, &f32v(v)).unwrap();
    let (gx, gtx, gdy) = (t("x", rows, ni, &x), t("tx", rows, ni, &tx), t("dy", rows, o, &dy));
    let (y, z, ty, dz, dx) = (
        Tensor::zeros(ctx, "y", rows, o),
        Tensor::zeros(ctx, "z", rows, o),
        Tensor::zeros(ctx, "ty", rows, o),
        Tensor::zeros(ctx, "dz", rows, o),
        Tensor::zeros(ctx, "dx", rows, ni),
    );
    let mut prog = Program::new();
    let out = ForwardOut { y: &y, z: &z, ty: &ty };
    record_linear_forward(nn, &mut prog, out, &gx, tangent.then_some(&gtx), store.params.gpu(), &l).unwrap();
    let inp = BackwardIn { dy: &gdy, x: &gx, z: &z };
    record_linear_backward(nn, &mut prog, Some(&dx), store.grads.gpu(), &dz, inp, store.params.gpu(), &l).unwrap();
    // Run twice: every gradient accumulates (dx too), so the second run holds twice the first.
    prog.submit(ctx);
    prog.submit(ctx);
    let (ry, rz, rty) = ref_cpu::linear_forward(&l, &p, &x, tangent.then_some(&tx[..]), rows);
    let mut grads = vec![0.0; p.len()];
    let rdx = ref_cpu::linear_backward(&l, &p, &mut grads, &dy, &x, &rz, rows);
    let twice = |v: &[f64]| v.iter().map(|g| 2.0 * g).collect::<Vec<f64>>();
    let what = format!(
        "{} kernels {:?}: {act:?} {rows}x{ni}->{o} residual={residual}",
        nn.options.linear.kernels.name(),
        nn.options.linear.forward
    );
    assert_eq!(vec4_path(&l), ni % 4 == 0 && o % 4 == 0, "{what}: vec4 path");
    close(&format!("{what} y"), &read(nn, &y), &ry, GPU_TOL);
    close(&format!("{what} z"), &read(nn, &z), &rz, GPU_TOL);
    if tangent {
        close(&format!("{what} ty"), &read(nn, &ty), &rty, GPU_TOL);
    }
    close(&format!("{what} dx"), &read(nn, &dx), &twice(&rdx), GPU_TOL);
    close(&format!("{what} grads"), &read(nn, store.grads.gpu()), &twice(&grads), GPU_TOL);
}

#[test]
fn gpu_forward_without_tangent_matches_and_rejects_wrong_shapes() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(14);
    let mut layout = ParamLayout::new();
    let l = layer(&mut layout, Activation::Gelu, false, I, O, &mut rng);
    let store = ParamStore::upload(ctx, &layout).unwrap();
    let x = randn(&mut rng, B * I);
    let gx = Tensor::from_host(ctx, "x", B, I, &f32v(&x)).unwrap();
    let (y, z, ty) = (Tensor::zeros(ctx, "y", B, O), Tensor::zeros(ctx, "z", B, O), Tensor::zeros(ctx, "ty", 1, 1));
    let mut prog = Program::new();
    record_linear_forward(&nn, &mut prog, ForwardOut { y: &y, z: &z, ty: &ty }, &gx, None, store.params.gpu(), &l)
        .unwrap();
    prog.submit(ctx);
    let (ry, _, _) = ref_cpu::linear_forward(&l, &to_f64(&layout.values), &x, None, B);
    close("forward without tangent", &read(&nn, &y), &ry, GPU_TOL);
    let bad = Tensor::zeros(ctx, "bad", B, I + 1);
    let e =
        record_linear_forward(&nn, &mut prog, ForwardOut { y: &y, z: &z, ty: &ty }, &bad, None, store.params.gpu(), &l)
            .unwrap_err()
            .to_string();
    assert!(e.contains("shape mismatch in linear input") && e.contains("37x19"), "{e}");
}

#[test]
fn gpu_residual_mlp_matches_cpu_and_satisfies_adjoint_identity() {
    let nn = nn();
    let mut rng = Rng::new(15);
    let rows = 21;
    for widths in [[3, 70, 70, 70, 2], [4, 68, 68, 68, 2]] {
        residual_mlp(&nn, &mut rng, rows, &widths);
    }
}

/// A residual MLP through the tape: GPU against the twin for values, tangents, input and
/// parameter gradients (an MSE loss seeds the backward), and the adjoint identity on the GPU.
fn residual_mlp(nn: &Nn, rng: &mut Rng, rows: usize, widths: &[usize]) {
    let (ni, no) = (widths[0], *widths.last().unwrap());
    let mut layout = ParamLayout::new();
    let net = Mlp::new(&mut layout, "m", widths, Activation::Silu, true, rng);
    assert!(net.layers[1].residual);
    let p = to_f64(&layout.values);
    let mut t = Tape::new();
    let x = t.input_with_grad("x", rows, ni, true);
    let target = t.input("target", rows, no, false);
    let y = net.forward(&mut t, x, Weights::Live);
    t.regression_loss("mse", y, target, false, 1.0);
    let t = t.finish().unwrap();
    let (xv, v) = (randn(rng, rows * ni), randn(rng, rows * ni));
    let mut feed = Feed::new();
    feed.set(x, to_f64(&f32v(&xv)))
        .set_tangent(x, to_f64(&f32v(&v)))
        .set(target, to_f64(&f32v(&randn(rng, rows * no))));
    let check = Check { tape: &t, params: p.clone(), ema: p, feed, trainable: &|_| true };
    check.gpu(nn, &layout, None).unwrap_or_else(|e| panic!("{widths:?}: {e}"));
    check.native(nn, &layout, None).unwrap_or_else(|e| panic!("{widths:?}: {e}"));
    // <u, J v> on the GPU: u = 2 (y - target) / rows is the MSE's output gradient.
    let store = ParamStore::upload(&nn.ctx, &layout).unwrap();
    let g = GpuTape::compile(nn, &t, &store, Mode::Train, &|_| true, 1).unwrap();
    for (var, d) in check.feed.values() {
        g.write(nn, *var, &f32v(d)).unwrap();
    }
    g.write_tangent(nn, x, &f32v(&v)).unwrap();
    g.submit(nn, 0);
    let (yv, ty) = (to_f64(&g.read(nn, y).unwrap()), to_f64(&g.read_tangent(nn, y).unwrap().unwrap()));
    let tv = check.feed.value(target).unwrap();
    let u: Vec<f64> = yv.iter().zip(tv).map(|(a, b)| 2.0 * (a - b) / rows as f64).collect();
    let jtu = to_f64(&g.read_grad(nn, x).unwrap().unwrap());
    let (lhs, rhs) = (dot(&u, &ty), dot(&jtu, &to_f64(&f32v(&v))));
    assert!(relative(lhs, rhs) < ADJ_TOL_F32, "GPU residual MLP {widths:?}: <u,Jv> {lhs} vs <J^T u,v> {rhs}");
}
