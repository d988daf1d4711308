//! A DeepSets / PointNet set encoder: rho(pool_n phi(x[s, n])) with masked mean or max pooling.
//! Forward with or without tangents, backward through the saved tapes. CPU reference: the
//! composition of nn::ref_cpu::{mlp_forward, pool_forward} (see tests/nn_set.rs).

use super::ops::pool::{record_pool_backward, record_pool_forward};
use super::{Activation, Mlp, MlpTape, Nn, NnError, ParamLayout, Program, Tensor};
use crate::util::Rng;

#[derive(Clone, Debug)]
pub struct SetEncoder {
    pub phi: Mlp,
    pub rho: Mlp,
    pub max_pool: bool,
}

/// Saved state of one batch of `sets` sets of `n` elements.
pub struct SetTape {
    pub sets: usize,
    pub n: usize,
    pub phi: MlpTape,
    pub rho: MlpTape,
    pub mask: Tensor,
    arg: Tensor,
}

impl SetEncoder {
    /// `phi_widths` maps an element to features; `rho_widths[0]` must equal its last width.
    pub fn new(
        layout: &mut ParamLayout,
        name: &str,
        phi_widths: &[usize],
        rho_widths: &[usize],
        act: Activation,
        max_pool: bool,
        rng: &mut Rng,
    ) -> Self {
        assert_eq!(phi_widths.last(), rho_widths.first(), "pooled width feeds rho");
        let phi = Mlp::new(layout, &format!("{name}.phi"), phi_widths, act, false, rng);
        let rho = Mlp::new(layout, &format!("{name}.rho"), rho_widths, act, false, rng);
        Self { phi, rho, max_pool }
    }

    /// Buffers for `sets` sets of `n` elements: inputs in `tape.phi.x` [sets n, in] and
    /// `tape.mask` [sets, n]; the encoding in `tape.rho.output()` [sets, out].
    pub fn tape(&self, nn: &Nn, sets: usize, n: usize) -> SetTape {
        SetTape {
            sets,
            n,
            phi: self.phi.tape(nn, sets * n),
            rho: self.rho.tape(nn, sets),
            mask: Tensor::zeros(&nn.ctx, "set.mask", sets, n),
            arg: Tensor::zeros(&nn.ctx, "set.arg", sets, self.phi.out()),
        }
    }

    pub fn record_forward(
        &self,
        nn: &Nn,
        prog: &mut Program,
        t: &SetTape,
        params: &Tensor,
        tangent: bool,
    ) -> Result<(), NnError> {
        self.phi.record_forward(nn, prog, &t.phi, params, tangent)?;
        let (y, ty) = (t.phi.output(), t.phi.toutput());
        record_pool_forward(nn, prog, &t.rho.x, &t.rho.tx, &t.arg, y, tangent.then_some(ty), &t.mask, self.max_pool)?;
        self.rho.record_forward(nn, prog, &t.rho, params, tangent)
    }

    /// From `t.rho.doutput()` into `grads` (and `t.phi.dx` if `input_grad`).
    pub fn record_backward(
        &self,
        nn: &Nn,
        prog: &mut Program,
        t: &SetTape,
        params: &Tensor,
        grads: &Tensor,
        input_grad: bool,
    ) -> Result<(), NnError> {
        self.rho.record_backward(nn, prog, &t.rho, params, grads, true)?;
        record_pool_backward(nn, prog, t.phi.doutput(), &t.rho.dx, &t.arg, &t.mask, self.max_pool)?;
        self.phi.record_backward(nn, prog, &t.phi, params, grads, input_grad)
    }
}
