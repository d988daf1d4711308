//! The MeanFlow target and the regression loss fused (shaders/nn/meanflow_loss.wgsl): the
//! target t = v - h tu (stop-gradient) is never written, and the step saves a dispatch and a
//! pass over the batch. Shapes: du, u, tu, v [B, D]; h [B, 1]; row_loss [1, B]. The loss
//! formula and uniform are those of nn::ops::loss (LossDims, RegressionLoss). CPU reference:
//! [`reference`]. On the tape: the loss [`MeanFlow`].

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::KernelOptions;
use super::loss::{LossDims, RegressionLoss, mean_count};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::CpuLoss;
use crate::nn::tape::gpu::GpuLoss;
use crate::nn::tape::{Tape, TapeLoss, Var, shape_err};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

/// Rows per workgroup of meanflow_loss.wgsl.
pub const WG: usize = 64;

pub const NN_MEANFLOW_LOSS: &str =
    concat!(include_str!("../../../shaders/nn/loss_dims.wgsl"), include_str!("../../../shaders/nn/meanflow_loss.wgsl"));

pub const SHADERS: &[Shader] =
    &[Shader::new("nn/meanflow_loss.wgsl", NN_MEANFLOW_LOSS, "LossDims", size_of::<LossDims>())];

pub struct Kernels {
    pub loss: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        let b = [ReadWrite, ReadWrite, Read, Read, Read, Read, Uniform];
        Self { loss: Kernel::new(ctx, "nn.meanflow_loss", NN_MEANFLOW_LOSS, "main", &b) }
    }
}

/// Records row_loss and du = dL/du for the output u with tangent tu, velocity v and h = t - r.
#[allow(clippy::too_many_arguments)]
pub fn record_meanflow_loss(
    nn: &Nn,
    prog: &mut Program,
    du: &Tensor,
    row_loss: &Tensor,
    u: &Tensor,
    tu: &Tensor,
    v: &Tensor,
    h: &Tensor,
    loss: RegressionLoss,
) -> Result<(), NnError> {
    let (b, d) = u.shape();
    expect_shape("meanflow loss output tangent", (b, d), tu.shape())?;
    expect_shape("meanflow loss velocity", (b, d), v.shape())?;
    expect_shape("meanflow loss t - r", (b, 1), h.shape())?;
    expect_shape("meanflow loss gradient", (b, d), du.shape())?;
    expect_shape("row losses", (1, b), row_loss.shape())?;
    let uni = nn.uniform("meanflow loss dims", &loss.dims(b, d));
    let k = &nn.kernels::<Kernels>().loss;
    let bind = k.bind(&nn.ctx, &[&du.buf, &row_loss.buf, &u.buf, &tu.buf, &v.buf, &h.buf, &uni]);
    prog.push(k, bind, (b.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

// ---- on the tape ----

/// MeanFlow's regression of u against the stop-gradient target v - h du/dt, du/dt being u's own
/// tangent (h [rows, 1] = t - r): the target and the loss in one kernel.
#[derive(Clone, Debug)]
pub struct MeanFlow {
    pub u: Var,
    pub v: Var,
    pub h: Var,
    pub l1: bool,
    pub per_element: bool,
}

impl Tape {
    /// MeanFlow: u against sg(v - h du/dt) from u's own tangent, L1 or squared, mean over rows
    /// (or over every element with `per_element`).
    #[allow(clippy::too_many_arguments)]
    pub fn meanflow_loss(&mut self, name: &str, u: Var, v: Var, h: Var, l1: bool, per_element: bool, weight: f32) {
        self.add_loss(name, MeanFlow { u, v, h, l1, per_element }, weight);
    }
}

impl TapeLoss for MeanFlow {
    fn differentiated(&self) -> Var {
        self.u
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.u, self.v, self.h]
    }

    fn check(&self, tape: &Tape) -> Result<(), NnError> {
        if !tape.has_tangent(self.u) {
            return Err(shape_err("meanflow loss output".into(), "a tangent".into(), "none".into()));
        }
        tape.need_shape("meanflow velocity", self.v, tape.shape(self.u))?;
        tape.need_shape("meanflow t - r", self.h, (tape.rows(self.u), 1))
    }

    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError> {
        let items = cx.scratch("row losses", 1, cx.rows);
        let scale = 1.0 / mean_count(cx.rows, cx.cols, self.per_element) as f32;
        let spec = RegressionLoss { l1: self.l1, p: 0.0, c: 1e-3, scale };
        let tu = cx.tangent(self.u).expect("a meanflow loss checks its tangent");
        let (u, v, h) = (cx.value(self.u), cx.value(self.v), cx.value(self.h));
        record_meanflow_loss(cx.nn, prog, cx.dz, &items, u, tu, v, h, spec)?;
        cx.seed(prog, None, 1.0)?;
        Ok(items)
    }

    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError> {
        // The tangent is part of the stop-gradient target: frozen like the others.
        let tu = cx.held_tangent(self.u);
        let (rows, cols) = cx.shape(self.u);
        let scale = 1.0 / mean_count(rows, cols, self.per_element) as f64;
        let (u, v, h) = (cx.value(self.u), cx.value(self.v), cx.value(self.h));
        Ok(reference::meanflow_loss(u, tu, v, h, cols, self.l1, 0.0, 1e-3, scale))
    }

    // The whole field or action batch passes through this loss: its own f32 rule, not the
    // default's widening (the item sums in f64, in row order).
    fn native(&self, tape: &Tape, vals: &[Vec<f32>], tans: &[Vec<f32>]) -> Result<(f32, Vec<f32>), NnError> {
        let (rows, cols) = tape.shape(self.u);
        let scale = 1.0 / mean_count(rows, cols, self.per_element) as f32;
        let (u, tu, v, h) = (&vals[self.u.0], &tans[self.u.0], &vals[self.v.0], &vals[self.h.0]);
        let mut grad = vec![0.0f32; u.len()];
        let mut total = 0.0f64;
        for r in 0..rows {
            let span = r * cols..(r + 1) * cols;
            let mut e = 0.0f32;
            for ((g, (&uv, &tv)), &vv) in grad[span.clone()].iter_mut().zip(u[span.clone()].iter().zip(&tu[span.clone()])).zip(&v[span]) {
                let d = uv - (vv - h[r] * tv);
                e += if self.l1 { d.abs() } else { d * d };
                *g = scale * if self.l1 { d.signum() * (d != 0.0) as u32 as f32 } else { 2.0 * d };
            }
            total += (scale * e) as f64;
        }
        Ok((total as f32, grad))
    }
}

/// The f64 reference of meanflow_loss.wgsl.
pub mod reference {
    use super::super::elementwise::reference::scaled_add;
    use super::super::loss::reference::regression_loss;

    /// (total loss, du) of nn::ops::meanflow_loss: the regression loss of `u` against the
    /// stop-gradient target v - h tu (h one value per row).
    #[allow(clippy::too_many_arguments)]
    pub fn meanflow_loss(
        u: &[f64],
        tu: &[f64],
        v: &[f64],
        h: &[f64],
        cols: usize,
        l1: bool,
        p: f64,
        c: f64,
        scale: f64,
    ) -> (f64, Vec<f64>) {
        regression_loss(u, &scaled_add(v, h, tu, cols, -1.0), cols, l1, p, c, scale)
    }
}
