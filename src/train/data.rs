//! What training reads: every sample's observation, expert action and nearest mode (built once),
//! and the per-epoch caches: the field queries (skeletons, freshly drawn supports, the expert's
//! poses; labelled by the GPU labeler) and the candidates the imitation ranker learns to rank
//! (one-step generations of the current model, labelled by their ADE to the expert).

use super::error::TrainError;
use crate::eval::slate::score_slates;
use crate::feasibility::constructor::{FieldQueries, POSES_PER_POSE, SUPPORTS_PER_MODE, construct};
use crate::feasibility::labeler::Labeler;
use crate::geometry::Region;
use crate::gpu::GpuError;
use crate::model::action::{ACTION_DIM, ActionNorm, ade, raw_action};
use crate::model::arr::{FIELD_FEATURES, Outcome};
use crate::model::config::Config;
use crate::model::gmm::Gmm;
use crate::model::net::{POSE_FEATURES, QUERY_FEATURES};
use crate::model::obs::Observation;
use crate::model::plan::{Candidates, OutcomePredictor, PlanOptions, Planning, pose_features};
use crate::model::runtime::Model;
use crate::nn::Nn;
use crate::scene::Sample;
use crate::scene::sample::{PLAN_STEPS, Pose};
use crate::util::Rng;

/// Salts of the per-purpose random streams (each stream is `Rng::stream(seed ^ salt, index)`).
pub mod salt {
    pub const SUPPORTS: u64 = 0x5_0000;
    pub const QUERY_SUBSET: u64 = 0x5_1000;
    pub const CANDIDATES: u64 = 0x5_2000;
    pub const ORDER: u64 = 0x5_3000;
    pub const STEP: u64 = 0x5_4000;
    pub const VALIDATION: u64 = 0x5_5000;
    pub const DECODER_SUBSET: u64 = 0x5_6000;
}

/// One training sample, prepared once.
pub struct Item {
    pub obs: Observation,
    pub expert: [Pose; PLAN_STEPS],
    /// The expert's normalized action.
    pub action: [f64; ACTION_DIM],
    /// The mixture component nearest the expert.
    pub mode: usize,
    pub region: Region,
}

/// The action normalisation and mixture of a training set.
pub fn fit_source(samples: &[Sample], cfg: &Config) -> Result<(ActionNorm, Gmm), TrainError> {
    let raw: Vec<[f64; ACTION_DIM]> = samples.iter().map(|s| raw_action(&s.expert_plan())).collect();
    if raw.iter().flatten().any(|v| !v.is_finite()) {
        return Err(TrainError::ExpertNotFinite);
    }
    let norm = ActionNorm::fit(&raw);
    let data: Vec<Vec<f64>> = raw.iter().map(|a| norm.normalize(a).to_vec()).collect();
    let gmm = Gmm::fit(&data, cfg.model.modes, cfg.seed)?;
    Ok((norm, gmm))
}

pub fn prepare(samples: &[Sample], cfg: &Config, norm: &ActionNorm, gmm: &Gmm) -> Vec<Item> {
    samples
        .iter()
        .map(|s| {
            let expert = s.expert_plan();
            let action = norm.action(&expert);
            Item {
                obs: Observation::new(s, &cfg.obs),
                expert,
                action,
                mode: gmm.nearest(&action),
                region: Region::new(&s.map.drivable),
            }
        })
        .collect()
}

/// One sample's labelled queries for an epoch, as tape inputs.
#[derive(Clone, Debug, Default)]
pub struct QueryCache {
    /// [8 Qe, 9]: phi(q) and the one-hot class.
    pub encoder: Vec<f32>,
    /// [8, Qe]
    pub encoder_mask: Vec<f32>,
    /// [8 Qd, 4] and [8 Qd] classes (encoder poses of the step, then the expert's 9).
    pub decoder: Vec<f32>,
    pub decoder_labels: Vec<f32>,
}

/// The epoch's queries of every sample, labelled on the GPU: skeletons (the mixture's means),
/// 2 supports per mode drawn for the epoch, the expert's poses (decoder only), `qe` encoder
/// queries kept per step.
pub fn epoch_queries(
    labeler: &mut Labeler<'_>,
    samples: &[&Sample],
    items: &[&Item],
    indices: &[u64],
    norm: &ActionNorm,
    gmm: &Gmm,
    cfg: &Config,
    epoch: u64,
) -> Result<Vec<QueryCache>, GpuError> {
    let qe = cfg.train.queries_per_step;
    let skeletons: Vec<[Pose; PLAN_STEPS]> = (0..gmm.k).map(|m| norm.poses(gmm.mean(m))).collect();
    let queries: Vec<FieldQueries> = items
        .iter()
        .zip(indices)
        .map(|(item, &index)| {
            let mut rng = Rng::stream(cfg.seed ^ salt::SUPPORTS ^ (epoch << 24), index);
            let supports: Vec<[Pose; PLAN_STEPS]> = (0..gmm.k)
                .flat_map(|m| (0..SUPPORTS_PER_MODE).map(move |_| m))
                .map(|m| norm.poses(&gmm.sample(m, &mut rng)))
                .collect();
            let mut q = construct(&skeletons, &supports, &item.expert);
            q.subsample(qe, &mut Rng::stream(cfg.seed ^ salt::QUERY_SUBSET ^ (epoch << 24), index));
            q
        })
        .collect();
    let classes = crate::feasibility::constructor::label_all(labeler, samples, &queries)?;
    Ok(queries
        .iter()
        .zip(&classes)
        .zip(indices)
        .map(|((q, c), &index)| {
            // The encoder queries the decoder also reconstructs: a seeded draw per sample and step.
            let mut rng = Rng::stream(cfg.seed ^ salt::DECODER_SUBSET ^ (epoch << 24), index);
            let picks: Vec<Vec<usize>> = q
                .encoder
                .iter()
                .map(|step| draw(step.len().min(qe), cfg.train.decoder_subset().min(step.len()), &mut rng))
                .collect();
            cache(q, c, qe, &picks, cfg.train.decoder_per_step())
        })
        .collect())
}

/// `k` of `0..n`, drawn without replacement, in increasing order.
fn draw(n: usize, k: usize, rng: &mut Rng) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    for i in 0..k {
        let j = i + rng.below(n - i);
        idx.swap(i, j);
    }
    let mut keep = idx[..k].to_vec();
    keep.sort_unstable();
    keep
}

fn cache(q: &FieldQueries, classes: &[u8], qe: usize, picks: &[Vec<usize>], qd: usize) -> QueryCache {
    let mut out = QueryCache {
        encoder: vec![0.0; PLAN_STEPS * qe * QUERY_FEATURES],
        encoder_mask: vec![0.0; PLAN_STEPS * qe],
        decoder: vec![0.0; PLAN_STEPS * qd * POSE_FEATURES],
        decoder_labels: vec![0.0; PLAN_STEPS * qd],
    };
    // label_queries order: encoder poses step by step, then the expert's 9 per step.
    let mut at = 0;
    let mut enc_classes: Vec<Vec<u8>> = Vec::new();
    for step in &q.encoder {
        enc_classes.push(classes[at..at + step.len()].to_vec());
        at += step.len();
    }
    for (k, (poses, cls)) in q.encoder.iter().zip(&enc_classes).enumerate() {
        for (j, (p, &c)) in poses.iter().zip(cls).enumerate().take(qe) {
            let o = (k * qe + j) * QUERY_FEATURES;
            out.encoder[o..o + POSE_FEATURES].copy_from_slice(&pose_features(p));
            out.encoder[o + POSE_FEATURES + c as usize] = 1.0;
            out.encoder_mask[k * qe + j] = 1.0;
        }
        for (slot, &j) in picks[k].iter().enumerate() {
            let d = k * qd + slot;
            out.decoder[d * POSE_FEATURES..(d + 1) * POSE_FEATURES].copy_from_slice(&pose_features(&poses[j]));
            out.decoder_labels[d] = cls[j] as f32;
        }
    }
    let first_expert = qd - POSES_PER_POSE;
    for (k, poses) in q.expert.iter().enumerate() {
        for (j, p) in poses.iter().enumerate() {
            let d = k * qd + first_expert + j;
            out.decoder[d * POSE_FEATURES..(d + 1) * POSE_FEATURES].copy_from_slice(&pose_features(p));
            out.decoder_labels[d] = classes[at] as f32;
            at += 1;
        }
    }
    debug_assert_eq!(at, classes.len());
    out
}

/// The candidates the rankers train on this epoch: the index of the one nearest the expert
/// (min ADE, the imitation ranker's label) and, for the outcome ranker (m2), the field read at
/// each candidate's poses and the exact evaluator's outcome of each.
#[derive(Clone, Debug)]
pub struct CandidateCache {
    pub actions: Vec<[f64; ACTION_DIM]>,
    pub best: usize,
    pub plans: Vec<[Pose; PLAN_STEPS]>,
    /// [K] field features (empty without the outcome ranker).
    pub tails: Vec<[f32; FIELD_FEATURES]>,
    /// [K] exact outcomes (empty without the outcome ranker).
    pub outcomes: Vec<Outcome>,
}

/// One-step candidates of the current model for every item, `rows` scenes per batch; with
/// `outcomes` (m2) also their field features and exact outcomes (every candidate of every
/// sample scored by the PDM evaluator on the host threads).
pub fn epoch_candidates(
    nn: &Nn,
    model: &Model,
    planning: &Planning,
    outcomes: Option<&OutcomePredictor>,
    samples: &[&Sample],
    items: &[&Item],
    indices: &[u64],
    seed: u64,
) -> Result<Vec<CandidateCache>, TrainError> {
    let mut out = Vec::with_capacity(items.len());
    let opts = PlanOptions { steps: 1, source_mean: false, seed };
    for (chunk, idx) in items.chunks(planning.rows()).zip(indices.chunks(planning.rows())) {
        let scenes: Vec<(&Observation, u64)> = chunk.iter().zip(idx).map(|(it, &i)| (&it.obs, i)).collect();
        let cands: Vec<Candidates> = planning.run(nn, model, &scenes, opts)?;
        let tails = match outcomes {
            Some(o) => o.tails(nn, model, &cands)?,
            None => Vec::new(),
        };
        let mut tails = tails.into_iter();
        for (c, it) in cands.into_iter().zip(chunk) {
            let best = (0..c.plans.len())
                .min_by(|&a, &b| ade(&c.plans[a], &it.expert).total_cmp(&ade(&c.plans[b], &it.expert)))
                .unwrap_or(0);
            let tails = tails.next().unwrap_or_default();
            out.push(CandidateCache { actions: c.actions, best, plans: c.plans, tails, outcomes: Vec::new() });
        }
    }
    if outcomes.is_some() {
        let exact = score_slates(samples, 0, |i| out[i].plans.clone())?;
        for (c, s) in out.iter_mut().zip(exact) {
            c.outcomes = s.iter().map(Outcome::exact).collect();
        }
    }
    Ok(out)
}
