//! The anchor-relative ranker (paper IV-D), host side: the outcome labels of candidates, the
//! pairwise weights and the component ranking loss of eq. (component_rank_loss) in f64 with its
//! gradient (the reference the tape's `Rank` loss is checked against), the weights that make
//! the tape's four losses L_rank = ½ [L_anchor + ⅓ (L_g + L_TTC + L_EP)], the outcome ranker's
//! network and its field features, and the selection rules (imitation anchor, ARR, oracle) that
//! `plan --select` chooses between.
//!
//! Shape letters: S candidate sets (scenes), K candidates per set. A batch of sets is row-major
//! by set: candidate m of set s is row s K + m.

use super::action::ACTION_DIM;
use crate::eval::PlanScore;
use crate::feasibility::NUM_CLASSES;
use crate::nn::{Activation, Mlp, MlpOptions, ParamLayout, Tape, Var, Weights};
use crate::scene::sample::PLAN_STEPS;
use crate::util::Rng;

/// What the outcome ranker predicts and the exact evaluator labels: the base safety gate
/// g = NC x DAC, TTC and EP. As labels they are exact values in [0, 1]; as predictions they are
/// ranking values γ (only their order within a set means anything).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    pub g: f64,
    pub ttc: f64,
    pub ep: f64,
}

impl Outcome {
    /// The labels of an exact score.
    pub fn exact(s: &PlanScore) -> Self {
        Self { g: s.nc * s.dac, ttc: s.ttc, ep: s.ep }
    }

    /// One row [γ^g, γ^TTC, γ^EP] of the outcome ranker's output.
    pub fn from_gamma(row: &[f32]) -> Self {
        assert_eq!(row.len(), OUTCOMES, "one ranker row has {OUTCOMES} values");
        Self { g: row[0] as f64, ttc: row[1] as f64, ep: row[2] as f64 }
    }

    pub fn get(&self, c: Component) -> f64 {
        match c {
            Component::Gate => self.g,
            Component::Ttc => self.ttc,
            Component::Ep => self.ep,
        }
    }
}

/// Values per candidate the outcome ranker predicts (its output columns, in `Component` order).
pub const OUTCOMES: usize = 3;

/// One component e of the outcome ranking loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Component {
    Gate,
    Ttc,
    Ep,
}

impl Component {
    pub const ALL: [Component; OUTCOMES] = [Component::Gate, Component::Ttc, Component::Ep];

    /// The loss's name on the tape (and in metrics.csv).
    pub fn loss_name(self) -> &'static str {
        match self {
            Component::Gate => "rank_g",
            Component::Ttc => "rank_ttc",
            Component::Ep => "rank_ep",
        }
    }

    /// The ranker output column holding γ^e.
    pub fn column(self) -> usize {
        self as usize
    }

    /// TTC and EP pairs are weighted by the pair's smaller g as well: pairs without shared
    /// safety support carry no TTC or progress supervision.
    pub fn gated(self) -> bool {
        self != Component::Gate
    }
}

/// w_ij^e: |s_i^e - s_j^e|, times min(g_i, g_j) for TTC and EP.
pub fn pair_weight(c: Component, a: &Outcome, b: &Outcome) -> f64 {
    let w = (a.get(c) - b.get(c)).abs();
    if c.gated() { w * a.g.min(b.g) } else { w }
}

fn softplus(u: f64) -> f64 {
    u.max(0.0) + (-u.abs()).exp().ln_1p()
}

fn sigmoid(u: f64) -> f64 {
    1.0 / (1.0 + (-u).exp())
}

/// L_e of one candidate set and its gradient dL_e / dγ^e: `gamma` [K] the predicted ranking
/// values of component e, `labels` [K] the exact outcomes. Zero (loss and gradient) when no
/// pair has a positive weight.
pub fn component_loss(c: Component, gamma: &[f64], labels: &[Outcome]) -> (f64, Vec<f64>) {
    let k = labels.len();
    assert_eq!(gamma.len(), k, "one ranking value per candidate");
    let mut dgamma = vec![0.0; k];
    // A positive weight implies s_i != s_j, so every kept pair has a sign.
    let pairs: Vec<(usize, usize, f64)> = (0..k)
        .flat_map(|i| (i + 1..k).map(move |j| (i, j)))
        .map(|(i, j)| (i, j, pair_weight(c, &labels[i], &labels[j])))
        .filter(|p| p.2 > 0.0)
        .collect();
    let wsum: f64 = pairs.iter().map(|p| p.2).sum();
    if wsum <= 0.0 {
        return (0.0, dgamma);
    }
    let mut loss = 0.0;
    for (i, j, w) in pairs {
        let sign = (labels[i].get(c) - labels[j].get(c)).signum();
        let u = -sign * (gamma[i] - gamma[j]);
        loss += w * softplus(u);
        let du = w * sigmoid(u) / wsum;
        dgamma[i] -= sign * du;
        dgamma[j] += sign * du;
    }
    (loss / wsum, dgamma)
}

/// The mean of `component_loss` over the S sets of a batch (`gamma`, `labels` [S K]) and its
/// gradient: the tape's `Rank` loss convention, where a set without a valid pair counts as 0.
pub fn batch_component_loss(c: Component, gamma: &[f64], labels: &[Outcome], k: usize) -> (f64, Vec<f64>) {
    assert!(k > 0 && labels.len().is_multiple_of(k) && gamma.len() == labels.len(), "S sets of K");
    let sets = labels.len() / k;
    let mut total = 0.0;
    let mut dgamma = Vec::with_capacity(gamma.len());
    for (g, l) in gamma.chunks(k).zip(labels.chunks(k)) {
        let (loss, d) = component_loss(c, g, l);
        total += loss / sets as f64;
        dgamma.extend(d.into_iter().map(|x| x / sets as f64));
    }
    (total, dgamma)
}

/// The weights of the tape's four selection losses: lambda_R L_rank = lambda_R / 2 L_anchor +
/// lambda_R / 6 (L_g + L_TTC + L_EP). For m0 / m1 (no outcome ranker) the anchor keeps lambda_R.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankWeights {
    pub anchor: f32,
    /// Each of L_g, L_TTC, L_EP.
    pub component: f32,
}

impl RankWeights {
    pub fn of(lambda_rank: f32) -> Self {
        Self { anchor: lambda_rank / 2.0, component: lambda_rank / 6.0 }
    }
}

/// The tape inputs of the three component losses for S sets of K: the exact g, TTC and EP, each
/// [S, K] (g is also the gate of the TTC and EP losses).
#[derive(Clone, Copy, Debug)]
pub struct RankInputs {
    pub g: Var,
    pub ttc: Var,
    pub ep: Var,
    pub sets: usize,
    pub k: usize,
}

impl RankInputs {
    pub fn new(t: &mut Tape, sets: usize, k: usize) -> Self {
        Self {
            g: t.input("rank labels g", sets, k, false),
            ttc: t.input("rank labels ttc", sets, k, false),
            ep: t.input("rank labels ep", sets, k, false),
            sets,
            k,
        }
    }

    /// Records L_g, L_TTC and L_EP (each weighted `weight`) on the ranker output `gamma`
    /// [S K, 3].
    pub fn record(&self, t: &mut Tape, gamma: Var, weight: f32) {
        for c in Component::ALL {
            let col = t.columns(gamma, c.column(), 1);
            let col = t.reshape(col, self.sets, self.k);
            let (s, gate) = match c {
                Component::Gate => (self.g, None),
                Component::Ttc => (self.ttc, Some(self.g)),
                Component::Ep => (self.ep, Some(self.g)),
            };
            t.rank_loss(c.loss_name(), col, s, gate, weight);
        }
    }

    /// Host values of (g, ttc, ep) from the labels [S K] of the batch.
    pub fn values(labels: &[Outcome]) -> [Vec<f32>; 3] {
        Component::ALL.map(|c| labels.iter().map(|o| o.get(c) as f32).collect())
    }
}

/// Field tails P(c >= k), k = 1..4, per pose (tails::tails of the decoder's class probabilities).
pub const FIELD_TAILS: usize = NUM_CLASSES - 1;
/// The field read at a candidate's 8 poses.
pub const FIELD_FEATURES: usize = PLAN_STEPS * FIELD_TAILS;

/// The outcome ranker's field input of one candidate from the decoder's class probabilities at
/// its 8 poses (`plan::FieldDecoder::probabilities`), pose by pose.
pub fn field_features(probabilities: &[[f32; NUM_CLASSES]]) -> [f32; FIELD_FEATURES] {
    assert_eq!(probabilities.len(), PLAN_STEPS, "one pose per plan step");
    let mut out = [0.0; FIELD_FEATURES];
    for (dst, p) in out.chunks_mut(FIELD_TAILS).zip(probabilities) {
        dst.copy_from_slice(&super::tails::tails(p));
    }
    out
}

/// The outcome ranker: (scene context X, candidate action, field features) -> [γ^g, γ^TTC,
/// γ^EP]. Without a field (`field` = false) it reads X and the candidate only.
#[derive(Clone, Debug)]
pub struct OutcomeRanker {
    pub mlp: Mlp,
    pub field: bool,
}

impl OutcomeRanker {
    pub fn new(
        layout: &mut ParamLayout,
        name: &str,
        context: usize,
        hidden: usize,
        field: bool,
        rng: &mut Rng,
    ) -> Self {
        let inp = context + ACTION_DIM + if field { FIELD_FEATURES } else { 0 };
        let mlp = Mlp::padded(layout, name, &[inp, hidden, hidden, OUTCOMES], MlpOptions::plain(Activation::Silu), rng);
        Self { mlp, field }
    }

    /// γ [S K, 3] of candidates `cand` [S K, 24] with the context repeated per candidate
    /// `x` [S K, context] and, for a field ranker, `tails` [S K, 32].
    pub fn forward(&self, t: &mut Tape, x: Var, cand: Var, tails: Option<Var>, w: Weights) -> Var {
        assert_eq!(tails.is_some(), self.field, "field features exactly when the ranker reads the field");
        let mut parts = vec![x, cand];
        parts.extend(tails);
        let inp = t.concat(&parts);
        self.mlp.forward(t, inp, w)
    }
}

/// ARR's pick for one set of candidates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArrChoice {
    /// The imitation anchor: the highest imitation score (the first on ties).
    pub anchor: usize,
    /// The selected candidate.
    pub choice: usize,
    /// Candidates that passed the filter (the anchor included).
    pub kept: usize,
}

/// The first index of the largest imitation score.
pub fn imitation_choice(imitation: &[f32]) -> usize {
    (0..imitation.len()).fold(0, |b, i| if imitation[i] > imitation[b] { i } else { b })
}

/// The ARR rule: anchor a = argmax imitation; keep the candidates whose predicted g and TTC are
/// both >= the anchor's; pick the highest predicted EP among them, ties by the imitation score,
/// then by index. The anchor always survives (it is kept by construction, so a NaN prediction
/// of the anchor cannot empty the set); a candidate with a NaN g, TTC or EP is never picked
/// over it.
pub fn arr_select(imitation: &[f32], predicted: &[Outcome]) -> ArrChoice {
    assert!(!imitation.is_empty() && imitation.len() == predicted.len(), "one prediction per candidate");
    let a = imitation_choice(imitation);
    let pa = predicted[a];
    let kept: Vec<usize> =
        (0..predicted.len()).filter(|&i| i == a || (predicted[i].g >= pa.g && predicted[i].ttc >= pa.ttc)).collect();
    let better = |i: usize, b: usize| {
        let (ei, eb) = (predicted[i].ep, predicted[b].ep);
        ei > eb || (ei == eb && imitation[i] > imitation[b])
    };
    let choice = kept.iter().fold(a, |b, &i| if better(i, b) { i } else { b });
    ArrChoice { anchor: a, choice, kept: kept.len() }
}

/// The oracle bound of a slate: the candidate with the best exact PDMS (the first on ties).
pub fn oracle_choice(pdms: &[f64]) -> usize {
    assert!(!pdms.is_empty(), "at least one candidate");
    (0..pdms.len()).fold(0, |b, i| if pdms[i] > pdms[b] { i } else { b })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::tape::cpu::{CpuTape, Feed};

    /// Hand-computed values are written to 7 digits; f64 arithmetic agrees far below that.
    const HAND: f64 = 1e-6;

    fn o(g: f64, ttc: f64, ep: f64) -> Outcome {
        Outcome { g, ttc, ep }
    }

    fn near(what: &str, got: f64, want: f64) {
        assert!((got - want).abs() <= HAND, "{what}: {got} vs {want}");
    }

    // softplus(0) = ln 2, softplus(1) = 1.3132617, softplus(-1) = 0.3132617;
    // sigmoid(1) = 0.7310586, sigmoid(-1) = 0.2689414.
    const LN2: f64 = std::f64::consts::LN_2;
    const SP1: f64 = 1.3132617;
    const SPM1: f64 = 0.3132617;
    const SIG1: f64 = 0.7310586;
    const SIGM1: f64 = 0.2689414;

    #[test]
    fn pair_weights_follow_the_gate() {
        let (a, b) = (o(1.0, 0.0, 0.9), o(0.5, 1.0, 0.4));
        near("g", pair_weight(Component::Gate, &a, &b), 0.5);
        near("ttc", pair_weight(Component::Ttc, &a, &b), 1.0 * 0.5);
        near("ep", pair_weight(Component::Ep, &a, &b), 0.5 * 0.5);
        // A collision (g = 0) removes the pair from TTC and EP but not from g.
        let c = o(0.0, 1.0, 1.0);
        assert_eq!(pair_weight(Component::Ttc, &a, &c), 0.0);
        assert_eq!(pair_weight(Component::Ep, &a, &c), 0.0);
        near("g with a collision", pair_weight(Component::Gate, &a, &c), 1.0);
    }

    #[test]
    fn component_losses_by_hand() {
        // Three candidates: g = (1, 0, 1), TTC = (1, 1, 0), EP = (0.8, 0.2, 0.4).
        let labels = [o(1.0, 1.0, 0.8), o(0.0, 1.0, 0.2), o(1.0, 0.0, 0.4)];
        // L_g, gamma = (1, 0, 0): pairs (0,1) w 1, s_0 > s_1, u = -(1 - 0) = -1; (0,2) w 0;
        // (1,2) w 1, s_1 < s_2, u = +(0 - 0) = 0. L = (sp(-1) + ln 2) / 2.
        let (l, d) = component_loss(Component::Gate, &[1.0, 0.0, 0.0], &labels);
        near("L_g", l, (SPM1 + LN2) / 2.0);
        // dL/dγ_0 = -w sigmoid(u) / W for the (0,1) pair and γ_1 gets +that; (1,2) wants
        // γ_2 > γ_1, so it adds w sigmoid(0) / W = 0.25 to dγ_1 and takes it from dγ_2.
        near("dL_g/dγ0", d[0], -SIGM1 / 2.0);
        near("dL_g/dγ1", d[1], SIGM1 / 2.0 + 0.25);
        near("dL_g/dγ2", d[2], -0.25);
        // L_TTC: only pair (0,2) has min g = 1 and a TTC difference (1 vs 0); w = 1.
        // gamma = (0, 5, 1): u = -(0 - 1) = 1, L = sp(1); pairs with candidate 1 weigh 0.
        let (l, d) = component_loss(Component::Ttc, &[0.0, 5.0, 1.0], &labels);
        near("L_TTC", l, SP1);
        near("dL_TTC/dγ0", d[0], -SIG1);
        assert_eq!(d[1], 0.0, "the collided candidate gets no TTC gradient");
        near("dL_TTC/dγ2", d[2], SIG1);
        // L_EP: only pair (0,2), w = |0.8 - 0.4| x 1 = 0.4 (normalised away): gamma = (2, 0, 1),
        // u = -(2 - 1) = -1.
        let (l, _) = component_loss(Component::Ep, &[2.0, 0.0, 1.0], &labels);
        near("L_EP", l, SPM1);
    }

    #[test]
    fn no_valid_pair_gives_zero_loss_and_gradient() {
        // Every candidate collides: g all 0, so L_g has no difference and TTC / EP no support.
        let labels = [o(0.0, 1.0, 0.9), o(0.0, 0.3, 0.1), o(0.0, 0.0, 0.5)];
        for c in Component::ALL {
            let (l, d) = component_loss(c, &[0.3, -1.0, 2.0], &labels);
            assert_eq!((l, d), (0.0, vec![0.0; 3]), "{c:?}");
        }
        // One safe candidate among collisions: L_g is active, TTC and EP are not.
        let labels = [o(1.0, 1.0, 0.9), o(0.0, 0.3, 0.1), o(0.0, 0.0, 0.5)];
        assert!(component_loss(Component::Gate, &[0.0; 3], &labels).0 > 0.0);
        assert_eq!(component_loss(Component::Ttc, &[0.0, 1.0, 2.0], &labels).0, 0.0);
        assert_eq!(component_loss(Component::Ep, &[0.0, 1.0, 2.0], &labels).0, 0.0);
    }

    #[test]
    fn component_loss_gradient_matches_central_differences() {
        let mut rng = Rng::new(91);
        let labels: Vec<Outcome> =
            (0..7).map(|_| o(rng.below(3) as f64 * 0.5, rng.below(4) as f64 / 3.0, rng.f64())).collect();
        let gamma: Vec<f64> = (0..7).map(|_| rng.normal()).collect();
        let h = 1e-6;
        for c in Component::ALL {
            let (_, d) = component_loss(c, &gamma, &labels);
            for k in 0..gamma.len() {
                let (mut a, mut b) = (gamma.clone(), gamma.clone());
                a[k] += h;
                b[k] -= h;
                let fd = (component_loss(c, &a, &labels).0 - component_loss(c, &b, &labels).0) / (2.0 * h);
                assert!((d[k] - fd).abs() <= 1e-7, "{c:?}[{k}]: {} vs {fd}", d[k]);
            }
        }
    }

    #[test]
    fn the_tape_losses_match_the_host_function() {
        // Two sets of 3: the hand-computed set above and a set with no valid pair at all.
        let (sets, k) = (2, 3);
        let labels = [
            o(1.0, 1.0, 0.8),
            o(0.0, 1.0, 0.2),
            o(1.0, 0.0, 0.4),
            o(0.0, 1.0, 0.9),
            o(0.0, 0.3, 0.1),
            o(0.0, 0.0, 0.5),
        ];
        let gamma: Vec<f64> =
            vec![1.0, 0.0, 5.0, 0.0, 2.0, 1.0, 0.3, -1.0, 2.0, 1.0, 0.5, 0.0, -0.5, 0.25, 1.5, 2.0, 1.0, 0.5];
        let mut t = Tape::new();
        let g = t.input_with_grad("gamma", sets * k, OUTCOMES, false);
        let inputs = RankInputs::new(&mut t, sets, k);
        let w = RankWeights::of(0.6);
        inputs.record(&mut t, g, w.component);
        let t = t.finish().unwrap();
        // The tape's labels are f32; the host function gets the same rounded numbers.
        let r32 = |x: f64| x as f32 as f64;
        let labels: Vec<Outcome> = labels.iter().map(|l| o(r32(l.g), r32(l.ttc), r32(l.ep))).collect();
        let mut feed = Feed::new();
        feed.set(g, gamma.clone());
        let [vg, vt, ve] = RankInputs::values(&labels);
        let wide = |v: Vec<f32>| v.into_iter().map(|x| x as f64).collect();
        feed.set(inputs.g, wide(vg)).set(inputs.ttc, wide(vt)).set(inputs.ep, wide(ve));
        let cpu = CpuTape::new(&t);
        let fwd = cpu.forward(&[], &[], &feed, None).unwrap();
        let grads = cpu.backward(&[], &[], &fwd, &|_| false);
        let mut dgamma = vec![0.0; gamma.len()];
        for (li, c) in Component::ALL.into_iter().enumerate() {
            let col: Vec<f64> = gamma.chunks(OUTCOMES).map(|r| r[c.column()]).collect();
            let (l, d) = batch_component_loss(c, &col, &labels, k);
            near(c.loss_name(), fwd.losses[li], l);
            assert_eq!(t.losses()[li].name, c.loss_name());
            for (r, dv) in d.iter().enumerate() {
                dgamma[r * OUTCOMES + c.column()] += w.component as f64 * dv;
            }
        }
        // The second set has no valid pair: its rows get no gradient from any component.
        assert!(grads.nodes[g.index()][k * OUTCOMES..].iter().all(|&x| x == 0.0));
        for (a, b) in grads.nodes[g.index()].iter().zip(&dgamma) {
            near("dγ", *a, *b);
        }
        near("λ/2 + 3 λ/6 = λ", (w.anchor + 3.0 * w.component) as f64, 0.6);
    }

    #[test]
    fn arr_keeps_the_anchor_and_filters_on_safety() {
        // Anchor 1 (imitation 2.0). Candidate 0: better EP but worse g -> out. Candidate 2:
        // better EP, worse TTC -> out. Candidate 3: no worse on g and TTC, better EP -> picked.
        let imitation = [1.0, 2.0, 0.5, -1.0];
        let p = [o(0.1, 0.9, 0.9), o(0.5, 0.5, 0.3), o(0.6, 0.4, 0.95), o(0.5, 0.6, 0.4)];
        assert_eq!(arr_select(&imitation, &p), ArrChoice { anchor: 1, choice: 3, kept: 2 });
        // Without candidate 3 the anchor survives alone, though others have a higher EP.
        assert_eq!(arr_select(&imitation[..3], &p[..3]), ArrChoice { anchor: 1, choice: 1, kept: 1 });
        // A NaN prediction for the anchor keeps it (and only it).
        let nan = [o(0.1, 0.9, 0.9), o(f64::NAN, 0.5, 0.3)];
        assert_eq!(arr_select(&[0.0, 1.0], &nan), ArrChoice { anchor: 1, choice: 1, kept: 1 });
    }

    #[test]
    fn arr_ties_go_to_the_imitation_score_then_the_index() {
        // Candidates 0, 2 and 3 tie on EP with the anchor's filter passed; 3 has the higher
        // imitation score of the two non-anchor ones, but the anchor (imitation 3.0) wins.
        let imitation = [0.0, 3.0, 1.0, 2.0];
        let p = [o(1.0, 1.0, 0.7), o(0.5, 0.5, 0.7), o(0.5, 0.5, 0.7), o(0.6, 0.6, 0.7)];
        assert_eq!(arr_select(&imitation, &p).choice, 1);
        // When the anchor's EP is lower, the EP tie between 0, 2 and 3 goes to 3 (imitation 2).
        let p2 = [o(1.0, 1.0, 0.7), o(0.5, 0.5, 0.1), o(0.5, 0.5, 0.7), o(0.6, 0.6, 0.7)];
        assert_eq!(arr_select(&imitation, &p2).choice, 3);
        // Equal EP and imitation: the lower index. Imitation ties pick the first as anchor.
        let p3 = [o(1.0, 1.0, 0.1), o(1.0, 1.0, 0.7), o(1.0, 1.0, 0.7)];
        assert_eq!(arr_select(&[5.0, 1.0, 1.0], &p3), ArrChoice { anchor: 0, choice: 1, kept: 3 });
        assert_eq!(arr_select(&[1.0, 1.0, 1.0], &p3).anchor, 0);
        assert_eq!(imitation_choice(&[1.0, 4.0, 4.0]), 1);
    }

    #[test]
    fn oracle_takes_the_first_best_pdms() {
        assert_eq!(oracle_choice(&[0.2, 0.9, 0.9, 0.1]), 1);
        assert_eq!(oracle_choice(&[0.0]), 0);
    }

    #[test]
    fn field_features_are_tails_pose_by_pose() {
        let mut p = [[0.0f32; NUM_CLASSES]; PLAN_STEPS];
        for (i, row) in p.iter_mut().enumerate() {
            row[i % NUM_CLASSES] = 1.0;
        }
        let f = field_features(&p);
        // Pose 2 is certainly class 2: P(c >= 1) = P(c >= 2) = 1, P(c >= 3) = P(c >= 4) = 0.
        assert_eq!(&f[2 * FIELD_TAILS..3 * FIELD_TAILS], &[1.0, 1.0, 0.0, 0.0]);
        assert_eq!(&f[..FIELD_TAILS], &[0.0; 4]);
    }

    #[test]
    fn exact_labels_multiply_nc_and_dac() {
        let s = PlanScore {
            nc: 0.5,
            dac: 1.0,
            ttc: 0.0,
            comfort: 1.0,
            ep: 0.7,
            pdms: 0.0,
            cis: 1.0,
            tis: 1.0,
            progress: 3.0,
        };
        assert_eq!(Outcome::exact(&s), o(0.5, 0.0, 0.7));
        assert_eq!(Outcome::from_gamma(&[1.0, 2.0, 3.0]), o(1.0, 2.0, 3.0));
    }
}
