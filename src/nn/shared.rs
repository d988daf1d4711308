//! The kernels the tape and the optimizer share with the ops: the deterministic sum
//! (shaders/nn/reduce.wgsl: every loss into the loss ring, the global gradient norm), the
//! element-wise combination y (+)= a + alpha s[row] b (shaders/nn/rows.wgsl's `combine`: loss
//! gradients seeded into the tape) and the column-block copy (shaders/nn/columns.wgsl: parameter
//! reads, concatenation). The ground floor of nn: it imports no tape, op or optimizer. CPU
//! references: nn::ops::rows::reference::combine, nn::ops::join::reference::columns.

use super::kernel_options::KernelOptions;
use super::kernels::Shader;
use super::{Nn, NnError, Program, Tensor, expect_shape};
use crate::gpu::{Binding, GpuContext, Kernel, grid_2d};

pub const NN_REDUCE: &str = include_str!("../../shaders/nn/reduce.wgsl");
pub const NN_ROWS: &str = include_str!("../../shaders/nn/rows.wgsl");
pub const NN_COLUMNS: &str = include_str!("../../shaders/nn/columns.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/reduce.wgsl", NN_REDUCE, "ReduceDims", size_of::<ReduceDims>()),
    Shader::new("nn/rows.wgsl", NN_ROWS, "RowDims", size_of::<RowDims>()),
    Shader::new("nn/columns.wgsl", NN_COLUMNS, "ColumnDims", size_of::<ColumnDims>()),
];

/// Invocations per workgroup of rows.wgsl and columns.wgsl.
pub const WG: usize = 256;

pub struct Kernels {
    pub reduce: Kernel,
    pub combine: Kernel,
    pub columns: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        Self {
            reduce: Kernel::new(ctx, "nn.reduce", NN_REDUCE, "main", &[ReadWrite, Read, Uniform]),
            combine: Kernel::new(ctx, "nn.rows.combine", NN_ROWS, "combine", &[ReadWrite, Read, Read, Read, Uniform]),
            columns: Kernel::new(ctx, "nn.columns", NN_COLUMNS, "main", &[ReadWrite, Read, Uniform]),
        }
    }
}

fn groups(n: usize) -> (u32, u32, u32) {
    grid_2d(n.div_ceil(WG) as u32)
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ReduceDims {
    pub n: u32,
    pub square: u32,
    pub index: u32,
    pub pad0: u32,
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

pub fn row_dims(rows: usize, cols: usize, k: usize, flags: u32, alpha: f32) -> RowDims {
    RowDims { rows: rows as u32, cols: cols as u32, k: k as u32, flags, alpha, pad0: 0, pad1: 0, pad2: 0 }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ColumnDims {
    pub rows: u32,
    pub width: u32,
    pub src_cols: u32,
    pub src_off: u32,
    pub dst_cols: u32,
    pub dst_off: u32,
    pub accumulate: u32,
    pub pad0: u32,
}

/// Records out[index] = sum (or sum of squares) of `inp`; returns the uniform so `index` can be
/// rewritten before each submit.
pub fn record_reduce(
    nn: &Nn,
    prog: &mut Program,
    out: &Tensor,
    inp: &Tensor,
    square: bool,
    index: usize,
) -> Result<wgpu::Buffer, NnError> {
    if index >= out.len() {
        return Err(NnError::Shape {
            what: "reduce output".into(),
            expected: format!("more than {index} slots"),
            got: format!("{}", out.len()),
        });
    }
    let u = nn.uniform(
        "reduce dims",
        &ReduceDims { n: inp.len() as u32, square: square as u32, index: index as u32, pad0: 0 },
    );
    let k = &nn.kernels::<Kernels>().reduce;
    let bind = k.bind(&nn.ctx, &[&out.buf, &inp.buf, &u]);
    prog.push(k, bind, (1, 1, 1));
    Ok(u)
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
    let u = nn.uniform("combine dims", &row_dims(y.rows, y.cols, 1, flags, alpha));
    let buf = |t: Option<&'_ Tensor>| t.map(|t| t.buf.clone()).unwrap_or_else(|| nn.dummy.clone());
    let k = &nn.kernels::<Kernels>().combine;
    let bind = k.bind(&nn.ctx, &[&y.buf, &buf(a), &buf(s), &buf(b), &u]);
    prog.push(k, bind, groups(y.len()));
    Ok(())
}

/// The column block `src[:, src_off..src_off + width]` copied (or, with `accumulate`, added)
/// into `dst[:, dst_off..dst_off + width]`.
#[allow(clippy::too_many_arguments)]
pub fn record_columns(
    nn: &Nn,
    prog: &mut Program,
    dst: &Tensor,
    dst_off: usize,
    src: &Tensor,
    src_off: usize,
    width: usize,
    accumulate: bool,
) -> Result<(), NnError> {
    if src.rows != dst.rows {
        return Err(NnError::Shape {
            what: "column block target".to_owned(),
            expected: format!("{} rows", src.rows),
            got: format!("{} rows", dst.rows),
        });
    }
    for (what, off, cols) in [("column block source", src_off, src.cols), ("column block target", dst_off, dst.cols)] {
        if off + width > cols {
            return Err(NnError::Shape {
                what: what.to_owned(),
                expected: format!("columns {off}..{} within the matrix", off + width),
                got: format!("{cols} columns"),
            });
        }
    }
    if width == 0 || src.rows == 0 {
        return Ok(());
    }
    let dims = ColumnDims {
        rows: src.rows as u32,
        width: width as u32,
        src_cols: src.cols as u32,
        src_off: src_off as u32,
        dst_cols: dst.cols as u32,
        dst_off: dst_off as u32,
        accumulate: accumulate as u32,
        pad0: 0,
    };
    let u = nn.uniform("column dims", &dims);
    let k = &nn.kernels::<Kernels>().columns;
    let bind = k.bind(&nn.ctx, &[&dst.buf, &src.buf, &u]);
    prog.push(k, bind, groups(src.rows * width));
    Ok(())
}
