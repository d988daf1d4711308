//! The set encoder through the tape: GPU against the f64 twin (values, tangents, gradients),
//! central differences and the adjoint identity <u, J v> = <J^T u, v> of the whole encoder
//! (mean and max pooling, an empty set included).

mod nn_common;

use feasibleflow::nn::check::Check;
use feasibleflow::nn::ref_cpu::to_f64;
use feasibleflow::nn::tape::cpu::Feed;
use feasibleflow::nn::{Activation, MlpOptions, ParamLayout, SetEncoder, Tape, Weights};
use feasibleflow::util::Rng;
use nn_common::*;

#[test]
fn gpu_set_encoder_matches_cpu_and_satisfies_adjoint_identity() {
    let nn = nn();
    let mut rng = Rng::new(41);
    let (sets, n, din) = (13, 6, 5);
    for max_pool in [false, true] {
        let mut layout = ParamLayout::new();
        let opts = MlpOptions::plain(Activation::Gelu);
        let enc = SetEncoder::new(&mut layout, "enc", &[din, 24, 20], &[20, 17, 3], opts, max_pool, &mut rng);
        let mut t = Tape::new();
        let x = t.input_with_grad("x", sets * n, din, true);
        let mask = t.input("mask", sets, n, false);
        let target = t.input("target", sets, 3, false);
        let y = enc.forward(&mut t, x, mask, Weights::Live);
        t.regression_loss("mse", y, target, false, 1.0);
        let t = t.finish().unwrap();
        let mut m: Vec<f64> = (0..sets * n).map(|_| rng.chance(0.7) as u8 as f64).collect();
        m[n..2 * n].fill(0.0);
        let mut feed = Feed::new();
        let r = |rng: &mut Rng, k| to_f64(&f32v(&randn(rng, k)));
        feed.set(x, r(&mut rng, sets * n * din)).set_tangent(x, r(&mut rng, sets * n * din));
        feed.set(mask, m).set(target, r(&mut rng, sets * 3));
        let p = to_f64(&layout.values);
        let check = Check { tape: &t, params: p.clone(), ema: p, feed, trainable: &|_| true };
        check.gpu(&nn, &layout, None).unwrap_or_else(|e| panic!("max={max_pool}: {e}"));
        check.native(&nn, &layout, None).unwrap_or_else(|e| panic!("max={max_pool}: {e}"));
        check.adjoint(y, &mut rng).unwrap_or_else(|e| panic!("max={max_pool}: {e}"));
        if !max_pool {
            // Max pooling has kinks where elements tie; the mean is smooth everywhere.
            check.tangents().unwrap();
            check.gradients(200, &mut rng).unwrap();
        }
    }
}
