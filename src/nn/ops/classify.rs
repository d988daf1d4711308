//! Classification and ranking losses (shaders/nn/classify.wgsl, shaders/nn/rank.wgsl): per-item
//! losses and logit gradients; sum the items with ops::loss::record_reduce. CPU reference:
//! nn::ref_cpu::{cross_entropy, focal_bce, rank_loss}.

use super::Shader;
use super::linear::LinearConfig;
use crate::gpu::{Binding, GpuContext, Kernel};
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
    pub fn new(ctx: &GpuContext, _: &LinearConfig) -> Self {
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
