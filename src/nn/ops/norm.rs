//! LayerNorm with tangent (shaders/nn/layernorm.wgsl) and its backward
//! (shaders/nn/layernorm_backward.wgsl). Shapes: x, tx, y, ty, dy, dx [B, C]; stats [B, 2];
//! gain and bias [C] in the parameter store. CPU reference: [`reference`]. On the tape:
//! [`Norm`], which keeps the row statistics for its backward.

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::KernelOptions;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut, slice};
use rayon::prelude::*;

use crate::nn::native::par_rows;
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::{Tape, TapeOp, Var, Weights, shape_err};
use crate::nn::{Nn, NnError, ParamId, Program, Tensor, expect_shape};

pub const WG: usize = 64;

pub const NN_LAYERNORM: &str = include_str!("../../../shaders/nn/layernorm.wgsl");
pub const NN_LAYERNORM_BACKWARD: &str = include_str!("../../../shaders/nn/layernorm_backward.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/layernorm.wgsl", NN_LAYERNORM, "NormDims", size_of::<NormDims>()),
    Shader::new("nn/layernorm_backward.wgsl", NN_LAYERNORM_BACKWARD, "NormDims", size_of::<NormDims>()),
];

pub struct Kernels {
    pub forward: Kernel,
    pub dx: Kernel,
    pub dparams: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let fwd = [ReadWrite, ReadWrite, ReadWrite, Read, Read, Read, Uniform];
        let bwd = [ReadWrite, Read, Read, Read, Read, Uniform];
        Self {
            forward: Kernel::new(ctx, "nn.layernorm", NN_LAYERNORM, "forward", &fwd),
            dx: Kernel::new(ctx, "nn.layernorm.dx", NN_LAYERNORM_BACKWARD, "dx", &bwd),
            dparams: Kernel::new(ctx, "nn.layernorm.dparams", NN_LAYERNORM_BACKWARD, "dparams", &bwd),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct NormDims {
    pub rows: u32,
    pub cols: u32,
    pub g_off: u32,
    pub b_off: u32,
    pub tangent: u32,
    pub eps: f32,
    pub pad0: u32,
    pub pad1: u32,
}

/// A LayerNorm's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerNorm {
    pub cols: usize,
    pub gain: ParamId,
    pub bias: ParamId,
    pub eps: f32,
}

impl LayerNorm {
    /// Adds `name.weight` (the gain, ones) and `name.bias` (zeros), PyTorch's names.
    pub fn new(layout: &mut crate::nn::ParamLayout, name: &str, cols: usize) -> Self {
        let gain = layout.add(&format!("{name}.weight"), &[cols], vec![1.0; cols]);
        let bias = layout.add(&format!("{name}.bias"), &[cols], vec![0.0; cols]);
        Self { cols, gain, bias, eps: 1e-5 }
    }

    fn dims(&self, rows: usize, tangent: bool) -> NormDims {
        NormDims {
            rows: rows as u32,
            cols: self.cols as u32,
            g_off: self.gain.offset as u32,
            b_off: self.bias.offset as u32,
            tangent: tangent as u32,
            eps: self.eps,
            pad0: 0,
            pad1: 0,
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub fn record_layernorm_forward(
    nn: &Nn,
    prog: &mut Program,
    y: &Tensor,
    ty: &Tensor,
    stats: &Tensor,
    x: &Tensor,
    tx: Option<&Tensor>,
    params: &Tensor,
    ln: &LayerNorm,
) -> Result<(), NnError> {
    let rows = x.rows;
    expect_shape("layernorm input", (rows, ln.cols), x.shape())?;
    expect_shape("layernorm output", (rows, ln.cols), y.shape())?;
    expect_shape("layernorm stats", (rows, 2), stats.shape())?;
    if let Some(t) = tx {
        expect_shape("layernorm input tangent", (rows, ln.cols), t.shape())?;
        expect_shape("layernorm output tangent", (rows, ln.cols), ty.shape())?;
    }
    let u = nn.uniform("layernorm dims", &ln.dims(rows, tx.is_some()));
    let k = &nn.kernels::<Kernels>().forward;
    let bind = k.bind(&nn.ctx, &[&y.buf, &ty.buf, &stats.buf, &x.buf, tx.map_or(&nn.dummy, |t| &t.buf), &params.buf, &u]);
    prog.push(k, bind, (rows.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

/// dx and the gain/bias gradients (in `grads`), all accumulated: every backward adds into its
/// gradients, cleared once per step by the caller.
#[allow(clippy::too_many_arguments)]
pub fn record_layernorm_backward(
    nn: &Nn,
    prog: &mut Program,
    dx: &Tensor,
    grads: &Tensor,
    dy: &Tensor,
    x: &Tensor,
    stats: &Tensor,
    params: &Tensor,
    ln: &LayerNorm,
) -> Result<(), NnError> {
    let rows = x.rows;
    expect_shape("layernorm input", (rows, ln.cols), x.shape())?;
    expect_shape("layernorm output gradient", (rows, ln.cols), dy.shape())?;
    expect_shape("layernorm input gradient", (rows, ln.cols), dx.shape())?;
    expect_shape("layernorm stats", (rows, 2), stats.shape())?;
    let u = nn.uniform("layernorm dims", &ln.dims(rows, false));
    let k = nn.kernels::<Kernels>();
    let bind = k.dx.bind(&nn.ctx, &[&dx.buf, &dy.buf, &x.buf, &stats.buf, &params.buf, &u]);
    prog.push(&k.dx, bind, (rows.div_ceil(WG) as u32, 1, 1));
    let bind = k.dparams.bind(&nn.ctx, &[&grads.buf, &dy.buf, &x.buf, &stats.buf, &params.buf, &u]);
    prog.push(&k.dparams, bind, (ln.cols.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

// ---- on the tape ----

/// LayerNorm of x's rows with `ln`'s gain and bias.
#[derive(Clone, Debug)]
pub struct Norm {
    pub x: Var,
    pub ln: LayerNorm,
    pub weights: Weights,
}

impl Tape {
    pub fn layernorm(&mut self, x: Var, ln: &LayerNorm, weights: Weights, label: &str) -> Var {
        self.record(Norm { x, ln: *ln, weights }, label)
    }
}

impl TapeOp for Norm {
    fn name(&self) -> &'static str {
        "layernorm"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn params(&self) -> Option<(Weights, Vec<ParamId>)> {
        Some((self.weights, vec![self.ln.gain, self.ln.bias]))
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let x = tape.node(self.x);
        if x.cols != self.ln.cols {
            return Err(shape_err("layernorm input width".into(), self.ln.cols.to_string(), x.cols.to_string()));
        }
        Ok((x.rows, self.ln.cols, x.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let (y, ty) = (cx.fresh("value"), cx.own_tangent());
        let stats = cx.scratch("layernorm stats", cx.node.rows, 2);
        let (x, tx, tyr) = (cx.value(self.x), cx.tangent_in(self.x), ty.as_ref().unwrap_or(cx.unused()));
        record_layernorm_forward(cx.nn, prog, &y, tyr, &stats, x, tx, cx.weights(self.weights), &self.ln)?;
        Ok(GpuOut::new(y, ty).saving(stats))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        let learn = cx.learns(self.weights, self.ln.gain);
        let dx = cx.grad(self.x);
        if !learn && dx.is_none() {
            return Ok(());
        }
        // The kernel writes dx whenever it runs: an input without a gradient gets scratch.
        let scratch;
        let dx = match dx {
            Some(d) => d,
            None => {
                scratch = cx.scratch("unused layernorm dx", cx.node.rows, cx.node.cols);
                &scratch
            }
        };
        let sink = cx.param_grads(learn);
        let (x, params) = (cx.value(self.x), cx.weights(self.weights));
        record_layernorm_backward(cx.nn, prog, dx, sink, cx.dy, x, cx.saved(), params, &self.ln)
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let w = cx.weights(self.weights);
        let (g, b) = (slice(w, self.ln.gain), slice(w, self.ln.bias));
        let (y, ty, _) = reference::layernorm_forward(cx.value(self.x), cx.tangent(self.x), g, b, self.ln.eps as f64);
        Ok(CpuOut::new(y, ty))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        let gain = slice(cx.weights(self.weights), self.ln.gain);
        let (dx, dg, db) = reference::layernorm_backward(cx.dy, cx.value(self.x), gain, self.ln.eps as f64);
        if cx.learns(self.weights, self.ln.gain) {
            cx.add_param_grad(self.ln.gain, &dg);
            cx.add_param_grad(self.ln.bias, &db);
        }
        cx.add_grad(self.x, &dx);
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (c, eps) = (self.ln.cols, self.ln.eps);
        let w = cx.weights(self.weights);
        let (g, b) = (&w[self.ln.gain.offset..][..c], &w[self.ln.bias.offset..][..c]);
        let (x, tx) = (cx.value(self.x), cx.tangent(self.x));
        let stats = &mut out.saved.values;
        stats.resize(2 * cx.node.rows, 0.0);
        for (r, st) in stats.chunks_mut(2).enumerate() {
            let xr = &x[r * c..(r + 1) * c];
            let mean = xr.iter().sum::<f32>() / c as f32;
            let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / c as f32;
            st[0] = mean;
            st[1] = 1.0 / (var + eps).sqrt();
        }
        let stats: &[f32] = stats;
        par_rows(out.value, c, |r, y| {
            let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
            for j in 0..c {
                y[j] = (x[r * c + j] - mean) * rstd * g[j] + b[j];
            }
        });
        if let (Some(ty), Some(tx)) = (out.tangent, tx) {
            par_rows(ty, c, |r, t| {
                let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
                let (xr, tr) = (&x[r * c..(r + 1) * c], &tx[r * c..(r + 1) * c]);
                let tm = tr.iter().sum::<f32>() / c as f32;
                let txh = tr.iter().zip(xr).map(|(a, v)| a * (v - mean) * rstd).sum::<f32>() / c as f32;
                for j in 0..c {
                    t[j] = g[j] * rstd * (tr[j] - tm - (xr[j] - mean) * rstd * txh);
                }
            });
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let learn = cx.learns(self.weights, self.ln.gain);
        if !learn && !cx.needs(self.x) {
            return;
        }
        let c = self.ln.cols;
        let (dy, x, stats) = (cx.dy, cx.value(self.x), cx.saved().values.as_slice());
        let g = &cx.weights(self.weights)[self.ln.gain.offset..][..c];
        let rows = cx.node.rows;
        // Fixed blocks of rows: dx rows in place, each block's dg/db partials summed in block order.
        let block = (16_384 / c.max(1)).max(1);
        let mut scratch = Vec::new();
        let (dx, pg) = cx.grad_and_params(self.x);
        let dx: &mut [f32] = match dx {
            Some(d) => d,
            None => {
                scratch.resize(rows * c, 0.0);
                &mut scratch
            }
        };
        let partials: Vec<(Vec<f32>, Vec<f32>)> = dx
            .par_chunks_mut((block * c).max(1))
            .enumerate()
            .map(|(bi, d)| {
                let (mut dg, mut db) = (vec![0.0f32; c], vec![0.0f32; c]);
                for (i, drow) in d.chunks_mut(c).enumerate() {
                    let r = bi * block + i;
                    let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
                    let (xr, gr) = (&x[r * c..(r + 1) * c], &dy[r * c..(r + 1) * c]);
                    let (mut m1, mut m2) = (0.0f32, 0.0f32);
                    for j in 0..c {
                        let xh = (xr[j] - mean) * rstd;
                        let dxh = gr[j] * g[j];
                        m1 += dxh;
                        m2 += dxh * xh;
                        dg[j] += gr[j] * xh;
                        db[j] += gr[j];
                    }
                    let (m1, m2) = (m1 / c as f32, m2 / c as f32);
                    for j in 0..c {
                        let xh = (xr[j] - mean) * rstd;
                        drow[j] += rstd * (gr[j] * g[j] - m1 - xh * m2);
                    }
                }
                (dg, db)
            })
            .collect();
        if learn {
            let (go, bo) = (self.ln.gain.offset, self.ln.bias.offset);
            for (dg, db) in &partials {
                pg[go..go + c].iter_mut().zip(dg).for_each(|(a, b)| *a += b);
                pg[bo..bo + c].iter_mut().zip(db).for_each(|(a, b)| *a += b);
            }
        }
    }
}

/// The f64 reference of both LayerNorm kernels.
pub mod reference {
    /// (y, ty, stats) of LayerNorm with gain `g` and bias `b`.
    pub fn layernorm_forward(
        x: &[f64],
        tx: Option<&[f64]>,
        g: &[f64],
        b: &[f64],
        eps: f64,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let c = g.len();
        let mut y = vec![0.0; x.len()];
        let mut ty = if tx.is_some() { vec![0.0; x.len()] } else { Vec::new() };
        let mut stats = Vec::new();
        for (r, xr) in x.chunks(c).enumerate() {
            let mean = xr.iter().sum::<f64>() / c as f64;
            let var = xr.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / c as f64;
            let rstd = 1.0 / (var + eps).sqrt();
            stats.extend([mean, rstd]);
            let xh: Vec<f64> = xr.iter().map(|v| (v - mean) * rstd).collect();
            for j in 0..c {
                y[r * c + j] = xh[j] * g[j] + b[j];
            }
            if let Some(tx) = tx {
                let t = &tx[r * c..(r + 1) * c];
                let tm = t.iter().sum::<f64>() / c as f64;
                let txh = t.iter().zip(&xh).map(|(a, h)| a * h).sum::<f64>() / c as f64;
                for j in 0..c {
                    ty[r * c + j] = g[j] * rstd * (t[j] - tm - xh[j] * txh);
                }
            }
        }
        (y, ty, stats)
    }

    /// (dx, dg, db) of LayerNorm.
    pub fn layernorm_backward(dy: &[f64], x: &[f64], g: &[f64], eps: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let c = g.len();
        let (_, _, stats) = layernorm_forward(x, None, g, &vec![0.0; c], eps);
        let mut dx = vec![0.0; x.len()];
        let (mut dg, mut db) = (vec![0.0; c], vec![0.0; c]);
        for r in 0..x.len() / c {
            let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
            let xh: Vec<f64> = (0..c).map(|j| (x[r * c + j] - mean) * rstd).collect();
            let dxh: Vec<f64> = (0..c).map(|j| dy[r * c + j] * g[j]).collect();
            let m1 = dxh.iter().sum::<f64>() / c as f64;
            let m2 = dxh.iter().zip(&xh).map(|(a, h)| a * h).sum::<f64>() / c as f64;
            for j in 0..c {
                dx[r * c + j] = rstd * (dxh[j] - m1 - xh[j] * m2);
                dg[j] += dy[r * c + j] * xh[j];
                db[j] += dy[r * c + j];
            }
        }
        (dx, dg, db)
    }
}
