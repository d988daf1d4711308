//! The MeanFlow target and the regression loss fused (shaders/nn/meanflow_loss.wgsl): the
//! target t = v - h tu (stop-gradient) is never written, and the step saves a dispatch and a
//! pass over the batch. Shapes: du, u, tu, v [B, D]; h [B, 1]; row_loss [1, B]. The loss
//! formula and uniform are those of nn::ops::loss (LossDims, RegressionLoss). CPU reference:
//! nn::ref_cpu::meanflow_loss.

use super::Shader;
use super::linear::LinearConfig;
use super::loss::{LossDims, RegressionLoss};
use crate::gpu::{Binding, GpuContext, Kernel};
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
    pub fn new(ctx: &GpuContext, _: &LinearConfig) -> Self {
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
