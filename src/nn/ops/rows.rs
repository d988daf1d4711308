//! Row broadcasting and the general element-wise combination (shaders/nn/rows.wgsl): `repeat`
//! (each row k times) with its accumulating backward, and `combine`
//! y (+)= a + alpha s[row] b with any of a, s, b absent, which is the scaled add, its tangent and
//! both its backwards. CPU reference: nn::ref_cpu_ops::{repeat_rows, repeat_rows_backward, combine}.

use super::Shader;
use super::linear::LinearConfig;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::ops::elementwise::groups;
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

/// Invocations per workgroup of rows.wgsl.
pub const WG: usize = 256;

pub const NN_ROWS: &str = include_str!("../../../shaders/nn/rows.wgsl");

pub const SHADERS: &[Shader] = &[Shader::new("nn/rows.wgsl", NN_ROWS, "RowDims", size_of::<RowDims>())];

pub struct Kernels {
    pub repeat: Kernel,
    pub repeat_backward: Kernel,
    pub combine: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &LinearConfig) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let b = [ReadWrite, Read, Read, Read, Uniform];
        Self {
            repeat: Kernel::new(ctx, "nn.rows.repeat", NN_ROWS, "repeat", &b),
            repeat_backward: Kernel::new(ctx, "nn.rows.repeat_backward", NN_ROWS, "repeat_backward", &b),
            combine: Kernel::new(ctx, "nn.rows.combine", NN_ROWS, "combine", &b),
        }
    }
}

pub const HAS_A: u32 = 1;
pub const HAS_S: u32 = 2;
pub const HAS_B: u32 = 4;
pub const ACCUMULATE: u32 = 8;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RowDims {
    pub rows: u32,
    pub cols: u32,
    pub k: u32,
    pub flags: u32,
    pub alpha: f32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

fn dims(rows: usize, cols: usize, k: usize, flags: u32, alpha: f32) -> RowDims {
    RowDims { rows: rows as u32, cols: cols as u32, k: k as u32, flags, alpha, pad0: 0, pad1: 0, pad2: 0 }
}

/// y [S k, C] = x [S, C] with every row repeated k times.
pub fn record_repeat(nn: &Nn, prog: &mut Program, y: &Tensor, x: &Tensor, k: usize) -> Result<(), NnError> {
    expect_shape("repeat output", (x.rows * k, x.cols), y.shape())?;
    if y.is_empty() {
        return Ok(());
    }
    let u = nn.uniform("repeat dims", &dims(y.rows, y.cols, k, 0, 0.0));
    let k = &nn.kernels::<Kernels>().repeat;
    let bind = k.bind(&nn.ctx, &[&y.buf, &x.buf, &nn.dummy, &nn.dummy, &u]);
    prog.push(k, bind, groups(y.len()));
    Ok(())
}

/// dx [S, C] += the rows of dy [S k, C] summed in groups of k.
pub fn record_repeat_backward(nn: &Nn, prog: &mut Program, dx: &Tensor, dy: &Tensor, k: usize) -> Result<(), NnError> {
    expect_shape("repeat output gradient", (dx.rows * k, dx.cols), dy.shape())?;
    if dx.is_empty() {
        return Ok(());
    }
    let u = nn.uniform("repeat dims", &dims(dx.rows, dx.cols, k, 0, 0.0));
    let k = &nn.kernels::<Kernels>().repeat_backward;
    let bind = k.bind(&nn.ctx, &[&dx.buf, &dy.buf, &nn.dummy, &nn.dummy, &u]);
    prog.push(k, bind, groups(dx.len()));
    Ok(())
}

/// y (+= when `accumulate`) a + alpha s[row] b; `None` drops a term (s = None means s = 1).
#[allow(clippy::too_many_arguments)]
pub fn record_combine(
    nn: &Nn,
    prog: &mut Program,
    y: &Tensor,
    a: Option<&Tensor>,
    s: Option<&Tensor>,
    b: Option<&Tensor>,
    alpha: f32,
    accumulate: bool,
) -> Result<(), NnError> {
    let shape = y.shape();
    if let Some(a) = a {
        expect_shape("combine a", shape, a.shape())?;
    }
    if let Some(b) = b {
        expect_shape("combine b", shape, b.shape())?;
    }
    if let Some(s) = s {
        expect_shape("combine row scale", (shape.0, 1), s.shape())?;
    }
    if y.is_empty() {
        return Ok(());
    }
    let flags =
        a.map_or(0, |_| HAS_A) | s.map_or(0, |_| HAS_S) | b.map_or(0, |_| HAS_B) | (accumulate as u32 * ACCUMULATE);
    let u = nn.uniform("combine dims", &dims(y.rows, y.cols, 1, flags, alpha));
    let buf = |t: Option<&'_ Tensor>| t.map(|t| t.buf.clone()).unwrap_or_else(|| nn.dummy.clone());
    let k = &nn.kernels::<Kernels>().combine;
    let bind = k.bind(&nn.ctx, &[&y.buf, &buf(a), &buf(s), &buf(b), &u]);
    prog.push(k, bind, groups(y.len()));
    Ok(())
}
