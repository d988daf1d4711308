//! Regression losses (shaders/nn/loss.wgsl) and the deterministic sum (shaders/nn/reduce.wgsl).
//! Shapes: y, target, dy [B, D]; row_loss [B]. CPU reference: [`reference`]. On the tape: the
//! loss [`Regression`]; every loss's items are summed into the loss ring by `record_reduce`.

use crate::nn::kernel_options::KernelOptions;
use crate::nn::kernels::Shader;
pub use crate::nn::shared::{ReduceDims, record_reduce};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::CpuLoss;
use crate::nn::tape::gpu::GpuLoss;
use crate::nn::tape::{Tape, TapeLoss, Var};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

/// Rows per workgroup of loss.wgsl.
pub const WG: usize = 64;

pub const NN_LOSS: &str =
    concat!(include_str!("../../../shaders/nn/loss_dims.wgsl"), include_str!("../../../shaders/nn/loss.wgsl"));

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/loss.wgsl", NN_LOSS, "LossDims", size_of::<LossDims>()),
];

pub struct Kernels {
    pub loss: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        Self {
            loss: Kernel::new(ctx, "nn.loss", NN_LOSS, "per_row", &[ReadWrite, ReadWrite, Read, Read, Uniform]),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LossDims {
    pub rows: u32,
    pub cols: u32,
    pub kind: u32,
    pub pad0: u32,
    pub p: f32,
    pub c: f32,
    pub scale: f32,
    pub pad1: f32,
}

/// The loss formula of loss.wgsl: `kind` 0 MSE, 1 L1; adaptive weight 1 / (e + c)^p per row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegressionLoss {
    pub l1: bool,
    pub p: f32,
    pub c: f32,
    pub scale: f32,
}

impl RegressionLoss {
    /// The uniform for a batch of `rows` x `cols` outputs.
    pub fn dims(&self, rows: usize, cols: usize) -> LossDims {
        LossDims {
            rows: rows as u32,
            cols: cols as u32,
            kind: self.l1 as u32,
            pad0: 0,
            p: self.p,
            c: self.c,
            scale: self.scale,
            pad1: 0.0,
        }
    }
}

pub fn record_regression_loss(
    nn: &Nn,
    prog: &mut Program,
    dy: &Tensor,
    row_loss: &Tensor,
    y: &Tensor,
    target: &Tensor,
    loss: RegressionLoss,
) -> Result<(), NnError> {
    let (b, d) = y.shape();
    expect_shape("loss target", (b, d), target.shape())?;
    expect_shape("loss gradient", (b, d), dy.shape())?;
    expect_shape("row losses", (1, b), row_loss.shape())?;
    let u = nn.uniform("loss dims", &loss.dims(b, d));
    let k = &nn.kernels::<Kernels>().loss;
    let bind = k.bind(&nn.ctx, &[&dy.buf, &row_loss.buf, &y.buf, &target.buf, &u]);
    prog.push(k, bind, (b.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

// ---- on the tape ----

/// Mean over rows of sum_j g(y - target), g = |.| (L1) or (.)^2, with the adaptive row weight
/// 1 / (e + c)^p held constant (p = 0: none); divided by the width too when `per_element`. The
/// target is a constant of the loss.
#[derive(Clone, Debug)]
pub struct Regression {
    pub y: Var,
    pub target: Var,
    pub l1: bool,
    pub p: f32,
    pub c: f32,
    pub per_element: bool,
}

impl Tape {
    /// Mean over rows of the L1 (or squared) error against a constant target.
    pub fn regression_loss(&mut self, name: &str, y: Var, target: Var, l1: bool, weight: f32) {
        self.add_loss(name, Regression { y, target, l1, p: 0.0, c: 1e-3, per_element: false }, weight);
    }

    /// Mean over every element of the L1 (or squared) error against a constant target.
    pub fn regression_loss_mean(&mut self, name: &str, y: Var, target: Var, l1: bool, weight: f32) {
        self.add_loss(name, Regression { y, target, l1, p: 0.0, c: 1e-3, per_element: true }, weight);
    }

    /// Regression with MeanFlow's adaptive row weight 1 / (e + c)^p.
    #[allow(clippy::too_many_arguments)]
    pub fn adaptive_regression_loss(&mut self, name: &str, y: Var, target: Var, l1: bool, p: f32, c: f32, weight: f32) {
        self.add_loss(name, Regression { y, target, l1, p, c, per_element: false }, weight);
    }
}

/// The n of a regression's mean over `rows` x `cols` outputs (its scale is 1 / n): rows, or
/// every element when `per_element`; at least 1.
pub fn mean_count(rows: usize, cols: usize, per_element: bool) -> usize {
    if per_element { rows * cols } else { rows }.max(1)
}

impl TapeLoss for Regression {
    fn differentiated(&self) -> Var {
        self.y
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.y, self.target]
    }

    fn check(&self, tape: &Tape) -> Result<(), NnError> {
        tape.need_shape("regression target", self.target, tape.shape(self.y))
    }

    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError> {
        let items = cx.scratch("row losses", 1, cx.rows);
        let scale = 1.0 / mean_count(cx.rows, cx.cols, self.per_element) as f32;
        let spec = RegressionLoss { l1: self.l1, p: self.p, c: self.c, scale };
        record_regression_loss(cx.nn, prog, cx.dz, &items, cx.value(self.y), cx.value(self.target), spec)?;
        cx.seed(prog, None, 1.0)?;
        Ok(items)
    }

    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError> {
        let (rows, cols) = cx.shape(self.y);
        let scale = 1.0 / mean_count(rows, cols, self.per_element) as f64;
        let (y, target) = (cx.value(self.y), cx.held(self.target));
        Ok(reference::regression_loss(y, target, cols, self.l1, self.p as f64, self.c as f64, scale))
    }
}

/// The f64 reference of loss.wgsl.
pub mod reference {
    /// (total loss, dy) of nn::ops::loss::RegressionLoss.
    pub fn regression_loss(
        y: &[f64],
        target: &[f64],
        cols: usize,
        l1: bool,
        p: f64,
        c: f64,
        scale: f64,
    ) -> (f64, Vec<f64>) {
        let mut total = 0.0;
        let mut dy = vec![0.0; y.len()];
        for (r, (yr, tr)) in y.chunks(cols).zip(target.chunks(cols)).enumerate() {
            let e: f64 = yr.iter().zip(tr).map(|(a, b)| if l1 { (a - b).abs() } else { (a - b).powi(2) }).sum();
            let w = if p != 0.0 { (e + c).powf(-p) } else { 1.0 };
            total += scale * w * e;
            for j in 0..cols {
                let d = yr[j] - tr[j];
                dy[r * cols + j] = scale * w * if l1 { sign(d) } else { 2.0 * d };
            }
        }
        (total, dy)
    }

    fn sign(d: f64) -> f64 {
        if d > 0.0 {
            1.0
        } else if d < 0.0 {
            -1.0
        } else {
            0.0
        }
    }
}
