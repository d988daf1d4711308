//! The native executor (nn::tape::native): every op against the f64 twin on awkward sizes (one
//! row, odd widths, rows past every parallel split and the tall-K weight-gradient path, sets
//! with no kept element), a training run that agrees with the wgpu executor's after several
//! AdamW steps, and bytes that do not depend on the thread count or the rerun. (The whole
//! networks of the planner are compared with the twin in tests/model_grad.rs, the composite and
//! MeanFlow tapes in tests/nn_tape.rs, both on each executor.)

mod nn_common;

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::nn::check::Check;
use feasibleflow::nn::ref_cpu::to_f64;
use feasibleflow::nn::tape::cpu::Feed;
use feasibleflow::nn::{
    Activation, AdamWConfig, Executor, LinearLayer, Mlp, MlpOptions, Nn, OptimConfig, ParamLayout, ParamStore,
    SetEncoder, Tape, Trainer, Var, Weights,
};
use feasibleflow::util::Rng;
use nn_common::*;

fn rand32(rng: &mut Rng, n: usize) -> Vec<f64> {
    to_f64(&f32v(&randn(rng, n)))
}

/// Compares `tape` (its feed, every parameter trainable) on the native executor with the twin.
fn native_matches_twin(nn: &Nn, what: &str, t: &Tape, layout: &ParamLayout, feed: Feed) {
    let p = to_f64(&layout.values);
    let check = Check { tape: t, params: p.clone(), ema: p, feed, trainable: &|_| true };
    check.native(nn, layout, None).unwrap_or_else(|e| panic!("{what}: {e}"));
}

#[test]
fn every_op_matches_the_twin_on_awkward_sizes() {
    let nn = nn();
    let mut rng = Rng::new(5);
    // Linear layers: one row, odd widths, every activation, residual, and row counts past the
    // row-block split (129) and into the tall-K weight gradient (4500 rows into a 5 x 7 weight).
    for (rows, ni, no, residual) in [(1, 1, 1, false), (3, 7, 65, false), (129, 13, 13, true), (4500, 5, 7, false)] {
        for act in Activation::ALL {
            let mut layout = ParamLayout::new();
            let l = LinearLayer::new(&mut layout, "l", ni, no, act, residual, 1.0, &mut rng);
            layout.values.iter_mut().for_each(|v| *v += rng.normal_f32() * 0.1);
            let mut t = Tape::new();
            let x = t.input_with_grad("x", rows, ni, true);
            let target = t.input("target", rows, no, false);
            let y = t.linear(x, &l, Weights::Live, "linear");
            t.regression_loss("mse", y, target, false, 1.0);
            let t = t.finish().unwrap();
            let mut feed = Feed::new();
            feed.set(x, rand32(&mut rng, rows * ni)).set_tangent(x, rand32(&mut rng, rows * ni));
            feed.set(target, rand32(&mut rng, rows * no));
            native_matches_twin(
                &nn,
                &format!("linear {rows}x{ni}->{no} {act:?} residual={residual}"),
                &t,
                &layout,
                feed,
            );
        }
    }
    // LayerNorm MLPs of width 1 and 13, one row and many (past the row-parallel split).
    for (rows, width) in [(1, 13), (700, 13), (40, 1)] {
        let mut layout = ParamLayout::new();
        let opts = MlpOptions { act: Activation::Tanh, residual: true, layernorm: true };
        let m = Mlp::with_options(&mut layout, "m", &[width, width, width], opts, &mut rng);
        layout.values.iter_mut().for_each(|v| *v += rng.normal_f32() * 0.2);
        let mut t = Tape::new();
        let x = t.input_with_grad("x", rows, width, true);
        let target = t.input("target", rows, width, false);
        let y = m.forward(&mut t, x, Weights::Live);
        t.regression_loss("l1", y, target, true, 1.0);
        let t = t.finish().unwrap();
        let mut feed = Feed::new();
        feed.set(x, rand32(&mut rng, rows * width)).set_tangent(x, rand32(&mut rng, rows * width));
        feed.set(target, rand32(&mut rng, rows * width));
        native_matches_twin(&nn, &format!("layernorm {rows}x{width}"), &t, &layout, feed);
    }
    // Set encoders, mean and max: odd set sizes, a set with no kept element, many sets.
    for (sets, n, din) in [(1, 1, 3), (5, 7, 3), (600, 9, 4)] {
        for max_pool in [false, true] {
            let mut layout = ParamLayout::new();
            let enc = SetEncoder::new(
                &mut layout,
                "s",
                &[din, 11, 6],
                &[6, 5],
                MlpOptions::plain(Activation::Silu),
                max_pool,
                &mut rng,
            );
            let mut t = Tape::new();
            let x = t.input_with_grad("x", sets * n, din, true);
            let mask = t.input("mask", sets, n, false);
            let target = t.input("target", sets, 5, false);
            let y = enc.forward(&mut t, x, mask, Weights::Live);
            t.regression_loss("mse", y, target, false, 1.0);
            let t = t.finish().unwrap();
            let mut m: Vec<f64> = (0..sets * n).map(|_| rng.chance(0.6) as u8 as f64).collect();
            if sets > 1 {
                m[n..2 * n].fill(0.0);
            }
            let mut feed = Feed::new();
            feed.set(x, rand32(&mut rng, sets * n * din)).set_tangent(x, rand32(&mut rng, sets * n * din));
            feed.set(mask, m).set(target, rand32(&mut rng, sets * 5));
            native_matches_twin(&nn, &format!("set encoder {sets}x{n} max={max_pool}"), &t, &layout, feed);
        }
    }
}

/// A residual MLP with LayerNorm trained by AdamW (clipping, weight decay) on fixed data.
struct Run {
    layout: ParamLayout,
    tape: Tape,
    x: Var,
    target: Var,
    xs: Vec<f32>,
    ys: Vec<f32>,
}

fn mlp_run(rows: usize, widths: &[usize], seed: u64) -> Run {
    let mut rng = Rng::new(seed);
    let mut layout = ParamLayout::new();
    let opts = MlpOptions { act: Activation::Gelu, residual: true, layernorm: true };
    let m = Mlp::with_options(&mut layout, "m", widths, opts, &mut rng);
    let (ni, no) = (widths[0], *widths.last().unwrap());
    let mut t = Tape::new();
    let x = t.input("x", rows, ni, false);
    let target = t.input("target", rows, no, false);
    let y = m.forward(&mut t, x, Weights::Live);
    t.regression_loss("mse", y, target, false, 1.0);
    let tape = t.finish().unwrap();
    let xs = f32v(&randn(&mut rng, rows * ni));
    let ys = f32v(&randn(&mut rng, rows * no));
    Run { layout, tape, x, target, xs, ys }
}

fn optim() -> OptimConfig {
    OptimConfig::new(AdamWConfig { weight_decay: 0.01, clip: 1.0, ..Default::default() })
}

/// `steps` AdamW updates on `store`; the final parameters and every step's loss.
fn train(nn: &Nn, r: &Run, store: &ParamStore, steps: usize) -> (Vec<f32>, Vec<f32>) {
    let mut tr = Trainer::new(nn, &r.tape, store, optim(), steps).unwrap();
    tr.tape.write(nn, r.x, &r.xs).unwrap();
    tr.tape.write(nn, r.target, &r.ys).unwrap();
    for _ in 0..steps {
        tr.submit(nn, 3e-3);
    }
    let losses = tr.read_losses(nn).unwrap().into_iter().map(|(_, v)| v[0]).collect();
    (store.params.read(&nn.ctx).unwrap(), losses)
}

#[test]
fn a_training_run_agrees_with_the_wgpu_executor() {
    let nn = nn();
    let r = mlp_run(37, &[9, 24, 24, 5], 11);
    let steps = 8;
    let (pg, lg) = train(&nn, &r, &ParamStore::upload(&nn.ctx, &r.layout).unwrap(), steps);
    let (pn, ln) = train(&nn, &r, &ParamStore::host(&r.layout), steps);
    assert!(ln.last() < ln.first(), "the loss falls: {ln:?}");
    // After 8 updates of lr 3e-3 the two differ by f32 rounding only.
    close("losses", &to_f64(&ln), &to_f64(&lg), 1e-4);
    close("parameters", &to_f64(&pn), &to_f64(&pg), 1e-4);
    let moved = pn.iter().zip(&r.layout.values).filter(|(a, b)| a != b).count();
    assert!(moved > pn.len() / 2, "the update moved the parameters ({moved} of {})", pn.len());
}

#[test]
fn native_bytes_do_not_depend_on_the_thread_count_or_the_rerun() {
    let nn = nn();
    // Large enough for every parallel path: row blocks, column sums over blocks, the tall-K
    // weight gradient (4700 rows into 6 x 6 weights), the norm's block partials.
    let r = mlp_run(4700, &[6, 6, 6, 6], 12);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| train(&nn, &r, &ParamStore::host(&r.layout), 3))
    };
    let one = run(1);
    for threads in [2, 3, 1] {
        let other = run(threads);
        assert!(other.0 == one.0, "parameters after 3 steps with {threads} threads equal those with 1");
        assert!(other.1 == one.1, "losses with {threads} threads equal those with 1");
    }
}

#[test]
fn the_engine_keeps_its_executor_and_refuses_a_store_of_the_other() {
    let ctx = GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter");
    let native = Nn::with_executor(ctx, Executor::Native);
    let r = mlp_run(3, &[2, 3], 1);
    let store = ParamStore::new(&native, &r.layout).unwrap();
    assert_eq!(store.executor(), Executor::Native);
    assert!(native.describe().starts_with("native cpu"), "{}", native.describe());
    let gpu = feasibleflow::nn::tape::gpu::GpuTape::compile(
        &native,
        &r.tape,
        &store,
        feasibleflow::nn::tape::gpu::Mode::Forward,
        &|_| false,
        1,
    );
    let e = gpu.err().expect("a GPU tape on host parameters is refused").to_string();
    assert!(e.contains("device store"), "{e}");
}

#[test]
fn the_native_exp_and_tanh_are_within_a_few_ulp() {
    use feasibleflow::nn::act::{exp_f32, tanh_f32};
    let mut worst = 0.0f64;
    let mut x = -87.0f32;
    while x <= 88.0 {
        let (got, want) = (exp_f32(x) as f64, (x as f64).exp());
        worst = worst.max((got - want).abs() / want);
        let t = tanh_f32(x) as f64 - (x as f64).tanh();
        assert!(t.abs() < 2e-7, "tanh({x}): {t:e} off");
        x += 0.0137;
    }
    // 2 ulp of f32 is 2.4e-7 relative.
    assert!(worst < 2.4e-7, "exp relative error {worst:e}");
    assert_eq!(exp_f32(0.0), 1.0);
    assert!(exp_f32(-1e30) >= 0.0 && exp_f32(1e30).is_finite(), "clamped, never NaN");
    assert!(exp_f32(f32::NAN).is_nan(), "a NaN stays NaN (a diverging loss is still caught)");
}
