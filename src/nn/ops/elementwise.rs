//! Element-wise kernels: row-scaled add (shaders/nn/scaled_add.wgsl), EMA (shaders/nn/ema.wgsl)
//! and the AdamW update the optimizer records (shaders/nn/adamw.wgsl, nn::optim). CPU reference:
//! [`reference`] (AdamW's: nn::ref_cpu::adamw). Not on the tape: the tape's scaled add is
//! rows.wgsl's combine.

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::KernelOptions;
use crate::gpu::{Binding, GpuContext, Kernel, grid_2d};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

pub const NN_SCALED_ADD: &str = include_str!("../../../shaders/nn/scaled_add.wgsl");
pub const NN_EMA: &str = include_str!("../../../shaders/nn/ema.wgsl");
pub const NN_ADAMW: &str = include_str!("../../../shaders/nn/adamw.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/scaled_add.wgsl", NN_SCALED_ADD, "ScaledAddDims", size_of::<ScaledAddDims>()),
    Shader::new("nn/ema.wgsl", NN_EMA, "EmaDims", size_of::<EmaDims>()),
    Shader::new("nn/adamw.wgsl", NN_ADAMW, "AdamDims", size_of::<AdamDims>()),
];

pub struct Kernels {
    pub scaled_add: Kernel,
    pub ema: Kernel,
    pub adamw: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let adamw = [ReadWrite, ReadWrite, ReadWrite, Read, Read, Uniform];
        Self {
            scaled_add: Kernel::new(ctx, "nn.scaled_add", NN_SCALED_ADD, "main", &[ReadWrite, Read, Read, Read, Uniform]),
            ema: Kernel::new(ctx, "nn.ema", NN_EMA, "main", &[ReadWrite, Read, Uniform]),
            adamw: Kernel::new(ctx, "nn.adamw", NN_ADAMW, "main", &adamw),
        }
    }
}

/// Invocations per workgroup of scaled_add.wgsl and ema.wgsl (and adamw.wgsl).
pub const WG: usize = 256;

/// adamw.wgsl's uniform (filled by nn::optim::AdamWConfig::dims).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AdamDims {
    pub n: u32,
    pub clip_on: u32,
    pub off: u32,
    pub pad1: u32,
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub wd: f32,
    pub bc1: f32,
    pub bc2: f32,
    pub clip: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ScaledAddDims {
    pub rows: u32,
    pub cols: u32,
    pub alpha: f32,
    pub pad0: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct EmaDims {
    pub n: u32,
    pub decay: f32,
    pub off: u32,
    pub pad1: u32,
}

/// Workgroups for `n` elements, split over x and y past the per-dimension limit.
pub fn groups(n: usize) -> (u32, u32, u32) {
    grid_2d(n.div_ceil(WG) as u32)
}

/// out = a + alpha s[row] b.
pub fn record_scaled_add(
    nn: &Nn,
    prog: &mut Program,
    out: &Tensor,
    a: &Tensor,
    s: &Tensor,
    b: &Tensor,
    alpha: f32,
) -> Result<(), NnError> {
    let (r, c) = a.shape();
    expect_shape("scaled add b", (r, c), b.shape())?;
    expect_shape("scaled add out", (r, c), out.shape())?;
    expect_shape("scaled add row scale", (r, 1), s.shape())?;
    let u = nn.uniform("scaled add dims", &ScaledAddDims { rows: r as u32, cols: c as u32, alpha, pad0: 0 });
    let k = &nn.kernels::<Kernels>().scaled_add;
    let bind = k.bind(&nn.ctx, &[&out.buf, &a.buf, &s.buf, &b.buf, &u]);
    prog.push(k, bind, groups(r * c));
    Ok(())
}

/// ema = decay ema + (1 - decay) params.
pub fn record_ema(nn: &Nn, prog: &mut Program, ema: &Tensor, params: &Tensor, decay: f32) -> Result<(), NnError> {
    expect_shape("ema", params.shape(), ema.shape())?;
    let u = nn.uniform("ema dims", &EmaDims { n: params.len() as u32, decay, off: 0, pad1: 0 });
    let k = &nn.kernels::<Kernels>().ema;
    let bind = k.bind(&nn.ctx, &[&ema.buf, &params.buf, &u]);
    prog.push(k, bind, groups(params.len()));
    Ok(())
}

/// The f64 reference of scaled_add.wgsl and ema.wgsl (adamw.wgsl's is nn::ref_cpu::adamw).
pub mod reference {
    /// out = a + alpha s[row] b.
    pub fn scaled_add(a: &[f64], s: &[f64], b: &[f64], cols: usize, alpha: f64) -> Vec<f64> {
        a.iter().zip(b).enumerate().map(|(i, (a, b))| a + alpha * s[i / cols] * b).collect()
    }

    pub fn ema(ema: &mut [f64], params: &[f64], decay: f64) {
        for (e, p) in ema.iter_mut().zip(params) {
            *e = decay * *e + (1.0 - decay) * p;
        }
    }
}
