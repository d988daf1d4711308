//! Masked mean / max pooling over sets with tangent (shaders/nn/pool.wgsl) and its backward
//! (shaders/nn/pool_backward.wgsl). Shapes: x, tx, dx [S N, C]; mask [S, N]; y, ty, dy, arg
//! [S, C]. CPU reference: nn::ref_cpu::{pool_forward, pool_backward}.

use super::Shader;
use super::linear::LinearConfig;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

pub const WG: usize = 64;

pub const NN_POOL: &str = include_str!("../../../shaders/nn/pool.wgsl");
pub const NN_POOL_BACKWARD: &str = include_str!("../../../shaders/nn/pool_backward.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/pool.wgsl", NN_POOL, "PoolDims", size_of::<PoolDims>()),
    Shader::new("nn/pool_backward.wgsl", NN_POOL_BACKWARD, "PoolDims", size_of::<PoolDims>()),
];

pub struct Kernels {
    pub forward: Kernel,
    pub backward: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &LinearConfig) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let fwd = [ReadWrite, ReadWrite, ReadWrite, Read, Read, Read, Uniform];
        Self {
            forward: Kernel::new(ctx, "nn.pool", NN_POOL, "forward", &fwd),
            backward: Kernel::new(ctx, "nn.pool.backward", NN_POOL_BACKWARD, "backward", &[ReadWrite, Read, Read, Read, Uniform]),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PoolDims {
    pub sets: u32,
    pub n: u32,
    pub cols: u32,
    pub max_mode: u32,
    pub tangent: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

fn dims(mask: &Tensor, cols: usize, max: bool, tangent: bool) -> PoolDims {
    PoolDims {
        sets: mask.rows as u32,
        n: mask.cols as u32,
        cols: cols as u32,
        max_mode: max as u32,
        tangent: tangent as u32,
        pad0: 0,
        pad1: 0,
        pad2: 0,
    }
}

/// `arg` (u32 bits in an f32 tensor [S, C]) keeps the max positions for the backward.
#[allow(clippy::too_many_arguments)]
pub fn record_pool_forward(
    nn: &Nn,
    prog: &mut Program,
    y: &Tensor,
    ty: &Tensor,
    arg: &Tensor,
    x: &Tensor,
    tx: Option<&Tensor>,
    mask: &Tensor,
    max: bool,
) -> Result<(), NnError> {
    let (s, n, c) = (mask.rows, mask.cols, x.cols);
    expect_shape("pool input", (s * n, c), x.shape())?;
    expect_shape("pool output", (s, c), y.shape())?;
    expect_shape("pool argmax", (s, c), arg.shape())?;
    if let Some(t) = tx {
        expect_shape("pool input tangent", (s * n, c), t.shape())?;
        expect_shape("pool output tangent", (s, c), ty.shape())?;
    }
    let u = nn.uniform("pool dims", &dims(mask, c, max, tx.is_some()));
    let k = &nn.kernels::<Kernels>().forward;
    let bind = k.bind(&nn.ctx, &[&y.buf, &ty.buf, &arg.buf, &x.buf, tx.map_or(&nn.dummy, |t| &t.buf), &mask.buf, &u]);
    prog.push(k, bind, ((s * c).div_ceil(WG) as u32, 1, 1));
    Ok(())
}

/// dx += the pooling backward of dy (accumulates).
pub fn record_pool_backward(
    nn: &Nn,
    prog: &mut Program,
    dx: &Tensor,
    dy: &Tensor,
    arg: &Tensor,
    mask: &Tensor,
    max: bool,
) -> Result<(), NnError> {
    let (s, n, c) = (mask.rows, mask.cols, dy.cols);
    expect_shape("pool input gradient", (s * n, c), dx.shape())?;
    expect_shape("pool output gradient", (s, c), dy.shape())?;
    expect_shape("pool argmax", (s, c), arg.shape())?;
    let u = nn.uniform("pool dims", &dims(mask, c, max, false));
    let k = &nn.kernels::<Kernels>().backward;
    let bind = k.bind(&nn.ctx, &[&dx.buf, &dy.buf, &arg.buf, &mask.buf, &u]);
    prog.push(k, bind, ((s * c).div_ceil(WG) as u32, 1, 1));
    Ok(())
}
