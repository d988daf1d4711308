//! Residual add (shaders/nn/add.wgsl) and concatenation / split along features
//! (shaders/nn/columns.wgsl), each with its tangent and backward. Shapes: add's y, a, b [B, F];
//! concat joins a [B, F1] and b [B, F2] into y [B, F1 + F2], split takes them apart.
//! All three are linear, so a tangent is the same op applied to the tangents, and the backward
//! is the transpose: add's is dy copied into both inputs, concat's is split and split's is
//! concat. Backwards accumulate (`+=`) like every other gradient in the engine, so several
//! consumers of one tensor may add into its gradient. CPU reference: [`reference`].
//!
//! On the tape: [`Add`] (forward by rows.wgsl's combine, backward by column copies), [`Concat`]
//! and [`Columns`], and `pad_columns` (a concat with zeros).

use crate::nn::kernel_options::KernelOptions;
use crate::nn::kernels::Shader;
pub use crate::nn::shared::{ColumnDims, record_columns};
use super::rows::combine_forward;
use super::rows::reference::combine;
use crate::gpu::{Binding, GpuContext, Kernel, grid_2d};
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut, add_into};
use crate::nn::native::{par_each, par_rows};
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::{Tape, TapeOp, Var, shape_err};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

/// Invocations per workgroup of add.wgsl and columns.wgsl.
pub const WG: usize = 256;

pub const NN_ADD: &str = include_str!("../../../shaders/nn/add.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/add.wgsl", NN_ADD, "AddDims", size_of::<AddDims>()),
];

pub struct Kernels {
    pub add: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        Self {
            add: Kernel::new(ctx, "nn.add", NN_ADD, "main", &[ReadWrite, Read, Read, Uniform]),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AddDims {
    pub n: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

fn groups(n: usize) -> (u32, u32, u32) {
    grid_2d(n.div_ceil(WG) as u32)
}

/// y = a + b with one dispatch; no shape checks (callers check).
fn push_add(nn: &Nn, prog: &mut Program, y: &Tensor, a: &Tensor, b: &Tensor) {
    if y.is_empty() {
        return;
    }
    let u = nn.uniform("add dims", &AddDims { n: y.len() as u32, pad0: 0, pad1: 0, pad2: 0 });
    let k = &nn.kernels::<Kernels>().add;
    let bind = k.bind(&nn.ctx, &[&y.buf, &a.buf, &b.buf, &u]);
    prog.push(k, bind, groups(y.len()));
}

/// y = a + b and, with `t = Some((ta, tb))`, ty = ta + tb.
pub fn record_add_forward(
    nn: &Nn,
    prog: &mut Program,
    y: &Tensor,
    ty: &Tensor,
    a: &Tensor,
    b: &Tensor,
    t: Option<(&Tensor, &Tensor)>,
) -> Result<(), NnError> {
    let shape = a.shape();
    expect_shape("add b", shape, b.shape())?;
    expect_shape("add output", shape, y.shape())?;
    if let Some((ta, tb)) = t {
        expect_shape("add a tangent", shape, ta.shape())?;
        expect_shape("add b tangent", shape, tb.shape())?;
        expect_shape("add output tangent", shape, ty.shape())?;
    }
    push_add(nn, prog, y, a, b);
    if let Some((ta, tb)) = t {
        push_add(nn, prog, ty, ta, tb);
    }
    Ok(())
}

/// da += dy and db += dy; `None` skips an input that needs no gradient. `da` and `db` may be the
/// same tensor (y = x + x): the two accumulates are separate dispatches.
pub fn record_add_backward(
    nn: &Nn,
    prog: &mut Program,
    da: Option<&Tensor>,
    db: Option<&Tensor>,
    dy: &Tensor,
) -> Result<(), NnError> {
    let cols = dy.cols;
    for (what, d) in [("add a gradient", da), ("add b gradient", db)] {
        if let Some(d) = d {
            expect_shape(what, dy.shape(), d.shape())?;
            record_columns(nn, prog, d, 0, dy, 0, cols, true)?;
        }
    }
    Ok(())
}

/// Checks that `wide` is [B, F1 + F2] for parts `a` [B, F1] and `b` [B, F2].
fn expect_join(what: &str, wide: &Tensor, a: &Tensor, b: &Tensor) -> Result<(), NnError> {
    expect_shape(&format!("{what} second part rows"), (a.rows, b.cols), b.shape())?;
    expect_shape(&format!("{what} wide matrix"), (a.rows, a.cols + b.cols), wide.shape())
}

/// wide = [a | b] (or wide += [a | b]).
fn join(nn: &Nn, prog: &mut Program, wide: &Tensor, a: &Tensor, b: &Tensor, acc: bool) -> Result<(), NnError> {
    record_columns(nn, prog, wide, 0, a, 0, a.cols, acc)?;
    record_columns(nn, prog, wide, a.cols, b, 0, b.cols, acc)
}

/// [a | b] = wide (or a += wide[:, ..F1], b += wide[:, F1..]).
fn part(
    nn: &Nn,
    prog: &mut Program,
    a: Option<&Tensor>,
    b: Option<&Tensor>,
    wide: &Tensor,
    acc: bool,
    f1: usize,
) -> Result<(), NnError> {
    if let Some(a) = a {
        record_columns(nn, prog, a, 0, wide, 0, f1, acc)?;
    }
    if let Some(b) = b {
        record_columns(nn, prog, b, 0, wide, f1, wide.cols - f1, acc)?;
    }
    Ok(())
}

/// y = [a | b] along features and, with `t = Some((ta, tb))`, ty = [ta | tb].
pub fn record_concat_forward(
    nn: &Nn,
    prog: &mut Program,
    y: &Tensor,
    ty: &Tensor,
    a: &Tensor,
    b: &Tensor,
    t: Option<(&Tensor, &Tensor)>,
) -> Result<(), NnError> {
    expect_join("concat", y, a, b)?;
    if let Some((ta, tb)) = t {
        expect_shape("concat a tangent", a.shape(), ta.shape())?;
        expect_shape("concat b tangent", b.shape(), tb.shape())?;
        expect_shape("concat output tangent", y.shape(), ty.shape())?;
    }
    join(nn, prog, y, a, b, false)?;
    if let Some((ta, tb)) = t {
        join(nn, prog, ty, ta, tb, false)?;
    }
    Ok(())
}

/// The backward of concat is a split: da += dy[:, ..F1], db += dy[:, F1..]. `f1` is a's width;
/// `None` skips an input that needs no gradient.
pub fn record_concat_backward(
    nn: &Nn,
    prog: &mut Program,
    da: Option<&Tensor>,
    db: Option<&Tensor>,
    dy: &Tensor,
    f1: usize,
) -> Result<(), NnError> {
    check_parts("concat", da, db, dy, f1)?;
    part(nn, prog, da, db, dy, true, f1)
}

/// [a | b] = x along features (F1 = a's width) and, with `tx`, [ta | tb] = tx.
#[allow(clippy::too_many_arguments)]
pub fn record_split_forward(
    nn: &Nn,
    prog: &mut Program,
    a: &Tensor,
    b: &Tensor,
    ta: &Tensor,
    tb: &Tensor,
    x: &Tensor,
    tx: Option<&Tensor>,
) -> Result<(), NnError> {
    expect_join("split", x, a, b)?;
    if let Some(tx) = tx {
        expect_shape("split input tangent", x.shape(), tx.shape())?;
        expect_shape("split a tangent", a.shape(), ta.shape())?;
        expect_shape("split b tangent", b.shape(), tb.shape())?;
    }
    part(nn, prog, Some(a), Some(b), x, false, a.cols)?;
    if let Some(tx) = tx {
        part(nn, prog, Some(ta), Some(tb), tx, false, a.cols)?;
    }
    Ok(())
}

/// The backward of split is a concat: dx += [da | db].
pub fn record_split_backward(
    nn: &Nn,
    prog: &mut Program,
    dx: &Tensor,
    da: &Tensor,
    db: &Tensor,
) -> Result<(), NnError> {
    expect_join("split backward", dx, da, db)?;
    join(nn, prog, dx, da, db, true)
}

/// Checks the optional parts of a wide gradient `dy` split at `f1`.
fn check_parts(what: &str, da: Option<&Tensor>, db: Option<&Tensor>, dy: &Tensor, f1: usize) -> Result<(), NnError> {
    if f1 > dy.cols {
        return Err(NnError::Shape {
            what: format!("{what} split point"),
            expected: format!("at most {} columns", dy.cols),
            got: format!("{f1}"),
        });
    }
    if let Some(da) = da {
        expect_shape(&format!("{what} a gradient"), (dy.rows, f1), da.shape())?;
    }
    if let Some(db) = db {
        expect_shape(&format!("{what} b gradient"), (dy.rows, dy.cols - f1), db.shape())?;
    }
    Ok(())
}

// ---- on the tape: add, concat, columns ----

/// a + b.
#[derive(Clone, Debug)]
pub struct Add {
    pub a: Var,
    pub b: Var,
}

/// The parts side by side, along features.
#[derive(Clone, Debug)]
pub struct Concat {
    pub parts: Vec<Var>,
}

/// Columns `off .. off + width` of x.
#[derive(Clone, Debug)]
pub struct Columns {
    pub x: Var,
    pub off: usize,
    pub width: usize,
}

impl Tape {
    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.record(Add { a, b }, "add")
    }

    pub fn concat(&mut self, parts: &[Var]) -> Var {
        self.record(Concat { parts: parts.to_vec() }, "concat")
    }

    /// Columns `off .. off + width` of x.
    pub fn columns(&mut self, x: Var, off: usize, width: usize) -> Var {
        self.record(Columns { x, off, width }, "columns")
    }

    /// x with zero columns appended up to a multiple of `m` columns (x itself when it is one).
    pub fn pad_columns(&mut self, x: Var, m: usize) -> Var {
        if !self.valid(x) {
            return self.fail(shape_err("pad input".into(), "a value of this tape".into(), format!("{x:?}")), "pad");
        }
        let (rows, cols) = self.shape(x);
        let extra = cols.next_multiple_of(m.max(1)) - cols;
        if extra == 0 {
            return x;
        }
        let z = self.zeros(rows, extra);
        self.concat(&[x, z])
    }
}

impl TapeOp for Add {
    fn name(&self) -> &'static str {
        "add"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.a, self.b]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        tape.same_shape("add operands", self.a, self.b)?;
        let (a, b) = (tape.node(self.a), tape.node(self.b));
        Ok((a.rows, a.cols, a.tangent || b.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        combine_forward(cx, prog, self.a, None, self.b, 1.0)
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        record_add_backward(cx.nn, prog, cx.grad(self.a), cx.grad(self.b), cx.dy)
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let (node, (a, b)) = (cx.node, (self.a, self.b));
        let tangent =
            if node.tangent { combine(cx.tangent(a), None, cx.tangent(b), 1.0, node.cols, node.len()) } else { Vec::new() };
        Ok(CpuOut::new(reference::add(cx.value(a), cx.value(b)), tangent))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        let dy = cx.dy;
        cx.add_grad(self.a, dy);
        cx.add_grad(self.b, dy);
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (a, b) = (cx.value(self.a), cx.value(self.b));
        par_each(out.value, |i, y| *y = a[i] + b[i]);
        if let Some(t) = out.tangent {
            match (cx.tangent(self.a), cx.tangent(self.b)) {
                (Some(ta), Some(tb)) => par_each(t, |i, y| *y = ta[i] + tb[i]),
                (Some(only), None) | (None, Some(only)) => t.copy_from_slice(only),
                (None, None) => unreachable!("an add carries a tangent when an operand does"),
            }
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let dy = cx.dy;
        cx.add_grad(self.a, dy);
        cx.add_grad(self.b, dy);
    }
}

impl TapeOp for Concat {
    fn name(&self) -> &'static str {
        "concat"
    }

    fn inputs(&self) -> Vec<Var> {
        self.parts.clone()
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let n = |v: &Var| tape.node(*v);
        let first = self.parts.first().ok_or_else(|| shape_err("concat".into(), "parts".into(), "none".into()))?;
        let rows = n(first).rows;
        if let Some(p) = self.parts.iter().find(|p| n(p).rows != rows) {
            return Err(shape_err("concat part rows".into(), rows.to_string(), n(p).rows.to_string()));
        }
        Ok((rows, self.parts.iter().map(|p| n(p).cols).sum(), self.parts.iter().any(|p| n(p).tangent)))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let (y, ty) = (cx.fresh("value"), cx.own_tangent());
        let mut off = 0;
        for &p in &self.parts {
            let pc = cx.node_of(p).cols;
            record_columns(cx.nn, prog, &y, off, cx.value(p), 0, pc, false)?;
            if let (Some(ty), Some(tp)) = (&ty, cx.tangent(p)) {
                record_columns(cx.nn, prog, ty, off, tp, 0, pc, false)?;
            }
            off += pc;
        }
        Ok(GpuOut::new(y, ty))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        let mut off = 0;
        for &p in &self.parts {
            let pc = cx.node_of(p).cols;
            if let Some(dp) = cx.grad(p) {
                record_columns(cx.nn, prog, dp, 0, cx.dy, off, pc, true)?;
            }
            off += pc;
        }
        Ok(())
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let rows = cx.node.rows;
        let value = concat_rows(self.parts.iter().map(|&p| (cx.value(p), cx.node_of(p).cols)), rows);
        let tangent = if cx.node.tangent {
            let zero = |p: Var| vec![0.0; cx.node_of(p).len()];
            let tz: Vec<Vec<f64>> =
                self.parts.iter().map(|&p| cx.tangent(p).map_or_else(|| zero(p), <[f64]>::to_vec)).collect();
            concat_rows(tz.iter().zip(&self.parts).map(|(t, &p)| (t.as_slice(), cx.node_of(p).cols)), rows)
        } else {
            Vec::new()
        };
        Ok(CpuOut::new(value, tangent))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        let (dy, cols) = (cx.dy, cx.node.cols);
        let mut off = 0;
        for &p in &self.parts {
            let pc = cx.node_of(p).cols;
            if cx.needs(p) {
                let part: Vec<f64> = dy.chunks(cols).flat_map(|r| r[off..off + pc].iter().copied()).collect();
                cx.add_grad(p, &part);
            }
            off += pc;
        }
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let cols = cx.node.cols;
        let parts: Vec<(Option<&[f32]>, Option<&[f32]>, usize)> =
            self.parts.iter().map(|&p| (Some(cx.value(p)), cx.tangent(p), cx.node_of(p).cols)).collect();
        let gather = |r: usize, row: &mut [f32], tangent: bool| {
            let mut off = 0;
            for &(v, t, pc) in &parts {
                let src = if tangent { t } else { v };
                match src {
                    Some(d) => row[off..off + pc].copy_from_slice(&d[r * pc..(r + 1) * pc]),
                    None => row[off..off + pc].fill(0.0),
                }
                off += pc;
            }
        };
        par_rows(out.value, cols, |r, row| gather(r, row, false));
        if let Some(t) = out.tangent {
            par_rows(t, cols, |r, row| gather(r, row, true));
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let (dy, cols) = (cx.dy, cx.node.cols);
        let mut off = 0;
        for &p in &self.parts {
            let pc = cx.node_of(p).cols;
            if let Some(dp) = cx.grad_mut(p) {
                par_rows(dp, pc, |r, row| {
                    row.iter_mut().zip(&dy[r * cols + off..r * cols + off + pc]).for_each(|(d, g)| *d += g)
                });
            }
            off += pc;
        }
    }
}

/// Row-wise concatenation of parts (data, cols) with `rows` rows.
fn concat_rows<'a>(parts: impl Iterator<Item = (&'a [f64], usize)> + Clone, rows: usize) -> Vec<f64> {
    let mut out = Vec::new();
    for r in 0..rows {
        for (data, c) in parts.clone() {
            out.extend_from_slice(&data[r * c..(r + 1) * c]);
        }
    }
    out
}

impl TapeOp for Columns {
    fn name(&self) -> &'static str {
        "columns"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let (off, end, x) = (self.off, self.off + self.width, tape.node(self.x));
        if end > x.cols {
            return Err(shape_err("column block".into(), format!("columns {off}..{end} within"), x.cols.to_string()));
        }
        Ok((x.rows, self.width, x.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let (y, ty) = (cx.fresh("value"), cx.own_tangent());
        record_columns(cx.nn, prog, &y, 0, cx.value(self.x), self.off, self.width, false)?;
        if let (Some(ty), Some(tx)) = (&ty, cx.tangent(self.x)) {
            record_columns(cx.nn, prog, ty, 0, tx, self.off, self.width, false)?;
        }
        Ok(GpuOut::new(y, ty))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        match cx.grad(self.x) {
            Some(dx) => record_columns(cx.nn, prog, dx, self.off, cx.dy, 0, self.width, true),
            None => Ok(()),
        }
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let xc = cx.node_of(self.x).cols;
        let take = |src: &[f64]| -> Vec<f64> {
            src.chunks(xc).flat_map(|r| r[self.off..self.off + self.width].iter().copied()).collect()
        };
        Ok(CpuOut::new(take(cx.value(self.x)), cx.tangent(self.x).map(take).unwrap_or_default()))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        let (dy, xc, (off, w)) = (cx.dy, cx.node_of(self.x).cols, (self.off, self.width));
        if let Some(dx) = cx.grad_mut(self.x) {
            for (r, row) in dy.chunks(w).enumerate() {
                add_into(&mut dx[r * xc + off..r * xc + off + w], row);
            }
        }
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (xc, off, w) = (cx.node_of(self.x).cols, self.off, self.width);
        let take = |src: &[f32], dst: &mut [f32]| {
            par_rows(dst, w, |r, row| row.copy_from_slice(&src[r * xc + off..r * xc + off + w]));
        };
        take(cx.value(self.x), out.value);
        if let (Some(t), Some(tx)) = (out.tangent, cx.tangent(self.x)) {
            take(tx, t);
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let (dy, xc, (off, w)) = (cx.dy, cx.node_of(self.x).cols, (self.off, self.width));
        if let Some(dx) = cx.grad_mut(self.x) {
            par_rows(dx, xc, |r, row| {
                row[off..off + w].iter_mut().zip(&dy[r * w..(r + 1) * w]).for_each(|(d, g)| *d += g)
            });
        }
    }
}

/// The f64 reference of add, concatenation and column blocks.
pub mod reference {
    /// y = a + b (residual add); its tangent is `add(ta, tb)`.
    pub fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
        a.iter().zip(b).map(|(x, y)| x + y).collect()
    }

    /// (da, db) of the residual add: both are dy.
    pub fn add_backward(dy: &[f64]) -> (Vec<f64>, Vec<f64>) {
        (dy.to_vec(), dy.to_vec())
    }

    /// `dst[:, dst_off..dst_off + width]` = (or += with `accumulate`) `src[:, src_off..]`, row by row.
    #[allow(clippy::too_many_arguments)]
    pub fn columns(
        dst: &mut [f64],
        dst_cols: usize,
        dst_off: usize,
        src: &[f64],
        src_cols: usize,
        src_off: usize,
        width: usize,
        accumulate: bool,
    ) {
        let rows = src.len().checked_div(src_cols).unwrap_or(0);
        for r in 0..rows {
            for j in 0..width {
                let v = src[r * src_cols + src_off + j];
                let o = &mut dst[r * dst_cols + dst_off + j];
                *o = if accumulate { *o + v } else { v };
            }
        }
    }

    /// y = [a | b] along features: a [B, f1], b [B, f2], y [B, f1 + f2]. Its tangent is
    /// `concat(ta, tb)` and its backward `split(dy)`.
    pub fn concat(a: &[f64], b: &[f64], f1: usize, f2: usize) -> Vec<f64> {
        let rows = a.len().checked_div(f1).or(b.len().checked_div(f2)).unwrap_or(0);
        let mut y = vec![0.0; rows * (f1 + f2)];
        for r in 0..rows {
            y[r * (f1 + f2)..r * (f1 + f2) + f1].copy_from_slice(&a[r * f1..(r + 1) * f1]);
            y[r * (f1 + f2) + f1..(r + 1) * (f1 + f2)].copy_from_slice(&b[r * f2..(r + 1) * f2]);
        }
        y
    }

    /// (a, b) with [a | b] = x [B, f1 + f2]. Its tangent is `split(tx)` and its backward
    /// `concat(da, db)`.
    pub fn split(x: &[f64], f1: usize, f2: usize) -> (Vec<f64>, Vec<f64>) {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        if f1 + f2 == 0 {
            return (a, b);
        }
        for row in x.chunks(f1 + f2) {
            a.extend_from_slice(&row[..f1]);
            b.extend_from_slice(&row[f1..]);
        }
        (a, b)
    }
}
