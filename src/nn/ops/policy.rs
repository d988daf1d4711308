//! The post-training policy terms (shaders/nn/gaussian.wgsl, shaders/nn/ppo.wgsl): the
//! diagonal-Gaussian log-probability of sampled actions under a bounded learnable scale, and
//! PPO's clipped objective on those log-probabilities. The f64 reference is [`reference`]. On
//! the tape: the op [`GaussianLogProb`] and the loss [`Ppo`].
//!
//! Shapes: N rows (trajectories), C coordinates (the 8 x 2 xy increments of an action: 16).
//! - log-probability: mu, a [N, C]; scale logits s [1, C] (one scale per coordinate, shared by
//!   every row) or [N, C]; logp [N, 1]:
//!   sigma = lo + span sigmoid(s), logp_n = sum_k -(a - mu)^2 / (2 sigma^2) - ln sigma - ln(2 pi) / 2.
//!   The sigmoid bounds sigma to (lo, lo + span) with a gradient that never vanishes exactly,
//!   and lo > 0 keeps the density finite however far the optimizer pushes s.
//! - clipped objective: logp, logp_b, adv [N, 1]; rho = exp(logp - logp_b), M = #{adv != 0},
//!   L = -(1/M) sum_{adv != 0} min(rho adv, clip(rho, 1 - eps, 1 + eps) adv), 0 when M = 0;
//!   dL/dlogp = -rho adv / M where the unclipped term is the minimum, 0 where the clipped one
//!   is. The advantages and the behaviour log-probabilities are constants.

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::KernelOptions;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuLoss, CpuOut};
use crate::nn::native::{narrow, narrow_into, to_f64};
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuLoss, GpuOut};
use crate::nn::tape::{Tape, TapeLoss, TapeOp, Var, fmt_shape, shape_err};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

/// Invocations per workgroup of both shaders.
pub const WG: usize = 64;

pub const NN_GAUSSIAN: &str = include_str!("../../../shaders/nn/gaussian.wgsl");
pub const NN_PPO: &str = include_str!("../../../shaders/nn/ppo.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/gaussian.wgsl", NN_GAUSSIAN, "GaussianDims", size_of::<GaussianDims>()),
    Shader::new("nn/ppo.wgsl", NN_PPO, "PpoDims", size_of::<PpoDims>()),
];

pub struct Kernels {
    pub gaussian: Kernel,
    pub gaussian_backward_mu: Kernel,
    pub gaussian_backward_s: Kernel,
    pub ppo: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let gauss = [ReadWrite, Read, Read, Read, Read, Uniform];
        let k = |label, entry| Kernel::new(ctx, label, NN_GAUSSIAN, entry, &gauss);
        Self {
            gaussian: k("nn.gaussian", "forward"),
            gaussian_backward_mu: k("nn.gaussian.backward_mu", "backward_mu"),
            gaussian_backward_s: k("nn.gaussian.backward_s", "backward_s"),
            ppo: Kernel::new(ctx, "nn.ppo", NN_PPO, "main", &[ReadWrite, ReadWrite, Read, Read, Read, Uniform]),
        }
    }
}

/// PPO's clip range of the paper.
pub const PPO_EPS: f32 = 0.2;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GaussianDims {
    pub rows: u32,
    pub cols: u32,
    pub s_rows: u32,
    pub pad0: u32,
    pub lo: f32,
    pub span: f32,
    pub pad1: f32,
    pub pad2: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PpoDims {
    pub n: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
    pub eps: f32,
    pub pad3: f32,
    pub pad4: f32,
    pub pad5: f32,
}

/// The range of the exploration scale sigma = min + (max - min) sigmoid(s), in units of the
/// normalized action (each increment coordinate z-scored over the training set).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianBounds {
    pub min: f32,
    pub max: f32,
}

impl GaussianBounds {
    /// 0.01 keeps the log-density finite and the ratio well conditioned; 0.3 keeps exploration
    /// well inside one standard deviation of the data, so explored plans stay plausible.
    pub const DEFAULT: GaussianBounds = GaussianBounds { min: 0.01, max: 0.3 };

    pub fn span(&self) -> f32 {
        self.max - self.min
    }

    /// The logit s with sigma(s) = `sigma` (strictly inside the bounds): an initial value.
    pub fn logit_of(&self, sigma: f64) -> f64 {
        let p = (sigma - self.min as f64) / self.span() as f64;
        assert!(p > 0.0 && p < 1.0, "sigma {sigma} strictly inside ({}, {})", self.min, self.max);
        (p / (1.0 - p)).ln()
    }

    /// Whether the bounds make a scale: 0 < min < max, both finite.
    pub fn valid(&self) -> bool {
        self.min > 0.0 && self.max > self.min && self.max.is_finite()
    }
}

fn gaussian_dims(mu: &Tensor, s: &Tensor, a: &Tensor, b: GaussianBounds) -> Result<GaussianDims, NnError> {
    let (rows, cols) = mu.shape();
    expect_shape("gaussian actions", (rows, cols), a.shape())?;
    if s.shape() != (1, cols) {
        expect_shape("gaussian scale logits (1 or N rows)", (rows, cols), s.shape())?;
    }
    Ok(GaussianDims {
        rows: rows as u32,
        cols: cols as u32,
        s_rows: s.rows as u32,
        pad0: 0,
        lo: b.min,
        span: b.span(),
        pad1: 0.0,
        pad2: 0.0,
    })
}

/// logp [N, 1] of actions `a` under N(mu, sigma(s)^2).
pub fn record_gaussian_log_prob(
    nn: &Nn,
    prog: &mut Program,
    logp: &Tensor,
    mu: &Tensor,
    s: &Tensor,
    a: &Tensor,
    bounds: GaussianBounds,
) -> Result<(), NnError> {
    let d = gaussian_dims(mu, s, a, bounds)?;
    expect_shape("gaussian log-probabilities", (mu.rows, 1), logp.shape())?;
    let u = nn.uniform("gaussian dims", &d);
    let k = &nn.kernels::<Kernels>().gaussian;
    let bind = k.bind(&nn.ctx, &[&logp.buf, &nn.dummy, &mu.buf, &s.buf, &a.buf, &u]);
    prog.push(k, bind, (mu.rows.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

/// dmu += dlogp dlogp/dmu and ds += dlogp dlogp/ds (`None` skips one).
#[allow(clippy::too_many_arguments)]
pub fn record_gaussian_log_prob_backward(
    nn: &Nn,
    prog: &mut Program,
    dmu: Option<&Tensor>,
    ds: Option<&Tensor>,
    dlogp: &Tensor,
    mu: &Tensor,
    s: &Tensor,
    a: &Tensor,
    bounds: GaussianBounds,
) -> Result<(), NnError> {
    let d = gaussian_dims(mu, s, a, bounds)?;
    expect_shape("gaussian log-probability gradient", (mu.rows, 1), dlogp.shape())?;
    let u = nn.uniform("gaussian dims", &d);
    let k = nn.kernels::<Kernels>();
    if let Some(dmu) = dmu {
        expect_shape("gaussian mean gradient", mu.shape(), dmu.shape())?;
        let bind = k.gaussian_backward_mu.bind(&nn.ctx, &[&dmu.buf, &dlogp.buf, &mu.buf, &s.buf, &a.buf, &u]);
        prog.push(&k.gaussian_backward_mu, bind, (mu.len().div_ceil(WG) as u32, 1, 1));
    }
    if let Some(ds) = ds {
        expect_shape("gaussian scale gradient", s.shape(), ds.shape())?;
        let bind = k.gaussian_backward_s.bind(&nn.ctx, &[&ds.buf, &dlogp.buf, &mu.buf, &s.buf, &a.buf, &u]);
        prog.push(&k.gaussian_backward_s, bind, (s.len().div_ceil(WG) as u32, 1, 1));
    }
    Ok(())
}

/// PPO's clipped objective: item losses [N, 1] (their sum is L) and dL/dlogp [N, 1] (written).
#[allow(clippy::too_many_arguments)]
pub fn record_ppo_loss(
    nn: &Nn,
    prog: &mut Program,
    dlogp: &Tensor,
    item_loss: &Tensor,
    logp: &Tensor,
    logp_b: &Tensor,
    adv: &Tensor,
    eps: f32,
) -> Result<(), NnError> {
    let n = logp.rows;
    for (what, t) in [
        ("ppo log-probabilities", logp),
        ("ppo behaviour log-probabilities", logp_b),
        ("ppo advantages", adv),
        ("ppo gradient", dlogp),
        ("ppo item losses", item_loss),
    ] {
        expect_shape(what, (n, 1), t.shape())?;
    }
    let d = PpoDims { n: n as u32, pad0: 0, pad1: 0, pad2: 0, eps, pad3: 0.0, pad4: 0.0, pad5: 0.0 };
    let u = nn.uniform("ppo dims", &d);
    let k = &nn.kernels::<Kernels>().ppo;
    let bind = k.bind(&nn.ctx, &[&dlogp.buf, &item_loss.buf, &logp.buf, &logp_b.buf, &adv.buf, &u]);
    prog.push(k, bind, (1, 1, 1));
    Ok(())
}

// ---- on the tape: the log-probability op and the clipped objective ----

/// Diagonal-Gaussian log-probability [N, 1] of constant actions a [N, C] under mean mu [N, C]
/// and scale logits s [1, C] or [N, C]; no tangents.
#[derive(Clone, Debug)]
pub struct GaussianLogProb {
    pub mu: Var,
    pub s: Var,
    pub a: Var,
    pub bounds: GaussianBounds,
}

/// PPO's clipped objective on log-probabilities logp [N, 1] against the constant behaviour
/// log-probabilities logp_b and detached advantages adv [N, 1].
#[derive(Clone, Debug)]
pub struct Ppo {
    pub logp: Var,
    pub logp_b: Var,
    pub adv: Var,
    pub eps: f32,
}

impl Tape {
    /// log N(a; mu, sigma(s)^2) per row: mu [N, C], scale logits s [1, C] (shared) or [N, C],
    /// constant actions a [N, C] -> [N, 1]. Gradients flow to mu and s.
    pub fn gaussian_log_prob(&mut self, mu: Var, s: Var, a: Var, bounds: GaussianBounds) -> Var {
        self.record(GaussianLogProb { mu, s, a, bounds }, "gaussian_log_prob")
    }

    /// PPO's clipped objective on `logp` [N, 1] (online log-probabilities, differentiated)
    /// against constants `logp_b` (behaviour) and `adv` (detached advantages), clip range `eps`.
    pub fn ppo_loss(&mut self, name: &str, logp: Var, logp_b: Var, adv: Var, eps: f32, weight: f32) {
        self.add_loss(name, Ppo { logp, logp_b, adv, eps }, weight);
    }
}

impl TapeOp for GaussianLogProb {
    fn name(&self) -> &'static str {
        "gaussian_log_prob"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.mu, self.s, self.a]
    }

    fn grad_inputs(&self) -> Vec<Var> {
        vec![self.mu, self.s]
    }

    fn constants(&self) -> Vec<Var> {
        vec![self.a]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        tape.same_shape("gaussian log-probability mean and actions", self.mu, self.a)?;
        let (rows, cols) = tape.shape(self.mu);
        let s = tape.shape(self.s);
        if s != (1, cols) && s != (rows, cols) {
            let expected = format!("{} or {}", fmt_shape((1, cols)), fmt_shape((rows, cols)));
            return Err(shape_err("gaussian scale logits".into(), expected, fmt_shape(s)));
        }
        if let Some(v) = [self.mu, self.s].into_iter().find(|&v| tape.has_tangent(v)) {
            let what = format!("gaussian log-probability input '{}'", tape.node(v).label);
            return Err(shape_err(what, "no tangent".into(), "a tangent".into()));
        }
        let b = self.bounds;
        if !b.valid() {
            let got = format!("({}, {})", b.min, b.max);
            return Err(shape_err("gaussian scale bounds".into(), "0 < min < max".into(), got));
        }
        Ok((rows, 1, false))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let y = cx.fresh("value");
        let (mu, s, a) = (cx.value(self.mu), cx.value(self.s), cx.value(self.a));
        record_gaussian_log_prob(cx.nn, prog, &y, mu, s, a, self.bounds)?;
        Ok(GpuOut::new(y, None))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        let (dmu, ds) = (cx.grad(self.mu), cx.grad(self.s));
        let (mu, s, a) = (cx.value(self.mu), cx.value(self.s), cx.value(self.a));
        record_gaussian_log_prob_backward(cx.nn, prog, dmu, ds, cx.dy, mu, s, a, self.bounds)
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let (mu, s, a) = (cx.value(self.mu), cx.value(self.s), cx.value(self.a));
        let cols = cx.node_of(self.mu).cols;
        Ok(CpuOut::new(reference::gaussian_log_prob(mu, s, a, cols, self.bounds), Vec::new()))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        let (mu, s, a) = (cx.value(self.mu), cx.value(self.s), cx.value(self.a));
        let cols = cx.node_of(self.mu).cols;
        let (dmu, ds) = reference::gaussian_log_prob_backward(cx.dy, mu, s, a, cols, self.bounds);
        cx.add_grad(self.mu, &dmu);
        cx.add_grad(self.s, &ds);
    }

    // A few values per row (post-training's proxy policy): the f64 rule on widened inputs,
    // rounded once.
    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (mu, s, a) = (to_f64(cx.value(self.mu)), to_f64(cx.value(self.s)), to_f64(cx.value(self.a)));
        let cols = cx.node_of(self.mu).cols;
        narrow_into(out.value, &reference::gaussian_log_prob(&mu, &s, &a, cols, self.bounds));
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let (mu, s, a) = (to_f64(cx.value(self.mu)), to_f64(cx.value(self.s)), to_f64(cx.value(self.a)));
        let cols = cx.node_of(self.mu).cols;
        let (dmu, ds) = reference::gaussian_log_prob_backward(&to_f64(cx.dy), &mu, &s, &a, cols, self.bounds);
        cx.add_grad(self.mu, &narrow(&dmu));
        cx.add_grad(self.s, &narrow(&ds));
    }
}

impl TapeLoss for Ppo {
    fn differentiated(&self) -> Var {
        self.logp
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.logp, self.logp_b, self.adv]
    }

    fn check(&self, tape: &Tape) -> Result<(), NnError> {
        let n = tape.rows(self.logp);
        tape.need_shape("ppo log-probabilities", self.logp, (n, 1))?;
        tape.need_shape("ppo behaviour log-probabilities", self.logp_b, (n, 1))?;
        tape.need_shape("ppo advantages", self.adv, (n, 1))
    }

    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError> {
        let items = cx.scratch("item losses", cx.rows, 1);
        let (lp, lb, av) = (cx.value(self.logp), cx.value(self.logp_b), cx.value(self.adv));
        record_ppo_loss(cx.nn, prog, cx.dz, &items, lp, lb, av, self.eps)?;
        cx.seed(prog, None, 1.0)?;
        Ok(items)
    }

    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError> {
        Ok(reference::ppo_loss(cx.value(self.logp), cx.value(self.logp_b), cx.value(self.adv), self.eps as f64))
    }
}

/// The f64 reference of both kernels (and what the tape's CPU twin runs).
pub mod reference {
    use super::GaussianBounds;

    const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

    fn sig(z: f64) -> f64 {
        1.0 / (1.0 + (-z).exp())
    }

    /// sigma of a scale logit.
    pub fn sigma(s: f64, b: GaussianBounds) -> f64 {
        b.min as f64 + b.span() as f64 * sig(s)
    }

    /// Row n's scale logit of coordinate k (`s` [1, C] shared or [N, C]).
    fn logit(s: &[f64], cols: usize, n: usize, k: usize) -> f64 {
        if s.len() == cols { s[k] } else { s[n * cols + k] }
    }

    /// logp [N] of `a` under N(mu, sigma(s)^2): mu, a [N, C].
    pub fn gaussian_log_prob(mu: &[f64], s: &[f64], a: &[f64], cols: usize, b: GaussianBounds) -> Vec<f64> {
        (0..mu.len() / cols)
            .map(|n| {
                (0..cols)
                    .map(|k| {
                        let sg = sigma(logit(s, cols, n, k), b);
                        let e = (a[n * cols + k] - mu[n * cols + k]) / sg;
                        -0.5 * e * e - sg.ln() - HALF_LN_2PI
                    })
                    .sum()
            })
            .collect()
    }

    /// (dmu [N, C], ds shaped like s) of sum_n dlogp_n logp_n.
    pub fn gaussian_log_prob_backward(
        dlogp: &[f64],
        mu: &[f64],
        s: &[f64],
        a: &[f64],
        cols: usize,
        b: GaussianBounds,
    ) -> (Vec<f64>, Vec<f64>) {
        let mut dmu = vec![0.0; mu.len()];
        let mut ds = vec![0.0; s.len()];
        for (n, &dl) in dlogp.iter().enumerate() {
            for k in 0..cols {
                let i = n * cols + k;
                let si = if s.len() == cols { k } else { i };
                let p = sig(s[si]);
                let sg = b.min as f64 + b.span() as f64 * p;
                let diff = a[i] - mu[i];
                dmu[i] += dl * diff / (sg * sg);
                let e = diff / sg;
                ds[si] += dl * (e * e - 1.0) / sg * b.span() as f64 * p * (1.0 - p);
            }
        }
        (dmu, ds)
    }

    /// (L, dL/dlogp) of the clipped objective.
    pub fn ppo_loss(logp: &[f64], logp_b: &[f64], adv: &[f64], eps: f64) -> (f64, Vec<f64>) {
        let m = adv.iter().filter(|&&x| x != 0.0).count();
        let mut d = vec![0.0; logp.len()];
        if m == 0 {
            return (0.0, d);
        }
        let mut loss = 0.0;
        for i in 0..logp.len() {
            if adv[i] == 0.0 {
                continue;
            }
            let rho = (logp[i] - logp_b[i]).exp();
            let (un, cl) = (rho * adv[i], rho.clamp(1.0 - eps, 1.0 + eps) * adv[i]);
            loss -= un.min(cl) / m as f64;
            if un <= cl {
                d[i] = -un / m as f64;
            }
        }
        (loss, d)
    }

    /// The share of items with adv != 0 whose ratio lies outside [1 - eps, 1 + eps] (the
    /// progress bar's clip fraction; 0 when none is active).
    pub fn clip_fraction(logp: &[f64], logp_b: &[f64], adv: &[f64], eps: f64) -> f64 {
        let active: Vec<usize> = (0..adv.len()).filter(|&i| adv[i] != 0.0).collect();
        let clipped = active.iter().filter(|&&i| ((logp[i] - logp_b[i]).exp() - 1.0).abs() > eps).count();
        clipped as f64 / active.len().max(1) as f64
    }
}
