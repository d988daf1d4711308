//! The anchor-relative ranker's outcome branch on the tape: a small outcome ranker feeding the
//! three component ranking losses, whole-network (central differences, GPU against the f64
//! twin), and the tape's losses against the host reference model::arr::batch_component_loss
//! on odd sizes with a set that has no valid pair.

mod nn_common;

use feasibleflow::model::action::ACTION_DIM;
use feasibleflow::model::arr::{
    Component, FIELD_FEATURES, OUTCOMES, Outcome, OutcomeRanker, RankInputs, RankWeights, batch_component_loss,
};
use feasibleflow::nn::check::Check;
use feasibleflow::nn::ref_cpu::to_f64;
use feasibleflow::nn::tape::cpu::{CpuTape, Feed};
use feasibleflow::nn::{ParamLayout, Tape, Weights};
use feasibleflow::util::Rng;
use nn_common::*;

/// Loss values of the twin against the host reference: the same f64 formula, summed in another
/// order.
const REFERENCE_TOL: f64 = 1e-12;

#[test]
fn outcome_ranker_losses_match_the_host_reference_differences_and_gpu() {
    let (sets, k, ctx) = (5, 7, 6);
    let rows = sets * k;
    let mut rng = Rng::new(95);
    let mut layout = ParamLayout::new();
    let ranker = OutcomeRanker::new(&mut layout, "ranker.outcome", ctx, 11, true, &mut rng);
    for v in layout.values.iter_mut() {
        if *v == 0.0 {
            *v += rng.normal_f32() * 0.1;
        }
    }
    let mut t = Tape::new();
    let x = t.input("context", rows, ctx, false);
    let cand = t.input("candidates", rows, ACTION_DIM, false);
    let tails = t.input("tails", rows, FIELD_FEATURES, false);
    let inputs = RankInputs::new(&mut t, sets, k);
    let gamma = ranker.forward(&mut t, x, cand, Some(tails), Weights::Live);
    let w = RankWeights::of(1.0);
    inputs.record(&mut t, gamma, w.component);
    let t = t.finish().unwrap();
    // Labels on a coarse grid (ties, collisions); set 3 collides everywhere: no valid pair.
    let labels: Vec<Outcome> = (0..rows)
        .map(|i| {
            let g = if i / k == 3 { 0.0 } else { rng.below(3) as f64 * 0.5 };
            Outcome { g, ttc: rng.below(3) as f64 * 0.5, ep: (rng.below(8) as f64 / 8.0) }
        })
        .collect();
    let mut feed = Feed::new();
    feed.set(x, to_f64(&f32v(&randn(&mut rng, rows * ctx))));
    feed.set(cand, to_f64(&f32v(&randn(&mut rng, rows * ACTION_DIM))));
    feed.set(tails, (0..rows * FIELD_FEATURES).map(|_| rng.f64() as f32 as f64).collect());
    let [g, ttc, ep] = RankInputs::values(&labels);
    feed.set(inputs.g, to_f64(&g)).set(inputs.ttc, to_f64(&ttc)).set(inputs.ep, to_f64(&ep));
    let p = to_f64(&layout.values);
    let check = Check { tape: &t, params: p.clone(), ema: p.clone(), feed: feed.clone(), trainable: &|_| true };
    assert_eq!(check.gradients(120, &mut rng).unwrap(), 120);
    let worst = check.gpu(&nn(), &layout, None).unwrap();
    let worst_native = check.native(&nn(), &layout, None).unwrap();
    assert!(worst_native > 0.0, "the native executor and the twin differ by rounding, not by nothing");
    assert!(worst > 0.0);

    let fwd = CpuTape::new(&t).forward(&p, &p, &feed, None).unwrap();
    let out = fwd.value(gamma);
    for (li, c) in Component::ALL.into_iter().enumerate() {
        let col: Vec<f64> = out.chunks(OUTCOMES).map(|r| r[c.column()]).collect();
        let (want, _) = batch_component_loss(c, &col, &labels, k);
        assert!(want > 0.0, "{c:?}: some set has a valid pair");
        assert!((fwd.losses[li] - want).abs() <= REFERENCE_TOL, "{c:?}: {} vs {want}", fwd.losses[li]);
        // Set 3 alone: no valid pair, zero loss.
        let (alone, d) = batch_component_loss(c, &col[3 * k..4 * k], &labels[3 * k..4 * k], k);
        assert_eq!(alone, 0.0);
        assert!(d.iter().all(|&x| x == 0.0));
    }
}
