//! Row broadcasting and the general element-wise combination (shaders/nn/rows.wgsl): `repeat`
//! (each row k times) with its accumulating backward, and `combine`
//! y (+)= a + alpha s[row] b with any of a, s, b absent, which is the scaled add, its tangent and
//! both its backwards. CPU reference: [`reference`]. On the tape: [`Repeat`] and [`ScaledAdd`].

use crate::nn::kernel_options::KernelOptions;
use crate::nn::kernels::Shader;
pub use crate::nn::shared::{ACCUMULATE, HAS_A, HAS_B, HAS_S, NN_ROWS, RowDims, record_combine};
use crate::nn::shared::row_dims as dims;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::ops::elementwise::groups;
use reference::{combine, repeat_rows, repeat_rows_backward};
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut};
use crate::nn::native::par_rows;
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::{Tape, TapeOp, Var};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

/// Invocations per workgroup of rows.wgsl.
pub const WG: usize = 256;


/// rows.wgsl is listed with the shared kernels (nn::shared), which build its `combine`.
pub const SHADERS: &[Shader] = &[];

pub struct Kernels {
    pub repeat: Kernel,
    pub repeat_backward: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let b = [ReadWrite, Read, Read, Read, Uniform];
        Self {
            repeat: Kernel::new(ctx, "nn.rows.repeat", NN_ROWS, "repeat", &b),
            repeat_backward: Kernel::new(ctx, "nn.rows.repeat_backward", NN_ROWS, "repeat_backward", &b),
        }
    }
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

// ---- on the tape: repeat, scaled add ----

/// Every row of x k times.
#[derive(Clone, Debug)]
pub struct Repeat {
    pub x: Var,
    pub k: usize,
}

/// `a + alpha s[row] b`; s [rows, 1] is a constant.
#[derive(Clone, Debug)]
pub struct ScaledAdd {
    pub a: Var,
    pub s: Var,
    pub b: Var,
    pub alpha: f32,
}

impl Tape {
    /// Every row of x repeated k times in a row (x [S, C] -> [S k, C]).
    pub fn repeat(&mut self, x: Var, k: usize) -> Var {
        self.record(Repeat { x, k }, "repeat")
    }

    /// a + alpha s[row] b with s [rows, 1] a constant (no tangent, no gradient).
    pub fn scaled_add(&mut self, a: Var, s: Var, b: Var, alpha: f32) -> Var {
        self.record(ScaledAdd { a, s, b, alpha }, "scaled_add")
    }
}

impl TapeOp for Repeat {
    fn name(&self) -> &'static str {
        "repeat"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let x = tape.node(self.x);
        Ok((x.rows * self.k, x.cols, x.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let (y, ty) = (cx.fresh("value"), cx.own_tangent());
        record_repeat(cx.nn, prog, &y, cx.value(self.x), self.k)?;
        if let (Some(ty), Some(tx)) = (&ty, cx.tangent(self.x)) {
            record_repeat(cx.nn, prog, ty, tx, self.k)?;
        }
        Ok(GpuOut::new(y, ty))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        match cx.grad(self.x) {
            Some(dx) => record_repeat_backward(cx.nn, prog, dx, cx.dy, self.k),
            None => Ok(()),
        }
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let (c, k) = (cx.node.cols, self.k);
        let tangent = cx.tangent(self.x).map(|tx| repeat_rows(tx, c, k)).unwrap_or_default();
        Ok(CpuOut::new(repeat_rows(cx.value(self.x), c, k), tangent))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        if cx.needs(self.x) {
            let dx = repeat_rows_backward(cx.dy, cx.node.cols, self.k);
            cx.add_grad(self.x, &dx);
        }
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (c, k) = (cx.node.cols, self.k);
        let rep = |x: &[f32], y: &mut [f32]| par_rows(y, c, |r, row| row.copy_from_slice(&x[(r / k) * c..(r / k + 1) * c]));
        rep(cx.value(self.x), out.value);
        if let (Some(t), Some(tx)) = (out.tangent, cx.tangent(self.x)) {
            rep(tx, t);
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let (dy, c, k) = (cx.dy, cx.node.cols, self.k);
        if let Some(dx) = cx.grad_mut(self.x) {
            // Each source row sums its k copies in order.
            par_rows(dx, c, |r, row| {
                for copy in dy[r * k * c..(r + 1) * k * c].chunks(c.max(1)) {
                    row.iter_mut().zip(copy).for_each(|(d, g)| *d += g);
                }
            });
        }
    }
}

/// The forward of y = a + alpha s[row] b (s = None: 1) and of its tangent ta + alpha s tb.
pub(crate) fn combine_forward(
    cx: &GpuForward,
    prog: &mut Program,
    a: Var,
    s: Option<Var>,
    b: Var,
    alpha: f32,
) -> Result<GpuOut, NnError> {
    let (y, ty) = (cx.fresh("value"), cx.own_tangent());
    let sv = s.map(|s| cx.value(s));
    record_combine(cx.nn, prog, &y, Some(cx.value(a)), sv, Some(cx.value(b)), alpha, false)?;
    if let Some(ty) = &ty {
        record_combine(cx.nn, prog, ty, cx.tangent(a), sv, cx.tangent(b), alpha, false)?;
    }
    Ok(GpuOut::new(y, ty))
}

impl TapeOp for ScaledAdd {
    fn name(&self) -> &'static str {
        "scaled_add"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.a, self.s, self.b]
    }

    fn grad_inputs(&self) -> Vec<Var> {
        vec![self.a, self.b]
    }

    fn constants(&self) -> Vec<Var> {
        vec![self.s]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        tape.same_shape("scaled add operands", self.a, self.b)?;
        let (a, b) = (tape.node(self.a), tape.node(self.b));
        tape.need_shape("scaled add row scale", self.s, (a.rows, 1))?;
        Ok((a.rows, a.cols, a.tangent || b.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        combine_forward(cx, prog, self.a, Some(self.s), self.b, self.alpha)
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        if let Some(da) = cx.grad(self.a) {
            record_combine(cx.nn, prog, da, Some(cx.dy), None, None, 1.0, true)?;
        }
        if let Some(db) = cx.grad(self.b) {
            record_combine(cx.nn, prog, db, None, Some(cx.value(self.s)), Some(cx.dy), self.alpha, true)?;
        }
        Ok(())
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let (node, al, s) = (cx.node, self.alpha as f64, Some(cx.value(self.s)));
        let value = combine(Some(cx.value(self.a)), s, Some(cx.value(self.b)), al, node.cols, node.len());
        let tangent = if node.tangent {
            combine(cx.tangent(self.a), s, cx.tangent(self.b), al, node.cols, node.len())
        } else {
            Vec::new()
        };
        Ok(CpuOut::new(value, tangent))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        let (dy, node) = (cx.dy, cx.node);
        cx.add_grad(self.a, dy);
        if cx.needs(self.b) {
            let d = combine(None, Some(cx.value(self.s)), Some(dy), self.alpha as f64, node.cols, node.len());
            cx.add_grad(self.b, &d);
        }
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (cols, al, s) = (cx.node.cols, self.alpha, cx.value(self.s));
        let comb = |a: Option<&[f32]>, b: Option<&[f32]>, y: &mut [f32]| {
            par_rows(y, cols, |r, row| {
                let f = al * s[r];
                for (j, v) in row.iter_mut().enumerate() {
                    let i = r * cols + j;
                    *v = a.map_or(0.0, |a| a[i]) + b.map_or(0.0, |b| f * b[i]);
                }
            })
        };
        comb(Some(cx.value(self.a)), Some(cx.value(self.b)), out.value);
        if let Some(t) = out.tangent {
            comb(cx.tangent(self.a), cx.tangent(self.b), t);
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        let (dy, cols, al) = (cx.dy, cx.node.cols, self.alpha);
        cx.add_grad(self.a, dy);
        let s = cx.value(self.s);
        if let Some(db) = cx.grad_mut(self.b) {
            par_rows(db, cols, |r, row| {
                let f = al * s[r];
                row.iter_mut().zip(&dy[r * cols..(r + 1) * cols]).for_each(|(d, g)| *d += f * g);
            });
        }
    }
}

/// The f64 reference of rows.wgsl.
pub mod reference {
    /// y [S k, C]: every row of x [S, C] k times.
    pub fn repeat_rows(x: &[f64], cols: usize, k: usize) -> Vec<f64> {
        x.chunks(cols.max(1)).flat_map(|r| std::iter::repeat_n(r, k).flatten().copied()).collect()
    }

    /// dx [S, C]: rows of dy [S k, C] summed in groups of k.
    pub fn repeat_rows_backward(dy: &[f64], cols: usize, k: usize) -> Vec<f64> {
        let sets = dy.len() / (cols * k).max(1);
        let mut dx = vec![0.0; sets * cols];
        for (r, row) in dy.chunks(cols.max(1)).enumerate() {
            for (c, v) in row.iter().enumerate() {
                dx[(r / k) * cols + c] += v;
            }
        }
        dx
    }

    /// a + alpha s[row] b with absent terms dropped (s absent = 1), over `len` elements of width `cols`.
    pub fn combine(
        a: Option<&[f64]>,
        s: Option<&[f64]>,
        b: Option<&[f64]>,
        alpha: f64,
        cols: usize,
        len: usize,
    ) -> Vec<f64> {
        (0..len)
            .map(|i| {
                let av = a.map_or(0.0, |a| a[i]);
                let f = alpha * s.map_or(1.0, |s| s[i / cols]);
                av + b.map_or(0.0, |b| f * b[i])
            })
            .collect()
    }
}
