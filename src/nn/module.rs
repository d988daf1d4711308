//! Modules written against the tape: an MLP of fused linear layers (nn::ops::linear), with optional
//! pre-LayerNorm residual blocks. A module holds only its parameter ids; `forward` records its
//! ops on a [`Tape`] (values, tangents and, through the tape, backward and the CPU twin).

pub use super::ops::linear::LinearLayer;
use super::ops::norm::LayerNorm;
use super::tape::{Tape, Var, Weights};
use super::{Activation, ParamLayout};
use crate::util::Rng;

/// How an MLP's hidden layers are built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MlpOptions {
    pub act: Activation,
    /// Hidden layers whose input and output widths agree add their input (y = x + f(x)).
    pub residual: bool,
    /// Every layer after the first normalises its input (pre-norm): y = x + act(LN(x) W + b).
    pub layernorm: bool,
}

impl MlpOptions {
    pub fn plain(act: Activation) -> Self {
        Self { act, residual: false, layernorm: false }
    }
}

/// Linear layers `widths[0] -> ... -> widths[L]`; hidden layers use `act`, the last is linear.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    pub layers: Vec<LinearLayer>,
    /// `norms[l]` normalises the input of layer l.
    pub norms: Vec<Option<LayerNorm>>,
    /// Layer l adds its input (as a separate op after a LayerNorm, fused otherwise).
    pub skip: Vec<bool>,
    /// Zero columns appended to the input, and the output columns kept (`Mlp::padded`).
    pub in_pad: usize,
    pub out_keep: usize,
}

impl Mlp {
    /// A plain (or fused-residual) MLP without LayerNorm.
    pub fn new(
        layout: &mut ParamLayout,
        name: &str,
        widths: &[usize],
        act: Activation,
        residual: bool,
        rng: &mut Rng,
    ) -> Self {
        Self::with_options(layout, name, widths, MlpOptions { act, residual, layernorm: false }, rng)
    }

    pub fn with_options(
        layout: &mut ParamLayout,
        name: &str,
        widths: &[usize],
        opts: MlpOptions,
        rng: &mut Rng,
    ) -> Self {
        assert!(widths.len() >= 2, "an MLP has at least one layer");
        let last = widths.len() - 2;
        let (mut layers, mut norms, mut skip) = (Vec::new(), Vec::new(), Vec::new());
        for l in 0..=last {
            let (i, o) = (widths[l], widths[l + 1]);
            let a = if l == last { Activation::Identity } else { opts.act };
            let res = l != last && opts.residual && i == o;
            let norm = (opts.layernorm && l > 0).then(|| LayerNorm::new(layout, &format!("{name}.{l}.norm"), i));
            // Residual branches start small so the stack begins near the identity.
            let gain = if res { 0.5 } else { 1.0 };
            let fused = res && norm.is_none();
            layers.push(LinearLayer::new(layout, &format!("{name}.{l}"), i, o, a, fused, gain, rng));
            norms.push(norm);
            skip.push(res);
        }
        let out_keep = layers.last().map_or(0, |l: &LinearLayer| l.out);
        Self { layers, norms, skip, in_pad: 0, out_keep }
    }

    /// `with_options` with the first and last widths rounded up to multiples of 4, so every
    /// layer takes the vec4 kernels: the input gets zero columns, the extra outputs are
    /// dropped (their weights stay at their initial values: no gradient reaches them).
    pub fn padded(layout: &mut ParamLayout, name: &str, widths: &[usize], opts: MlpOptions, rng: &mut Rng) -> Self {
        let mut w = widths.to_vec();
        let n = w.len();
        w[0] = w[0].next_multiple_of(4);
        w[n - 1] = w[n - 1].next_multiple_of(4);
        let mut m = Self::with_options(layout, name, &w, opts, rng);
        m.in_pad = w[0] - widths[0];
        m.out_keep = widths[n - 1];
        m
    }

    /// The input width the caller gives (before padding).
    pub fn inp(&self) -> usize {
        self.layers[0].inp - self.in_pad
    }

    /// The output width the caller gets.
    pub fn out(&self) -> usize {
        self.out_keep
    }

    /// Multiply-adds per row of one forward (no tangent).
    pub fn macs_per_row(&self) -> usize {
        self.layers.iter().map(|l| l.inp * l.out).sum()
    }

    /// Records the forward of x [B, inp] -> [B, out].
    pub fn forward(&self, tape: &mut Tape, x: Var, weights: Weights) -> Var {
        let h = self.forward_until(tape, x, weights, self.layers.len());
        self.forward_from(tape, h, weights, self.layers.len())
    }

    /// Layers `0 .. end` of x [B, inp] (the input padded as `forward` does): the hidden
    /// features `forward_from(.., end)` continues from.
    pub fn forward_until(&self, tape: &mut Tape, x: Var, weights: Weights, end: usize) -> Var {
        let h = if self.in_pad > 0 { tape.pad_columns(x, 4) } else { x };
        self.layers_between(tape, h, weights, 0..end)
    }

    /// Layers `start ..` of hidden features h (the output of layer `start - 1`), then the kept
    /// output columns.
    pub fn forward_from(&self, tape: &mut Tape, h: Var, weights: Weights, start: usize) -> Var {
        let h = self.layers_between(tape, h, weights, start..self.layers.len());
        let full = self.layers.last().map_or(0, |l| l.out);
        if self.out_keep < full { tape.columns(h, 0, self.out_keep) } else { h }
    }

    fn layers_between(&self, tape: &mut Tape, mut h: Var, weights: Weights, range: std::ops::Range<usize>) -> Var {
        for l in range {
            let (layer, norm, skip) = (&self.layers[l], &self.norms[l], self.skip[l]);
            let inp = h;
            h = match norm {
                Some(ln) => {
                    let n = tape.layernorm(h, ln, weights, "mlp.norm");
                    let y = tape.linear(n, layer, weights, "mlp.linear");
                    if skip { tape.add(inp, y) } else { y }
                }
                None => tape.linear(h, layer, weights, "mlp.linear"),
            };
        }
        h
    }

    /// Whether the last layer is affine (no activation, residual or norm), so that it commutes
    /// with a mean over rows: mean_n (h_n W + b) = (mean_n h_n) W + b.
    pub fn last_layer_is_affine(&self) -> bool {
        let l = self.layers.len() - 1;
        let last = &self.layers[l];
        last.act == Activation::Identity && !last.residual && self.norms[l].is_none() && !self.skip[l]
    }
}
