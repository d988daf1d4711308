//! A DeepSets / PointNet set encoder on the tape: rho(pool_n phi(x[s, n])) with masked mean or
//! max pooling. Inputs x [S N, in] and mask [S, N] (1 keeps an element); output [S, out].

use super::tape::{Tape, Var, Weights};
use super::{Mlp, MlpOptions, ParamLayout};
use crate::util::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct SetEncoder {
    pub phi: Mlp,
    pub rho: Mlp,
    pub max_pool: bool,
}

impl SetEncoder {
    /// `phi_widths` maps an element to features; `rho_widths[0]` must equal its last width.
    pub fn new(
        layout: &mut ParamLayout,
        name: &str,
        phi_widths: &[usize],
        rho_widths: &[usize],
        opts: MlpOptions,
        max_pool: bool,
        rng: &mut Rng,
    ) -> Self {
        assert_eq!(phi_widths.last(), rho_widths.first(), "pooled width feeds rho");
        let phi = Mlp::with_options(layout, &format!("{name}.phi"), phi_widths, opts, rng);
        let rho = Mlp::with_options(layout, &format!("{name}.rho"), rho_widths, opts, rng);
        Self { phi, rho, max_pool }
    }

    pub fn out(&self) -> usize {
        self.rho.out()
    }

    /// Records the encoding of the sets x [S N, in] under mask [S, N].
    ///
    /// With mean pooling, phi's last (affine) layer is applied after the pooling, once per set
    /// instead of once per element: mean_n (h_n W + b) = (mean_n h_n) W + b is the same function
    /// (up to rounding) for N times fewer multiply-adds in that layer, forward, tangent and
    /// backward. (A set with no kept element then encodes as rho(b) rather than rho(0).)
    pub fn forward(&self, tape: &mut Tape, x: Var, mask: Var, weights: Weights) -> Var {
        if !self.max_pool && self.phi.last_layer_is_affine() {
            let last = self.phi.layers.len() - 1;
            let h = self.phi.forward_until(tape, x, weights, last);
            let pooled = tape.pool(h, mask, false);
            let z = self.phi.forward_from(tape, pooled, weights, last);
            return self.rho.forward(tape, z, weights);
        }
        let h = self.phi.forward(tape, x, weights);
        let pooled = tape.pool(h, mask, self.max_pool);
        self.rho.forward(tape, pooled, weights)
    }
}
