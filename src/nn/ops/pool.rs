//! Masked mean / max pooling over sets with tangent (shaders/nn/pool.wgsl) and its backward
//! (shaders/nn/pool_backward.wgsl). Shapes: x, tx, dx [S N, C]; mask [S, N]; y, ty, dy, arg
//! [S, C]. When S x C alone gives the device too few workgroups, the N elements of each set are
//! split too ([`pool_splits`]): the forward writes partials and shaders/nn/pool_combine.wgsl
//! combines them in split order; the mean backward walks the same splits. CPU reference:
//! [`reference`]. On the tape: [`Pool`], which keeps arg (max positions, or mean counts) for its
//! backward.

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::{KernelOptions, row_splits};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut, Saved};
use rayon::prelude::*;

use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::{Tape, TapeOp, Var, shape_err};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

pub const WG: usize = 64;

/// Fewest elements of a set one split of the pooling walks.
pub const SPLIT_MIN_ELEMENTS: usize = 16;

/// Multiply-adds one pooled value costs (three loads, each a loop over the lanes on lavapipe),
/// for the split threshold (linear::SPLIT_MIN_WORK).
pub const POOL_WORK: usize = 4;

pub const NN_POOL: &str = include_str!("../../../shaders/nn/pool.wgsl");
pub const NN_POOL_COMBINE: &str = include_str!("../../../shaders/nn/pool_combine.wgsl");
pub const NN_POOL_BACKWARD: &str = include_str!("../../../shaders/nn/pool_backward.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/pool.wgsl", NN_POOL, "PoolDims", size_of::<PoolDims>()),
    Shader::new("nn/pool_combine.wgsl", NN_POOL_COMBINE, "PoolDims", size_of::<PoolDims>()),
    Shader::new("nn/pool_backward.wgsl", NN_POOL_BACKWARD, "PoolDims", size_of::<PoolDims>()),
];

/// Each kernel in the order (mean, max).
pub struct Kernels {
    pub forward: [Kernel; 2],
    pub combine: [Kernel; 2],
    pub backward: [Kernel; 2],
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let fwd = [ReadWrite, ReadWrite, ReadWrite, Read, Read, Read, Uniform];
        let bwd = [ReadWrite, Read, Read, Read, Uniform];
        let k = |label, src, entry, b: &[Binding]| Kernel::new(ctx, label, src, entry, b);
        Self {
            forward: [k("nn.pool", NN_POOL, "pool_mean", &fwd), k("nn.pool", NN_POOL, "pool_max", &fwd)],
            combine: [
                k("nn.pool.combine", NN_POOL_COMBINE, "combine_mean", &fwd),
                k("nn.pool.combine", NN_POOL_COMBINE, "combine_max", &fwd),
            ],
            backward: [
                k("nn.pool.backward", NN_POOL_BACKWARD, "backward_mean", &bwd),
                k("nn.pool.backward", NN_POOL_BACKWARD, "backward_max", &bwd),
            ],
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PoolDims {
    pub sets: u32,
    pub n: u32,
    pub cols: u32,
    pub tangent: u32,
    /// Elements of a set per split (workgroup y).
    pub split: u32,
    pub splits: u32,
    pub pad0: u32,
    pub pad1: u32,
}

/// (elements per split, splits) of a pooling over `mask`'s sets of `cols` columns on `nn`.
pub fn pool_splits(nn: &Nn, mask: &Tensor, cols: usize) -> (usize, usize) {
    let groups = (mask.rows * cols).div_ceil(WG);
    let work = mask.rows * mask.cols * cols * POOL_WORK;
    row_splits(work, mask.cols, groups, nn.options.split_groups(), SPLIT_MIN_ELEMENTS)
}

fn dims(mask: &Tensor, cols: usize, tangent: bool, (split, splits): (usize, usize)) -> PoolDims {
    PoolDims {
        sets: mask.rows as u32,
        n: mask.cols as u32,
        cols: cols as u32,
        tangent: tangent as u32,
        split: split as u32,
        splits: splits as u32,
        pad0: 0,
        pad1: 0,
    }
}

/// `arg` (u32 bits in an f32 tensor [S, C]) keeps what the backward needs: the max positions,
/// or each set's count of kept elements (mean).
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
    let split = pool_splits(nn, mask, c);
    let u = nn.uniform("pool dims", &dims(mask, c, tx.is_some(), split));
    let k = nn.kernels::<Kernels>();
    let (txb, grid) = (tx.map_or(&nn.dummy, |t| &t.buf), (s * c).div_ceil(WG) as u32);
    if split.1 == 1 {
        let fwd = &k.forward[max as usize];
        let bind = fwd.bind(&nn.ctx, &[&y.buf, &ty.buf, &arg.buf, &x.buf, txb, &mask.buf, &u]);
        prog.push(fwd, bind, (grid, 1, 1));
        return Ok(());
    }
    // Several splits: partials [splits, S C] of this recording, then their combination.
    let part = |what| Tensor::zeros(&nn.ctx, what, split.1, s * c);
    let (py, pty, parg) = (part("pool partial values"), part("pool partial tangents"), part("pool partial counts"));
    let fwd = &k.forward[max as usize];
    let bind = fwd.bind(&nn.ctx, &[&py.buf, &pty.buf, &parg.buf, &x.buf, txb, &mask.buf, &u]);
    prog.push(fwd, bind, (grid, split.1 as u32, 1));
    let comb = &k.combine[max as usize];
    let bind = comb.bind(&nn.ctx, &[&y.buf, &ty.buf, &arg.buf, &py.buf, &pty.buf, &parg.buf, &u]);
    prog.push(comb, bind, (grid, 1, 1));
    Ok(())
}

/// dx += the pooling backward of dy (accumulates); `arg` is what the forward left there.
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
    // Max adds one value per (set, column); mean walks the sets' elements, split like the forward.
    let split = if max { (n, 1) } else { pool_splits(nn, mask, c) };
    let u = nn.uniform("pool dims", &dims(mask, c, false, split));
    let k = &nn.kernels::<Kernels>().backward[max as usize];
    let bind = k.bind(&nn.ctx, &[&dx.buf, &dy.buf, &arg.buf, &mask.buf, &u]);
    prog.push(k, bind, ((s * c).div_ceil(WG) as u32, split.1 as u32, 1));
    Ok(())
}

// ---- on the tape ----

/// Masked mean or max over the N elements of each of S sets: x [S N, C], mask [S, N].
#[derive(Clone, Debug)]
pub struct Pool {
    pub x: Var,
    pub mask: Var,
    pub max: bool,
}

impl Tape {
    /// Masked pooling of x [S N, C] over its sets; mask [S, N] (1 keeps an element).
    pub fn pool(&mut self, x: Var, mask: Var, max: bool) -> Var {
        self.record(Pool { x, mask, max }, if max { "max_pool" } else { "mean_pool" })
    }
}

impl TapeOp for Pool {
    fn name(&self) -> &'static str {
        "pool"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x, self.mask]
    }

    fn grad_inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn constants(&self) -> Vec<Var> {
        vec![self.mask]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let ((s, k), x) = (tape.shape(self.mask), tape.node(self.x));
        if x.rows != s * k {
            let what = "pool input rows (sets x elements)".to_owned();
            return Err(shape_err(what, (s * k).to_string(), x.rows.to_string()));
        }
        Ok((s, x.cols, x.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let (y, ty) = (cx.fresh("value"), cx.own_tangent());
        let arg = cx.scratch("pool argmax", cx.node.rows, cx.node.cols);
        let (x, tx, tyr) = (cx.value(self.x), cx.tangent_in(self.x), ty.as_ref().unwrap_or(cx.unused()));
        record_pool_forward(cx.nn, prog, &y, tyr, &arg, x, tx, cx.value(self.mask), self.max)?;
        Ok(GpuOut::new(y, ty).saving(arg))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        match cx.grad(self.x) {
            Some(dx) => record_pool_backward(cx.nn, prog, dx, cx.dy, cx.saved(), cx.value(self.mask), self.max),
            None => Ok(()),
        }
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let n = cx.node_of(self.mask).cols;
        let (x, mask) = (cx.value(self.x), cx.value(self.mask));
        let (y, ty, arg) = reference::pool_forward(x, cx.tangent(self.x), mask, n, cx.node.cols, self.max);
        Ok(CpuOut::new(y, if cx.node.tangent { ty } else { Vec::new() }).saving(Saved::Indices(arg)))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        if cx.needs(self.x) {
            let Saved::Indices(arg) = cx.saved() else { unreachable!("pool saves its argmax") };
            let n = cx.node_of(self.mask).cols;
            let dx = reference::pool_backward(cx.dy, arg, cx.value(self.mask), n, cx.node.cols, self.max);
            cx.add_grad(self.x, &dx);
        }
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (n, c, max) = (cx.node_of(self.mask).cols, cx.node.cols, self.max);
        let (x, tx, mask) = (cx.value(self.x), cx.tangent(self.x), cx.value(self.mask));
        let arg = &mut out.saved.indices;
        arg.resize(cx.node.len(), 0);
        // One set per task row: its kept elements' rows summed (or maxed) in element order.
        let set_rows = (16_384 / (n * c).max(1)).max(1);
        let pool_set = |s: usize, y: &mut [f32], a: &mut [u32]| {
            let keep = (0..n).filter(|&k| mask[s * n + k] != 0.0);
            let row = |k: usize| &x[(s * n + k) * c..(s * n + k + 1) * c];
            if max {
                y.fill(0.0);
                a.fill(n as u32);
                for k in keep {
                    for (j, &v) in row(k).iter().enumerate() {
                        if a[j] == n as u32 || v > y[j] {
                            y[j] = v;
                            a[j] = k as u32;
                        }
                    }
                }
            } else {
                y.fill(0.0);
                let mut cnt = 0usize;
                for k in keep {
                    y.iter_mut().zip(row(k)).for_each(|(s, v)| *s += v);
                    cnt += 1;
                }
                let inv = 1.0 / cnt.max(1) as f32;
                y.iter_mut().for_each(|v| *v *= inv);
            }
        };
        out.value.par_chunks_mut(c.max(1)).zip(arg.par_chunks_mut(c.max(1))).enumerate().with_min_len(set_rows).for_each(
            |(s, (y, a))| pool_set(s, y, a),
        );
        if let (Some(ty), Some(tx)) = (out.tangent, tx) {
            let arg: &[u32] = arg;
            ty.par_chunks_mut(c.max(1)).enumerate().with_min_len(set_rows).for_each(|(s, t)| {
                let keep = (0..n).filter(|&k| mask[s * n + k] != 0.0);
                if max {
                    for (j, v) in t.iter_mut().enumerate() {
                        let k = arg[s * c + j] as usize;
                        *v = if k < n { tx[(s * n + k) * c + j] } else { 0.0 };
                    }
                } else {
                    t.fill(0.0);
                    let mut cnt = 0usize;
                    for k in keep {
                        t.iter_mut().zip(&tx[(s * n + k) * c..(s * n + k + 1) * c]).for_each(|(s, v)| *s += v);
                        cnt += 1;
                    }
                    let inv = 1.0 / cnt.max(1) as f32;
                    t.iter_mut().for_each(|v| *v *= inv);
                }
            });
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let (n, c, max) = (cx.node_of(self.mask).cols, cx.node.cols, self.max);
        let (dy, mask, arg) = (cx.dy, cx.value(self.mask), cx.saved().indices.as_slice());
        let set_rows = (16_384 / (n * c).max(1)).max(1);
        if let Some(dx) = cx.grad_mut(self.x) {
            dx.par_chunks_mut((n * c).max(1)).enumerate().with_min_len(set_rows).for_each(|(s, d)| {
                let cnt = (0..n).filter(|&k| mask[s * n + k] != 0.0).count().max(1) as f32;
                for k in 0..n {
                    let drow = &mut d[k * c..(k + 1) * c];
                    for (j, v) in drow.iter_mut().enumerate() {
                        *v += if max {
                            if arg[s * c + j] as usize == k { dy[s * c + j] } else { 0.0 }
                        } else if mask[s * n + k] != 0.0 {
                            dy[s * c + j] / cnt
                        } else {
                            0.0
                        };
                    }
                }
            });
        }
    }
}

/// The f64 reference of both pooling kernels.
pub mod reference {
    /// (y, ty, arg) of masked pooling: x [S N, C], mask [S, N].
    pub fn pool_forward(
        x: &[f64],
        tx: Option<&[f64]>,
        mask: &[f64],
        n: usize,
        c: usize,
        max: bool,
    ) -> (Vec<f64>, Vec<f64>, Vec<usize>) {
        let sets = mask.len() / n;
        let (mut y, mut ty, mut arg) = (vec![0.0; sets * c], vec![0.0; sets * c], vec![n; sets * c]);
        for s in 0..sets {
            for j in 0..c {
                let keep: Vec<usize> = (0..n).filter(|&k| mask[s * n + k] != 0.0).collect();
                let at = |k: usize| (s * n + k) * c + j;
                if max {
                    let mut best: Option<usize> = None;
                    for &k in &keep {
                        if best.is_none_or(|b| x[at(k)] > x[at(b)]) {
                            best = Some(k);
                        }
                    }
                    if let Some(b) = best {
                        y[s * c + j] = x[at(b)];
                        ty[s * c + j] = tx.map_or(0.0, |t| t[at(b)]);
                        arg[s * c + j] = b;
                    }
                } else {
                    let cnt = keep.len().max(1) as f64;
                    y[s * c + j] = keep.iter().map(|&k| x[at(k)]).sum::<f64>() / cnt;
                    ty[s * c + j] = tx.map_or(0.0, |t| keep.iter().map(|&k| t[at(k)]).sum::<f64>() / cnt);
                }
            }
        }
        (y, ty, arg)
    }

    pub fn pool_backward(dy: &[f64], arg: &[usize], mask: &[f64], n: usize, c: usize, max: bool) -> Vec<f64> {
        let sets = mask.len() / n;
        let mut dx = vec![0.0; sets * n * c];
        for s in 0..sets {
            let cnt = (0..n).filter(|&k| mask[s * n + k] != 0.0).count().max(1) as f64;
            for k in 0..n {
                for j in 0..c {
                    dx[(s * n + k) * c + j] = if max {
                        if arg[s * c + j] == k { dy[s * c + j] } else { 0.0 }
                    } else if mask[s * n + k] != 0.0 {
                        dy[s * c + j] / cnt
                    } else {
                        0.0
                    };
                }
            }
        }
        dx
    }
}
