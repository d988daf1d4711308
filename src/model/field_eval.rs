//! How good the field is: on a scene set, the decoder's class accuracy and the ROC-AUC of
//! P(c >= 1) against the exact b(q, 0), for the reconstructed field (the EMA encoder over the
//! scene's own labelled queries: the space the field MeanFlow transports to) and for the
//! one-step predicted field (F_1 - u_F(F_1, 0, 1) from the planner, which sees no label), both
//! read by the same (EMA) decoder. Queries: the training pattern (skeletons, 2 supports
//! per mode, 9 poses each; `train.queries_per_step` of them per step, seeded by the scene index),
//! plus the expert's 9, all labelled by the GPU clearance kernel; the decoder is scored on every
//! one of them.

use super::error::ModelError;
use super::net::QUERY_FEATURES;
use super::obs::Observation;
use super::plan::{FieldDecoder, PlanOptions, Planning, pose_features};
use super::runtime::Model;
use super::tails::tails;
use crate::feasibility::NUM_CLASSES;
use crate::feasibility::constructor::{SUPPORTS_PER_MODE, construct, label_all};
use crate::feasibility::labeler::Labeler;
use crate::nn::Nn;
use crate::nn::tape::Compiled;
use crate::nn::tape::gpu::Mode;
use crate::scene::Sample;
use crate::scene::sample::{PLAN_STEPS, Pose};
use crate::util::Rng;

/// Salt of the evaluation's support draws.
const SALT: u64 = 0xf1e1d;

/// The field's scores (fractions, not percent).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FieldMetrics {
    pub queries: usize,
    /// Share of queries with c >= 1 (b(q, 0) = 1).
    pub feasible_share: f64,
    pub accuracy_reconstructed: f64,
    pub auc_reconstructed: f64,
    pub accuracy_predicted: f64,
    pub auc_predicted: f64,
}

impl std::fmt::Display for FieldMetrics {
    /// The table `eval --field` prints.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "Field on {} queries ({:.1} % with c >= 1): decoder accuracy / ROC-AUC of P(c >= 1) vs b(q, 0)",
            self.queries,
            100.0 * self.feasible_share
        )?;
        writeln!(f, "| field | accuracy | AUC |\n|---|---|---|")?;
        let (ar, ur) = (self.accuracy_reconstructed, self.auc_reconstructed);
        writeln!(f, "| reconstructed (encoder of the labelled queries) | {ar:.3} | {ur:.3} |")?;
        writeln!(f, "| predicted (one step from noise) | {:.3} | {:.3} |", self.accuracy_predicted, self.auc_predicted)
    }
}

/// ROC-AUC of scores against binary labels (Mann-Whitney, ties counted half); NaN without both
/// classes.
pub fn roc_auc(scores: &[f32], labels: &[bool]) -> f64 {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let (mut rank_sum, mut i) = (0.0, 0);
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            if labels[k] {
                rank_sum += avg;
            }
        }
        i = j + 1;
    }
    let pos = labels.iter().filter(|&&l| l).count() as f64;
    let neg = labels.len() as f64 - pos;
    if pos == 0.0 || neg == 0.0 {
        return f64::NAN;
    }
    (rank_sum - pos * (pos + 1.0) / 2.0) / (pos * neg)
}

pub fn evaluate(
    nn: &Nn,
    model: &Model,
    samples: &[Sample],
    seed: u64,
    rows: usize,
) -> Result<FieldMetrics, ModelError> {
    if !model.cfg().variant.has_field() {
        return Err(ModelError::NoField(model.cfg().variant.name()));
    }
    let rows = rows.min(samples.len()).max(1);
    let (k, d) = (model.gmm.k, model.planner.d());
    let qe = model.cfg().train.queries_per_step;
    let per = qe + crate::feasibility::constructor::POSES_PER_POSE;
    let (etape, eq, em, ef) = model.planner.encode_tape(rows * PLAN_STEPS, qe, crate::nn::Weights::Ema);
    let encoder = Compiled::compile(nn, &etape.finish()?, &model.store, Mode::Forward, &|_| false, 1)?;
    let decoder = FieldDecoder::new(nn, model, rows * PLAN_STEPS, per)?;
    let planning = Planning::new(nn, model, rows)?;
    let mut labeler = Labeler::gpu(&nn.ctx);
    let skeletons: Vec<[Pose; PLAN_STEPS]> = (0..k).map(|m| model.norm.poses(model.gmm.mean(m))).collect();
    let (mut p_rec, mut p_pred, mut labels) = (Vec::new(), Vec::new(), Vec::new());
    let (mut hit_rec, mut hit_pred) = (0usize, 0usize);
    for (c, chunk) in samples.chunks(rows).enumerate() {
        let first = c * rows;
        let queries: Vec<_> = chunk
            .iter()
            .enumerate()
            .map(|(j, s)| {
                let mut rng = Rng::stream(seed ^ SALT, (first + j) as u64);
                let supports: Vec<[Pose; PLAN_STEPS]> = (0..k)
                    .flat_map(|m| (0..SUPPORTS_PER_MODE).map(move |_| m))
                    .map(|m| model.norm.poses(&model.gmm.sample(m, &mut rng)))
                    .collect();
                let mut q = construct(&skeletons, &supports, &s.expert_plan());
                q.subsample(qe, &mut rng);
                q
            })
            .collect();
        let refs: Vec<&Sample> = chunk.iter().collect();
        let classes = label_all(&mut labeler, &refs, &queries)?;
        // Encoder inputs and the decoder's poses (padding rows repeat the last scene).
        let mut enc = vec![0f32; rows * PLAN_STEPS * qe * QUERY_FEATURES];
        let mut mask = vec![0f32; rows * PLAN_STEPS * qe];
        let mut poses: Vec<Pose> = Vec::with_capacity(rows * PLAN_STEPS * per);
        let mut truth: Vec<u8> = Vec::new();
        for r in 0..rows {
            let j = r.min(chunk.len() - 1);
            let (q, cls) = (&queries[j], &classes[j]);
            let mut at = 0;
            for (step, list) in q.encoder.iter().enumerate() {
                for (i, p) in list.iter().enumerate() {
                    let o = ((r * PLAN_STEPS + step) * qe + i) * QUERY_FEATURES;
                    enc[o..o + 4].copy_from_slice(&pose_features(p));
                    enc[o + 4 + cls[at + i] as usize] = 1.0;
                    mask[(r * PLAN_STEPS + step) * qe + i] = 1.0;
                }
                at += list.len();
            }
            let expert_at = at;
            for step in 0..PLAN_STEPS {
                let list = &q.encoder[step];
                let first_of_step: usize = q.encoder[..step].iter().map(Vec::len).sum();
                for i in 0..qe {
                    let i = i.min(list.len() - 1);
                    poses.push(list[i]);
                    truth.push(cls[first_of_step + i]);
                }
                for (i, p) in q.expert[step].iter().enumerate() {
                    poses.push(*p);
                    truth.push(cls[expert_at + step * 9 + i]);
                }
            }
        }
        encoder.write(nn, eq, &enc)?;
        encoder.write(nn, em, &mask)?;
        encoder.submit(nn, 0);
        let f_rec = encoder.read(nn, ef)?;
        let obs: Vec<Observation> = chunk.iter().map(|s| Observation::new(s, &model.cfg().obs)).collect();
        let scenes: Vec<(&Observation, u64)> = obs.iter().zip(first as u64..).collect();
        let cands = planning.run(nn, model, &scenes, PlanOptions { steps: 1, source_mean: false, seed })?;
        let mut f_pred = vec![0f32; rows * PLAN_STEPS * d];
        for r in 0..rows {
            let f = &cands[r.min(cands.len() - 1)].field;
            f_pred[r * PLAN_STEPS * d..(r + 1) * PLAN_STEPS * d].copy_from_slice(f);
        }
        let pr = decoder.probabilities(nn, &f_rec, &poses)?;
        let pp = decoder.probabilities(nn, &f_pred, &poses)?;
        let n = chunk.len() * PLAN_STEPS * per;
        for i in 0..n {
            let c = truth[i] as usize;
            let argmax = |p: &[f32; 5]| (0..NUM_CLASSES).fold(0, |b, j| if p[j] > p[b] { j } else { b });
            hit_rec += (argmax(&pr[i]) == c) as usize;
            hit_pred += (argmax(&pp[i]) == c) as usize;
            p_rec.push(tails(&pr[i])[0]);
            p_pred.push(tails(&pp[i])[0]);
            labels.push(c >= 1);
        }
    }
    let n = labels.len().max(1) as f64;
    Ok(FieldMetrics {
        queries: labels.len(),
        feasible_share: labels.iter().filter(|&&l| l).count() as f64 / n,
        accuracy_reconstructed: hit_rec as f64 / n,
        auc_reconstructed: roc_auc(&p_rec, &labels),
        accuracy_predicted: hit_pred as f64 / n,
        auc_predicted: roc_auc(&p_pred, &labels),
    })
}

#[cfg(test)]
mod tests {
    use super::roc_auc;

    #[test]
    fn auc_by_hand() {
        assert_eq!(roc_auc(&[0.1, 0.4, 0.35, 0.8], &[false, false, true, true]), 0.75);
        assert_eq!(roc_auc(&[0.5, 0.5], &[false, true]), 0.5);
        assert_eq!(roc_auc(&[0.9, 0.1], &[true, false]), 1.0);
        assert!(roc_auc(&[0.1], &[true]).is_nan());
    }
}
