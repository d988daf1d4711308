//! Losses, reduction, AdamW with parameter groups, EMA, scaled add against the CPU reference; the
//! one-command-buffer training step on the tape (determinism, learning, non-finite detection);
//! checkpoints (full resume with EMA bit-identical, weights-only, PyTorch layout, Python
//! interop); the uniform structs against their WGSL twins; the FMA microbenchmark's values.

use feasibleflow::gpu::{AdapterRequest, GpuContext, shaders};
use feasibleflow::nn::ops::elementwise::{EmaDims, ScaledAddDims, record_ema, record_scaled_add};
use feasibleflow::nn::ops::linear::{ActGradDims, LinearDims, MatmulDims};
use feasibleflow::nn::ops::loss::{LossDims, ReduceDims, RegressionLoss, record_reduce, record_regression_loss};
use feasibleflow::nn::ops::rows::RowDims;
use feasibleflow::nn::optim::AdamDims;
use feasibleflow::nn::ref_cpu::{self, to_f64};
use feasibleflow::nn::{
    Activation, AdamWConfig, GroupSetting, Mlp, MlpOptions, Nn, OptimConfig, Optimizer, ParamLayout, ParamStore,
    Program, Tape, Tensor, Trainer, Var, Weights, checkpoint,
};
use feasibleflow::util::Rng;

/// f32 GPU against f64 CPU for short element-wise chains and sums of a few hundred terms.
const GPU_TOL: f64 = 1e-4;

fn nn() -> Nn {
    Nn::new(GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter"))
}

fn randn(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.normal_f32()).collect()
}

fn close(what: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(1e-3f64, |m, v| m.max(v.abs()));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (*g as f64 - w).abs() / scale;
        assert!(d <= tol, "{what}: index {i}: got {g} want {w} (relative diff {d:e})");
    }
}

#[test]
fn uniform_structs_match_their_wgsl_twins_and_all_shaders_validate() {
    let nn_shaders = feasibleflow::nn::shaders().map(|s| (s.file, s.source));
    for (name, src) in shaders::ALL.iter().copied().chain(nn_shaders) {
        shaders::validate(name, src).unwrap();
    }
    use feasibleflow::nn::ops::{
        classify, elementwise, embed, join, linear, loss, meanflow_loss, norm, policy, pool, rows,
    };
    let cases: [(&str, &str, usize); 27] = [
        (rows::NN_ROWS, "RowDims", size_of::<RowDims>()),
        (join::NN_ADD, "AddDims", size_of::<join::AddDims>()),
        (feasibleflow::nn::shared::NN_COLUMNS, "ColumnDims", size_of::<join::ColumnDims>()),
        (embed::NN_EMBED, "EmbedDims", size_of::<embed::EmbedDims>()),
        (embed::NN_EMBED_BACKWARD, "EmbedDims", size_of::<embed::EmbedDims>()),
        (norm::NN_LAYERNORM, "NormDims", size_of::<norm::NormDims>()),
        (norm::NN_LAYERNORM_BACKWARD, "NormDims", size_of::<norm::NormDims>()),
        (pool::NN_POOL, "PoolDims", size_of::<pool::PoolDims>()),
        (pool::NN_POOL_BACKWARD, "PoolDims", size_of::<pool::PoolDims>()),
        (classify::NN_CLASSIFY, "ClassifyDims", size_of::<classify::ClassifyDims>()),
        (classify::NN_RANK, "RankDims", size_of::<classify::RankDims>()),
        (policy::NN_GAUSSIAN, "GaussianDims", size_of::<policy::GaussianDims>()),
        (policy::NN_PPO, "PpoDims", size_of::<policy::PpoDims>()),
        (linear::NN_LINEAR, "LinearDims", size_of::<LinearDims>()),
        (linear::NN_LINEAR4, "LinearDims", size_of::<LinearDims>()),
        (linear::NN_MATMUL4, "MatmulDims", size_of::<MatmulDims>()),
        (linear::NN_LINEAR_BACKWARD, "ActGradDims", size_of::<ActGradDims>()),
        (linear::NN_MATMUL, "MatmulDims", size_of::<MatmulDims>()),
        (loss::NN_LOSS, "LossDims", size_of::<LossDims>()),
        (meanflow_loss::NN_MEANFLOW_LOSS, "LossDims", size_of::<LossDims>()),
        (linear::NN_LINEAR_TILED, "LinearDims", size_of::<LinearDims>()),
        (linear::NN_MATMUL_TILED, "MatmulDims", size_of::<MatmulDims>()),
        (feasibleflow::nn::shared::NN_REDUCE, "ReduceDims", size_of::<ReduceDims>()),
        (elementwise::NN_ADAMW, "AdamDims", size_of::<AdamDims>()),
        (elementwise::NN_EMA, "EmaDims", size_of::<EmaDims>()),
        (elementwise::NN_SCALED_ADD, "ScaledAddDims", size_of::<ScaledAddDims>()),
        (feasibleflow::nn::bench::NN_FMA_PEAK, "FmaDims", size_of::<feasibleflow::nn::bench::FmaDims>()),
    ];
    for (src, name, size) in cases {
        let module = shaders::validate(name, src).unwrap();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (h, _) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).expect("struct present");
        assert_eq!(layouter[h].size as usize, size, "{name}: WGSL and Rust sizes");
    }
}

#[test]
fn gpu_losses_match_cpu_reference() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(21);
    let (rows, cols) = (77, 3);
    let y = randn(&mut rng, rows * cols);
    let t = randn(&mut rng, rows * cols);
    let gy = Tensor::from_host(ctx, "y", rows, cols, &y).unwrap();
    let gt = Tensor::from_host(ctx, "t", rows, cols, &t).unwrap();
    for (l1, p) in [(false, 0.0), (true, 0.0), (false, 1.0), (false, 0.5)] {
        let loss = RegressionLoss { l1, p, c: 1e-3, scale: 1.0 / rows as f32 };
        let dy = Tensor::zeros(ctx, "dy", rows, cols);
        let row = Tensor::zeros(ctx, "row", 1, rows);
        let total = Tensor::zeros(ctx, "total", 1, 3);
        let mut prog = Program::new();
        record_regression_loss(&nn, &mut prog, &dy, &row, &gy, &gt, loss).unwrap();
        record_reduce(&nn, &mut prog, &total, &row, false, 2).unwrap();
        prog.submit(ctx);
        let (want, wdy) =
            ref_cpu::regression_loss(&to_f64(&y), &to_f64(&t), cols, l1, p as f64, 1e-3, 1.0 / rows as f64);
        close(&format!("loss l1={l1} p={p}"), &total.read(ctx).unwrap()[2..], &[want], GPU_TOL);
        close(&format!("dy l1={l1} p={p}"), &dy.read(ctx).unwrap(), &wdy, GPU_TOL);
    }
    let bad = Tensor::zeros(ctx, "bad", rows, cols + 1);
    let row = Tensor::zeros(ctx, "row", 1, rows);
    let e = record_regression_loss(
        &nn,
        &mut Program::new(),
        &bad,
        &row,
        &gy,
        &gt,
        RegressionLoss { l1: false, p: 0.0, c: 0.0, scale: 1.0 },
    );
    assert!(e.unwrap_err().to_string().contains("loss gradient"));
}

#[test]
fn gpu_adamw_with_groups_clipping_ema_and_scaled_add_match_cpu() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(22);
    let n = 1000;
    let mut layout = ParamLayout::new();
    layout.set_group("a");
    layout.add("p", &[n], randn(&mut rng, n));
    layout.set_group("frozen");
    layout.add("q", &[37], randn(&mut rng, 37));
    layout.set_group("slow");
    layout.add("r", &[n + 3], randn(&mut rng, n + 3));
    let mut store = ParamStore::upload(ctx, &layout).unwrap();
    store.enable_ema(ctx);
    let adam = AdamWConfig { weight_decay: 0.1, clip: 5.0, ..Default::default() };
    let cfg = OptimConfig::new(adam)
        .group("frozen", GroupSetting { trainable: false, ..Default::default() })
        .group("slow", GroupSetting { lr_scale: 0.25, ema_decay: 0.9, ..Default::default() });
    let mut prog = Program::new();
    let opt = Optimizer::record(&nn, &mut prog, &store, cfg.clone()).unwrap();
    let runs = store.group_runs();
    assert_eq!(runs.iter().map(|r| r.group.as_str()).collect::<Vec<_>>(), ["a", "frozen", "slow"]);
    let len = store.len();
    let (mut p, mut m, mut v) = (to_f64(&layout.values), vec![0.0; len], vec![0.0; len]);
    let mut ema = p.clone();
    for step in 1..=3u64 {
        let g = randn(&mut rng, len);
        store.grads.write(ctx, &g).unwrap();
        opt.set_step(&nn, step, 1e-2);
        prog.submit(ctx);
        // The clipping norm is global; each group then steps at its own rate.
        let g = to_f64(&g);
        let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
        let clip = (adam.clip as f64 / (norm + 1e-6)).min(1.0);
        for r in &runs {
            let s = cfg.setting(&r.group);
            let span = r.offset..r.offset + r.len;
            if s.trainable {
                let gs: Vec<f64> = g[span.clone()].iter().map(|x| x * clip).collect();
                let unclipped = AdamWConfig { clip: 0.0, ..adam };
                let lr = 1e-2 * s.lr_scale as f64;
                ref_cpu::adamw(
                    &mut p[span.clone()],
                    &mut m[span.clone()],
                    &mut v[span.clone()],
                    &gs,
                    &unclipped,
                    step,
                    lr,
                );
            }
            if s.ema_decay > 0.0 {
                ref_cpu::ema(&mut ema[span.clone()], &p[span], s.ema_decay as f64);
            }
        }
    }
    close("adamw params", &store.params.read(ctx).unwrap(), &p, GPU_TOL);
    close("adamw m", &store.m.read(ctx).unwrap(), &m, GPU_TOL);
    close("adamw v", &store.v.read(ctx).unwrap(), &v, GPU_TOL);
    close("ema", &store.ema.as_ref().unwrap().read(ctx).unwrap(), &ema, GPU_TOL);
    let frozen = &runs[1];
    let q0 = &layout.values[frozen.offset..frozen.offset + 37];
    assert_eq!(&store.params.read(ctx).unwrap()[frozen.offset..frozen.offset + 37], q0, "frozen group untouched");
    // An unknown group is refused.
    let bad = OptimConfig::default().group("nope", GroupSetting::default());
    assert!(Optimizer::record(&nn, &mut Program::new(), &store, bad).is_err());
    // Row-scaled add on an odd shape.
    let (r, c) = (263, 3);
    let (a, s, b) = (randn(&mut rng, r * c), randn(&mut rng, r), randn(&mut rng, r * c));
    let t = |name, rr, cc, d: &[f32]| Tensor::from_host(ctx, name, rr, cc, d).unwrap();
    let (ga, gs, gb, out) = (t("a", r, c, &a), t("s", r, 1, &s), t("b", r, c, &b), Tensor::zeros(ctx, "o", r, c));
    let mut prog = Program::new();
    record_scaled_add(&nn, &mut prog, &out, &ga, &gs, &gb, -1.0).unwrap();
    prog.submit(ctx);
    let want = ref_cpu::scaled_add(&to_f64(&a), &to_f64(&s), &to_f64(&b), c, -1.0);
    close("scaled add", &out.read(ctx).unwrap(), &want, GPU_TOL);
    // The stand-alone EMA kernel over a whole vector.
    let e0 = randn(&mut rng, n);
    let ema_t = Tensor::from_host(ctx, "ema", 1, n, &e0).unwrap();
    let src = Tensor::from_host(ctx, "src", 1, n, &randn(&mut rng, n)).unwrap();
    let mut prog = Program::new();
    record_ema(&nn, &mut prog, &ema_t, &src, 0.9).unwrap();
    prog.submit(ctx);
    let mut want = to_f64(&e0);
    ref_cpu::ema(&mut want, &to_f64(&src.read(ctx).unwrap()), 0.9);
    close("ema kernel", &ema_t.read(ctx).unwrap(), &want, GPU_TOL);
}

/// A small MeanFlow-style regression run on the tape, with an EMA: batches from
/// Rng::stream(seed, step) so any step can be replayed.
struct Run {
    store: ParamStore,
    step: Trainer,
    vars: [Var; 4],
    seed: u64,
}

const ROWS: usize = 45;

#[test]
fn ema_warmup_follows_the_standard_formula() {
    use feasibleflow::nn::ema_decay;
    // min(decay, (1 + n) / (10 + n)): 1/10, 9/18, 81/90, and 0.999 once (1 + n) / (10 + n) passes it.
    assert_eq!(ema_decay(0.999, 0, true), 0.1);
    assert_eq!(ema_decay(0.999, 8, true), 0.5);
    assert_eq!(ema_decay(0.999, 80, true), 0.9);
    assert_eq!(ema_decay(0.999, 8990, true), (8991.0f64 / 9000.0) as f32);
    assert_eq!(ema_decay(0.999, 8991, true), 0.999);
    assert_eq!(ema_decay(0.999, 0, false), 0.999);
    // On the device, by hand: the parameters are set to 10, 20, 0 before updates 1, 2, 3 (the
    // step itself moves nothing: zero gradients), the EMA starts at the initial 0:
    // 0.1 * 0 + 0.9 * 10 = 9; 2/11 * 9 + 9/11 * 20 = 18; 3/12 * 18 + 9/12 * 0 = 4.5.
    let nn = nn();
    let ctx = &nn.ctx;
    let n = 301;
    let mut layout = ParamLayout::new();
    layout.set_group("g");
    layout.add("p", &[n], vec![0.0; n]);
    let mut store = ParamStore::upload(ctx, &layout).unwrap();
    store.enable_ema(ctx);
    let cfg = OptimConfig::new(AdamWConfig::default())
        .group("g", GroupSetting { ema_decay: 0.999, ..Default::default() })
        .with_ema_warmup(true);
    let mut prog = Program::new();
    let opt = Optimizer::record(&nn, &mut prog, &store, cfg).unwrap();
    store.grads.write(ctx, &vec![0.0; n]).unwrap();
    for (step, (p, want)) in [(10.0f32, 9.0f32), (20.0, 18.0), (0.0, 4.5)].into_iter().enumerate() {
        store.params.write(ctx, &vec![p; n]).unwrap();
        opt.set_step(&nn, step as u64 + 1, 1e-3);
        prog.submit(ctx);
        let e = store.ema.as_ref().unwrap().read(ctx).unwrap();
        assert!(e.iter().all(|&x| (x - want).abs() <= 1e-5 * want), "update {}: ema {} want {want}", step + 1, e[0]);
    }
}

fn run_layout(seed: u64) -> (ParamLayout, Mlp) {
    let mut rng = Rng::new(seed);
    let mut layout = ParamLayout::new();
    let opts = MlpOptions { act: Activation::Silu, residual: true, layernorm: true };
    let net = Mlp::with_options(&mut layout, "net", &[4, 33, 33, 2], opts, &mut rng);
    (layout, net)
}

impl Run {
    fn new(nn: &Nn, seed: u64) -> Self {
        let (layout, net) = run_layout(seed);
        let mut store = ParamStore::upload(&nn.ctx, &layout).unwrap();
        store.enable_ema(&nn.ctx);
        Self::with_store(nn, store, &net, seed)
    }

    fn with_store(nn: &Nn, store: ParamStore, net: &Mlp, seed: u64) -> Self {
        let mut t = Tape::new();
        let x = t.input("x", ROWS, 4, true);
        let v = t.input("v", ROWS, 2, false);
        let h = t.input("h", ROWS, 1, false);
        let u = net.forward(&mut t, x, Weights::Live);
        let du = t.tangent_of(u);
        let target = t.scaled_add(v, h, du, -1.0);
        t.adaptive_regression_loss("meanflow", u, target, false, 0.5, 1e-3, 1.0);
        let cfg = OptimConfig::new(AdamWConfig { clip: 1.0, weight_decay: 1e-4, ..Default::default() })
            .group("main", GroupSetting { ema_decay: 0.95, ..Default::default() });
        let step = Trainer::new(nn, &t.finish().unwrap(), &store, cfg, 64).unwrap();
        Self { store, step, vars: [x, x, v, h], seed }
    }

    fn steps(&mut self, nn: &Nn, n: usize) {
        let [x, _, v, h] = self.vars;
        for _ in 0..n {
            let mut r = Rng::stream(self.seed, self.step.step);
            let xs: Vec<f32> = (0..ROWS * 4).map(|_| r.normal_f32()).collect();
            let vs: Vec<f32> = (0..ROWS * 2).map(|i| xs[(i / 2) * 4 + i % 2] * 0.5 - 0.3).collect();
            let hs: Vec<f32> = (0..ROWS).map(|_| r.f64() as f32).collect();
            let tx: Vec<f32> = (0..ROWS * 4).map(|i| if i % 4 < 2 { vs[(i / 4) * 2 + i % 4] } else { 1.0 }).collect();
            let g = &self.step.tape;
            g.write(nn, x, &xs).unwrap();
            g.write_tangent(nn, x, &tx).unwrap();
            g.write(nn, v, &vs).unwrap();
            g.write(nn, h, &hs).unwrap();
            self.step.submit(nn, 3e-3);
        }
    }

    fn ema(&self, nn: &Nn) -> Vec<f32> {
        self.store.ema.as_ref().unwrap().read(&nn.ctx).unwrap()
    }
}

fn temp_dir(what: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ff-nn-{what}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn training_is_bit_identical_across_runs_learns_and_resumes_with_ema_from_a_checkpoint() {
    let nn = nn();
    let mut a = Run::new(&nn, 5);
    let mut b = Run::new(&nn, 5);
    a.steps(&nn, 60);
    b.steps(&nn, 60);
    let (la, lb) = (a.step.read_losses(&nn).unwrap(), b.step.read_losses(&nn).unwrap());
    assert_eq!(la.len(), 60);
    assert!(la.iter().zip(&lb).all(|(x, y)| x.1[0].to_bits() == y.1[0].to_bits()), "same seed, same losses");
    let first: f32 = la[..10].iter().map(|l| l.1[0]).sum();
    let last: f32 = la[50..].iter().map(|l| l.1[0]).sum();
    assert!(last < 0.7 * first, "loss falls: first ten {first}, last ten {last}");

    // Save at 60, continue a to 90; a fresh run loads (weights, moments, EMA, step) and
    // continues to 90: identical losses, weights and EMA.
    let dir = temp_dir("ckpt");
    let path = dir.join("run.safetensors");
    let extra =
        checkpoint::ExtraTensor { name: "gmm.means".into(), shape: vec![2, 3], data: vec![1., 2., 3., 4., 5., 6.] };
    checkpoint::save(&nn.ctx, &a.store, a.step.step, &[("what", "test".into())], &[extra.clone()], &path).unwrap();
    a.steps(&nn, 30);
    let (layout, net) = run_layout(99);
    let mut store = ParamStore::upload(&nn.ctx, &layout).unwrap();
    let loaded = checkpoint::load(&nn.ctx, &mut store, &path).unwrap();
    assert!(loaded.had_ema && store.ema.is_some());
    assert_eq!((loaded.step, loaded.meta.get("what").map(String::as_str)), (60, Some("test")));
    assert_eq!(loaded.extras, vec![extra]);
    let mut c = Run::with_store(&nn, store, &net, 5);
    c.step.step = loaded.step;
    c.steps(&nn, 30);
    let (la, lc) = (a.step.read_losses(&nn).unwrap(), c.step.read_losses(&nn).unwrap());
    let la: Vec<u32> = la.iter().filter(|l| l.0 > 60).map(|l| l.1[0].to_bits()).collect();
    let lc: Vec<u32> = lc.iter().filter(|l| l.0 > 60).map(|l| l.1[0].to_bits()).collect();
    assert_eq!(la.len(), 30);
    assert_eq!(la, lc, "resumed run matches the uninterrupted one");
    assert_eq!(a.store.params.read(&nn.ctx).unwrap(), c.store.params.read(&nn.ctx).unwrap());
    assert_eq!(a.ema(&nn), c.ema(&nn), "EMA resumes exactly");
    assert_ne!(a.ema(&nn), a.store.params.read(&nn.ctx).unwrap(), "the EMA is its own copy");

    // A checkpoint of another architecture is refused, naming the tensor; so are empty and
    // truncated files.
    let mut layout = ParamLayout::new();
    let _ = Mlp::new(&mut layout, "net", &[4, 32, 33, 2], Activation::Silu, false, &mut Rng::new(1));
    let mut other = ParamStore::upload(&nn.ctx, &layout).unwrap();
    let e = checkpoint::load(&nn.ctx, &mut other, &path).unwrap_err().to_string();
    assert!(e.contains("net.0.weight") && e.contains("expected"), "{e}");
    std::fs::write(dir.join("trunc.safetensors"), &std::fs::read(&path).unwrap()[..100]).unwrap();
    let e = checkpoint::load(&nn.ctx, &mut other, &dir.join("trunc.safetensors")).unwrap_err().to_string();
    assert!(e.contains("not a safetensors file"), "{e}");
    std::fs::write(dir.join("empty.safetensors"), b"").unwrap();
    let e = checkpoint::load_weights(&nn.ctx, &mut other, &dir.join("empty.safetensors")).unwrap_err().to_string();
    assert!(e.contains("empty file"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn weights_only_load_restarts_the_ema_from_the_loaded_weights() {
    let nn = nn();
    let mut a = Run::new(&nn, 8);
    a.steps(&nn, 20);
    let dir = temp_dir("weights");
    let path = dir.join("w.safetensors");
    checkpoint::save_weights(&nn.ctx, &a.store, checkpoint::Source::Live, &[], &path).unwrap();
    let (layout, net) = run_layout(3);
    let mut store = ParamStore::upload(&nn.ctx, &layout).unwrap();
    store.enable_ema(&nn.ctx);
    checkpoint::load_weights(&nn.ctx, &mut store, &path).unwrap();
    let w = a.store.params.read(&nn.ctx).unwrap();
    assert_eq!(store.params.read(&nn.ctx).unwrap(), w);
    assert_eq!(store.ema.as_ref().unwrap().read(&nn.ctx).unwrap(), w, "the EMA starts from the loaded weights");
    assert!(store.m.read(&nn.ctx).unwrap().iter().all(|&x| x == 0.0), "no optimizer state from a weights file");
    // Training from there moves the EMA away from its start, towards the new weights.
    let mut c = Run::with_store(&nn, store, &net, 8);
    c.steps(&nn, 3);
    assert_ne!(c.ema(&nn), w);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The Python check (tests/python/check_weights.py): reads the crate's weights file with
/// `safetensors.numpy`, checks the documented names and PyTorch shapes and values, writes a file
/// of its own that the crate loads back.
#[test]
fn weights_files_round_trip_through_python_safetensors() {
    let ok = std::process::Command::new("python3")
        .args(["-c", "import safetensors, numpy"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!(
            "SKIPPED weights_files_round_trip_through_python_safetensors: python3 with safetensors and numpy is not installed"
        );
        return;
    }
    let nn = nn();
    let mut rng = Rng::new(9);
    let mut layout = ParamLayout::new();
    let opts = MlpOptions { act: Activation::Silu, residual: false, layernorm: true };
    let _ = Mlp::with_options(&mut layout, "enc", &[3, 5, 2], opts, &mut rng);
    let store = ParamStore::upload(&nn.ctx, &layout).unwrap();
    let dir = temp_dir("py");
    let (ours, theirs) = (dir.join("ours.safetensors"), dir.join("theirs.safetensors"));
    checkpoint::save_weights(&nn.ctx, &store, checkpoint::Source::Live, &[("note", "x".into())], &ours).unwrap();
    // What Python must find: names, [out, in] shapes, and the device values transposed.
    let w0 = &layout.values[store.find("enc.0.weight").unwrap().id.offset..][..15];
    let expect = format!(
        "{{\"enc.0.weight\": [[5, 3], {:?}], \"enc.0.bias\": [[5], null], \"enc.1.norm.weight\": [[5], null], \"enc.1.norm.bias\": [[5], null], \"enc.1.weight\": [[2, 5], null], \"enc.1.bias\": [[2], null]}}",
        (0..15).map(|k| w0[(k % 3) * 5 + k / 3]).collect::<Vec<_>>()
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_weights.py");
    let out = std::process::Command::new("python3")
        .args([script, ours.to_str().unwrap(), theirs.to_str().unwrap(), &expect])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // Python wrote every tensor doubled: the crate loads it back in its own layout.
    let mut back = ParamStore::upload(&nn.ctx, &layout).unwrap();
    checkpoint::load_weights(&nn.ctx, &mut back, &theirs).unwrap();
    let got = back.params.read(&nn.ctx).unwrap();
    for s in &store.specs {
        let r = s.id.offset..s.id.offset + s.id.len;
        let want: Vec<f32> = layout.values[r.clone()].iter().map(|v| 2.0 * v).collect();
        assert_eq!(&got[r], want.as_slice(), "{}", s.name);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn non_finite_loss_is_reported_with_its_step_and_name() {
    let nn = nn();
    let mut run = Run::new(&nn, 6);
    run.steps(&nn, 3);
    let mut bad = vec![0f32; ROWS * 2];
    bad[7] = f32::NAN;
    run.step.tape.write(&nn, run.vars[2], &bad).unwrap();
    run.step.submit(&nn, 1e-3);
    let e = run.step.read_losses(&nn).unwrap_err().to_string();
    assert_eq!(e, "non-finite loss meanflow at step 4");
}

#[test]
fn fma_microbenchmark_stores_the_cpu_values() {
    let nn = nn();
    let (gflops, out) = feasibleflow::nn::bench::fma_peak(&nn, 640, 100, 1).unwrap();
    assert!(gflops > 0.0);
    let got = out.read(&nn.ctx).unwrap();
    for (i, g) in got.iter().enumerate() {
        let want = feasibleflow::nn::bench::fma_peak_cpu(i, 100);
        assert!((g - want).abs() <= 1e-5 * want.abs(), "invocation {i}: {g} vs {want}");
    }
}
