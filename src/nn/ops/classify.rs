//! Classification and ranking losses (shaders/nn/classify.wgsl, shaders/nn/rank.wgsl): per-item
//! losses and logit gradients; sum the items with ops::loss::record_reduce. CPU reference:
//! [`reference`]. On the tape: the losses [`CrossEntropy`] (rows reweighted by the host),
//! [`Focal`] and [`Rank`].

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::KernelOptions;
use super::rows::record_combine;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::CpuLoss;
use crate::nn::tape::gpu::GpuLoss;
use crate::nn::tape::{Tape, TapeLoss, Var};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

pub const WG: usize = 64;

pub const NN_CLASSIFY: &str = include_str!("../../../shaders/nn/classify.wgsl");
pub const NN_RANK: &str = include_str!("../../../shaders/nn/rank.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/classify.wgsl", NN_CLASSIFY, "ClassifyDims", size_of::<ClassifyDims>()),
    Shader::new("nn/rank.wgsl", NN_RANK, "RankDims", size_of::<RankDims>()),
];

pub struct Kernels {
    pub cross_entropy: Kernel,
    pub focal: Kernel,
    pub rank: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let cls = [ReadWrite, ReadWrite, Read, Read, Uniform];
        Self {
            cross_entropy: Kernel::new(ctx, "nn.cross_entropy", NN_CLASSIFY, "cross_entropy", &cls),
            focal: Kernel::new(ctx, "nn.focal", NN_CLASSIFY, "focal", &cls),
            rank: Kernel::new(ctx, "nn.rank", NN_RANK, "main", &[ReadWrite, ReadWrite, Read, Read, Read, Uniform]),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ClassifyDims {
    pub rows: u32,
    pub cols: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub alpha: f32,
    pub gamma: f32,
    pub scale: f32,
    pub pad2: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RankDims {
    pub sets: u32,
    pub n: u32,
    pub gated: u32,
    pub pad0: u32,
    pub scale: f32,
    pub pad1: f32,
    pub pad2: f32,
    pub pad3: f32,
}

/// Mean cross-entropy over rows (divided by ln K when `per_ln_k`); labels [B, 1] hold class
/// indices as f32; item_loss [B, 1].
#[allow(clippy::too_many_arguments)]
pub fn record_cross_entropy(
    nn: &Nn,
    prog: &mut Program,
    dz: &Tensor,
    item_loss: &Tensor,
    z: &Tensor,
    labels: &Tensor,
    per_ln_k: bool,
) -> Result<(), NnError> {
    let (b, k) = z.shape();
    expect_shape("cross-entropy labels", (b, 1), labels.shape())?;
    expect_shape("cross-entropy gradient", (b, k), dz.shape())?;
    expect_shape("cross-entropy item losses", (b, 1), item_loss.shape())?;
    let mut scale = 1.0 / b as f32;
    if per_ln_k {
        scale /= (k as f32).ln();
    }
    let d = ClassifyDims { rows: b as u32, cols: k as u32, pad0: 0, pad1: 0, alpha: 0.0, gamma: 0.0, scale, pad2: 0.0 };
    let u = nn.uniform("ce dims", &d);
    let k = &nn.kernels::<Kernels>().cross_entropy;
    let bind = k.bind(&nn.ctx, &[&dz.buf, &item_loss.buf, &z.buf, &labels.buf, &u]);
    prog.push(k, bind, (b.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

/// Mean focal binary cross-entropy over all elements; labels in {0, 1}, same shape as z.
#[allow(clippy::too_many_arguments)]
pub fn record_focal_bce(
    nn: &Nn,
    prog: &mut Program,
    dz: &Tensor,
    item_loss: &Tensor,
    z: &Tensor,
    labels: &Tensor,
    alpha: f32,
    gamma: f32,
) -> Result<(), NnError> {
    let (b, c) = z.shape();
    expect_shape("focal labels", (b, c), labels.shape())?;
    expect_shape("focal gradient", (b, c), dz.shape())?;
    expect_shape("focal item losses", (b, c), item_loss.shape())?;
    let scale = 1.0 / (b * c) as f32;
    let d = ClassifyDims { rows: b as u32, cols: c as u32, pad0: 0, pad1: 0, alpha, gamma, scale, pad2: 0.0 };
    let u = nn.uniform("focal dims", &d);
    let k = &nn.kernels::<Kernels>().focal;
    let bind = k.bind(&nn.ctx, &[&dz.buf, &item_loss.buf, &z.buf, &labels.buf, &u]);
    prog.push(k, bind, ((b * c).div_ceil(WG) as u32, 1, 1));
    Ok(())
}

/// Mean over sets of the weighted pairwise logistic ranking loss; `gate` [S, N] multiplies the
/// pair weights by min(g_i, g_j) when given.
#[allow(clippy::too_many_arguments)]
pub fn record_rank_loss(
    nn: &Nn,
    prog: &mut Program,
    dgamma: &Tensor,
    set_loss: &Tensor,
    gamma: &Tensor,
    s: &Tensor,
    gate: Option<&Tensor>,
) -> Result<(), NnError> {
    let (sets, n) = gamma.shape();
    expect_shape("rank evaluations", (sets, n), s.shape())?;
    expect_shape("rank gradient", (sets, n), dgamma.shape())?;
    expect_shape("rank set losses", (sets, 1), set_loss.shape())?;
    if let Some(g) = gate {
        expect_shape("rank gate", (sets, n), g.shape())?;
    }
    let d = RankDims {
        sets: sets as u32,
        n: n as u32,
        gated: gate.is_some() as u32,
        pad0: 0,
        scale: 1.0 / sets as f32,
        pad1: 0.0,
        pad2: 0.0,
        pad3: 0.0,
    };
    let u = nn.uniform("rank dims", &d);
    let k = &nn.kernels::<Kernels>().rank;
    let bind = k.bind(&nn.ctx, &[&dgamma.buf, &set_loss.buf, &gamma.buf, &s.buf, gate.map_or(&nn.dummy, |g| &g.buf), &u]);
    prog.push(k, bind, (sets.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

// ---- on the tape ----

/// sum_r w_r CE(z_r, label_r) / (ln K when `per_ln_k`): labels [B, 1] class indices, weights
/// [B, 1] (the host's normalisation and validity mask; 0 drops a row).
#[derive(Clone, Debug)]
pub struct CrossEntropy {
    pub z: Var,
    pub labels: Var,
    pub weights: Var,
    pub per_ln_k: bool,
}

/// Mean over elements of focal binary cross-entropy; labels in {0, 1}, z's shape.
#[derive(Clone, Debug)]
pub struct Focal {
    pub z: Var,
    pub labels: Var,
    pub alpha: f32,
    pub gamma: f32,
}

/// Mean over sets of the weighted pairwise logistic ranking loss.
#[derive(Clone, Debug)]
pub struct Rank {
    pub gamma: Var,
    pub s: Var,
    pub gate: Option<Var>,
}

impl Tape {
    /// sum_r w_r CE(z_r, labels_r) (/ ln K when `per_ln_k`).
    pub fn cross_entropy_loss(&mut self, name: &str, z: Var, labels: Var, weights: Var, per_ln_k: bool, weight: f32) {
        self.add_loss(name, CrossEntropy { z, labels, weights, per_ln_k }, weight);
    }

    pub fn focal_loss(&mut self, name: &str, z: Var, labels: Var, alpha: f32, gamma: f32, weight: f32) {
        self.add_loss(name, Focal { z, labels, alpha, gamma }, weight);
    }

    pub fn rank_loss(&mut self, name: &str, gamma: Var, s: Var, gate: Option<Var>, weight: f32) {
        self.add_loss(name, Rank { gamma, s, gate }, weight);
    }
}

impl TapeLoss for CrossEntropy {
    fn differentiated(&self) -> Var {
        self.z
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.z, self.labels, self.weights]
    }

    fn check(&self, tape: &Tape) -> Result<(), NnError> {
        tape.need_shape("cross-entropy labels", self.labels, (tape.rows(self.z), 1))?;
        tape.need_shape("cross-entropy weights", self.weights, (tape.rows(self.z), 1))
    }

    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError> {
        // The kernel scales by 1 / (B ln K); rows are reweighted by B w_r.
        let raw = cx.scratch("item losses", cx.rows, 1);
        record_cross_entropy(cx.nn, prog, cx.dz, &raw, cx.value(self.z), cx.value(self.labels), self.per_ln_k)?;
        let (b, wv) = (cx.rows as f32, Some(cx.value(self.weights)));
        cx.seed(prog, wv, b)?;
        let items = cx.scratch("weighted item losses", cx.rows, 1);
        record_combine(cx.nn, prog, &items, None, wv, Some(&raw), b, false)?;
        Ok(items)
    }

    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError> {
        let (z, labels, weights) = (cx.value(self.z), cx.value(self.labels), cx.value(self.weights));
        reference::weighted_cross_entropy(z, labels, weights, cx.shape(self.z).1, self.per_ln_k)
            .map_err(|e| NnError::Shape { what: format!("loss {}", cx.name), expected: e, got: "".into() })
    }
}

impl TapeLoss for Focal {
    fn differentiated(&self) -> Var {
        self.z
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.z, self.labels]
    }

    fn check(&self, tape: &Tape) -> Result<(), NnError> {
        tape.need_shape("focal labels", self.labels, tape.shape(self.z))
    }

    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError> {
        let items = cx.scratch("item losses", cx.rows, cx.cols);
        let (z, labels) = (cx.value(self.z), cx.value(self.labels));
        record_focal_bce(cx.nn, prog, cx.dz, &items, z, labels, self.alpha, self.gamma)?;
        cx.seed(prog, None, 1.0)?;
        Ok(items)
    }

    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError> {
        Ok(reference::focal_bce(cx.value(self.z), cx.value(self.labels), self.alpha as f64, self.gamma as f64))
    }
}

impl TapeLoss for Rank {
    fn differentiated(&self) -> Var {
        self.gamma
    }

    fn inputs(&self) -> Vec<Var> {
        let mut v = vec![self.gamma, self.s];
        v.extend(self.gate);
        v
    }

    fn check(&self, tape: &Tape) -> Result<(), NnError> {
        tape.need_shape("rank evaluations", self.s, tape.shape(self.gamma))?;
        match self.gate {
            Some(g) => tape.need_shape("rank gate", g, tape.shape(self.gamma)),
            None => Ok(()),
        }
    }

    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError> {
        let items = cx.scratch("set losses", cx.rows, 1);
        let (gamma, s, gate) = (cx.value(self.gamma), cx.value(self.s), self.gate.map(|g| cx.value(g)));
        record_rank_loss(cx.nn, prog, cx.dz, &items, gamma, s, gate)?;
        cx.seed(prog, None, 1.0)?;
        Ok(items)
    }

    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError> {
        let (gamma, s, gate) = (cx.value(self.gamma), cx.value(self.s), self.gate.map(|g| cx.value(g)));
        Ok(reference::rank_loss(gamma, s, gate, cx.shape(self.gamma).1))
    }
}

/// The f64 reference of both kernels, and of the tape's cross-entropy with row weights.
pub mod reference {
    /// (mean loss, dz) of cross-entropy over rows of z [B, K] (divided by ln K if asked).
    pub fn cross_entropy(z: &[f64], labels: &[usize], k: usize, per_ln_k: bool) -> (f64, Vec<f64>) {
        let b = labels.len();
        let scale = 1.0 / b as f64 / if per_ln_k { (k as f64).ln() } else { 1.0 };
        let mut dz = vec![0.0; z.len()];
        let mut loss = 0.0;
        for (r, zr) in z.chunks(k).enumerate() {
            let m = zr.iter().fold(f64::NEG_INFINITY, |a, &v| a.max(v));
            let lse = m + zr.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
            loss += scale * (lse - zr[labels[r]]);
            for j in 0..k {
                dz[r * k + j] = scale * ((zr[j] - lse).exp() - if j == labels[r] { 1.0 } else { 0.0 });
            }
        }
        (loss, dz)
    }

    /// (mean loss, dz) of focal binary cross-entropy, labels in {0, 1}.
    pub fn focal_bce(z: &[f64], y: &[f64], alpha: f64, gamma: f64) -> (f64, Vec<f64>) {
        let scale = 1.0 / z.len() as f64;
        let mut loss = 0.0;
        let mut dz = vec![0.0; z.len()];
        for i in 0..z.len() {
            let sg = 2.0 * y[i] - 1.0;
            let u = sg * z[i];
            let lpt = u.min(0.0) - (-u.abs()).exp().ln_1p();
            let pt = lpt.exp();
            let at = y[i] * alpha + (1.0 - y[i]) * (1.0 - alpha);
            let m = (1.0 - pt).max(0.0).powf(gamma);
            loss -= scale * at * m * lpt;
            dz[i] = -scale * at * sg * m * ((1.0 - pt) - gamma * pt * lpt);
        }
        (loss, dz)
    }

    /// (mean over sets, dgamma) of the weighted pairwise logistic ranking loss.
    pub fn rank_loss(gamma: &[f64], s: &[f64], gate: Option<&[f64]>, n: usize) -> (f64, Vec<f64>) {
        let sets = gamma.len() / n;
        let mut dg = vec![0.0; gamma.len()];
        let mut total = 0.0;
        for set in 0..sets {
            let o = set * n;
            let w = |i: usize, j: usize| (s[o + i] - s[o + j]).abs() * gate.map_or(1.0, |g| g[o + i].min(g[o + j]));
            let wsum: f64 = (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).map(|(i, j)| w(i, j)).sum();
            if wsum <= 0.0 {
                continue;
            }
            let k = 1.0 / sets as f64 / wsum;
            for i in 0..n {
                for j in i + 1..n {
                    let sg = (s[o + i] - s[o + j]).signum() * if s[o + i] == s[o + j] { 0.0 } else { 1.0 };
                    let u = -sg * (gamma[o + i] - gamma[o + j]);
                    total += k * w(i, j) * (u.max(0.0) + (-u.abs()).exp().ln_1p());
                    let sig = 1.0 / (1.0 + (-u).exp());
                    dg[o + i] -= k * w(i, j) * sg * sig;
                    dg[o + j] += k * w(i, j) * sg * sig;
                }
            }
        }
        (total, dg)
    }

    /// (sum_r w_r CE_r / (ln K), dz) of cross-entropy with per-row weights; labels are class
    /// indices.
    pub fn weighted_cross_entropy(
        z: &[f64],
        labels: &[f64],
        weights: &[f64],
        k: usize,
        per_ln_k: bool,
    ) -> Result<(f64, Vec<f64>), String> {
        let norm = if per_ln_k { (k as f64).ln() } else { 1.0 };
        let mut dz = vec![0.0; z.len()];
        let mut loss = 0.0;
        for (r, zr) in z.chunks(k).enumerate() {
            let lab = labels[r];
            if !(lab >= 0.0 && (lab as usize) < k && lab.fract() == 0.0) {
                return Err(format!("class labels in 0..{k} (row {r}: {lab})"));
            }
            let lab = lab as usize;
            let w = weights[r] / norm;
            let m = zr.iter().fold(f64::NEG_INFINITY, |a, &v| a.max(v));
            let lse = m + zr.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
            loss += w * (lse - zr[lab]);
            for j in 0..k {
                dz[r * k + j] = w * ((zr[j] - lse).exp() - if j == lab { 1.0 } else { 0.0 });
            }
        }
        Ok((loss, dz))
    }
}
