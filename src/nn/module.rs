//! Modules: a fused linear layer and an MLP of them (a residual MLP when hidden layers are
//! `y = x + act(x W + b)`). Forward runs with or without tangents; backward goes through the
//! activations saved in an [`MlpTape`]. CPU reference: nn::ref_cpu::{mlp_forward, mlp_backward}.

use super::ops::linear::{BackwardIn, ForwardOut, record_linear_backward, record_linear_forward};
use super::{Activation, Nn, NnError, ParamId, ParamLayout, Program, Tensor};
use crate::util::Rng;

/// y = act(x W + b) (+ x if residual); W [inp, out], b [out] in the parameter store.
#[derive(Clone, Debug)]
pub struct LinearLayer {
    pub inp: usize,
    pub out: usize,
    pub act: Activation,
    pub residual: bool,
    pub w: ParamId,
    pub b: ParamId,
}

impl LinearLayer {
    /// Adds `name.weight` ~ N(0, gain^2 / inp) and a zero `name.bias`.
    pub fn new(
        layout: &mut ParamLayout,
        name: &str,
        inp: usize,
        out: usize,
        act: Activation,
        residual: bool,
        gain: f64,
        rng: &mut Rng,
    ) -> Self {
        assert!(!residual || inp == out, "a residual layer keeps its width");
        let w = layout.add_normal(&format!("{name}.weight"), &[inp, out], gain / (inp as f64).sqrt(), rng);
        let b = layout.add(&format!("{name}.bias"), &[out], vec![0.0; out]);
        Self { inp, out, act, residual, w, b }
    }
}

/// Linear layers `widths[0] -> ... -> widths[L]`; hidden layers use `act`, the last is linear.
#[derive(Clone, Debug)]
pub struct Mlp {
    pub layers: Vec<LinearLayer>,
}

impl Mlp {
    /// `residual` makes every hidden layer whose input and output widths agree a residual one.
    pub fn new(
        layout: &mut ParamLayout,
        name: &str,
        widths: &[usize],
        act: Activation,
        residual: bool,
        rng: &mut Rng,
    ) -> Self {
        assert!(widths.len() >= 2, "an MLP has at least one layer");
        let last = widths.len() - 2;
        let layers = (0..=last)
            .map(|l| {
                let (i, o) = (widths[l], widths[l + 1]);
                let (a, res) = if l == last { (Activation::Identity, false) } else { (act, residual && i == o) };
                // Residual branches start small so the stack begins near the identity.
                let gain = if res { 0.5 } else { 1.0 };
                LinearLayer::new(layout, &format!("{name}.{l}"), i, o, a, res, gain, rng)
            })
            .collect();
        Self { layers }
    }

    pub fn inp(&self) -> usize {
        self.layers[0].inp
    }

    pub fn out(&self) -> usize {
        self.layers.last().expect("at least one layer").out
    }

    /// Multiply-adds per row of one forward (no tangent).
    pub fn macs_per_row(&self) -> usize {
        self.layers.iter().map(|l| l.inp * l.out).sum()
    }

    /// Device buffers for a batch of `rows`.
    pub fn tape(&self, nn: &Nn, rows: usize) -> MlpTape {
        let ctx = &nn.ctx;
        let t = |label: &str, c| Tensor::zeros(ctx, label, rows, c);
        MlpTape {
            rows,
            x: t("mlp.x", self.inp()),
            tx: t("mlp.tx", self.inp()),
            dx: t("mlp.dx", self.inp()),
            ys: self.layers.iter().map(|l| t("mlp.y", l.out)).collect(),
            zs: self.layers.iter().map(|l| t("mlp.z", l.out)).collect(),
            tys: self.layers.iter().map(|l| t("mlp.ty", l.out)).collect(),
            dys: self.layers.iter().map(|l| t("mlp.dy", l.out)).collect(),
            dzs: self.layers.iter().map(|l| t("mlp.dz", l.out)).collect(),
        }
    }

    /// Records the forward from `tape.x` (and `tape.tx` if `tangent`) to `tape.output()`.
    pub fn record_forward(
        &self,
        nn: &Nn,
        prog: &mut Program,
        tape: &MlpTape,
        params: &Tensor,
        tangent: bool,
    ) -> Result<(), NnError> {
        for (l, layer) in self.layers.iter().enumerate() {
            let (x, tx) = if l == 0 { (&tape.x, &tape.tx) } else { (&tape.ys[l - 1], &tape.tys[l - 1]) };
            let out = ForwardOut { y: &tape.ys[l], z: &tape.zs[l], ty: &tape.tys[l] };
            record_linear_forward(nn, prog, out, x, tangent.then_some(tx), params, layer)?;
        }
        Ok(())
    }

    /// Records the backward from `tape.doutput()` (filled by a loss), accumulating into `grads`;
    /// `input_grad` also fills `tape.dx`.
    pub fn record_backward(
        &self,
        nn: &Nn,
        prog: &mut Program,
        tape: &MlpTape,
        params: &Tensor,
        grads: &Tensor,
        input_grad: bool,
    ) -> Result<(), NnError> {
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let x = if l == 0 { &tape.x } else { &tape.ys[l - 1] };
            let dx = if l == 0 { input_grad.then_some(&tape.dx) } else { Some(&tape.dys[l - 1]) };
            let inp = BackwardIn { dy: &tape.dys[l], x, z: &tape.zs[l] };
            record_linear_backward(nn, prog, dx, grads, &tape.dzs[l], inp, params, layer)?;
        }
        Ok(())
    }
}

/// Saved activations, tangents and gradients of one MLP batch.
pub struct MlpTape {
    pub rows: usize,
    pub x: Tensor,
    pub tx: Tensor,
    pub dx: Tensor,
    pub ys: Vec<Tensor>,
    pub zs: Vec<Tensor>,
    pub tys: Vec<Tensor>,
    pub dys: Vec<Tensor>,
    pub dzs: Vec<Tensor>,
}

impl MlpTape {
    pub fn output(&self) -> &Tensor {
        self.ys.last().expect("at least one layer")
    }

    pub fn toutput(&self) -> &Tensor {
        self.tys.last().expect("at least one layer")
    }

    /// The gradient with respect to the output, written by the loss.
    pub fn doutput(&self) -> &Tensor {
        self.dys.last().expect("at least one layer")
    }
}
