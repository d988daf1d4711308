//! The query constructor of the paper's section IV-B: around behaviour skeletons (the mixture's
//! mode means) and support trajectories drawn per mode, at each of the 8 plan steps of every
//! trajectory, the 9 poses of `queries::around` (the pose; lateral ±0.5, ±1.0 m; longitudinal
//! ±0.5 m; heading ±5°). These form the encoder's set. The same 9 poses around the expert go to
//! the decoder only, never into the encoder's set. Trajectories come in as poses: this module
//! knows nothing of the model that proposes them.
//!
//! `subsample` bounds the encoder queries per step for small machines (a uniform draw without
//! replacement, seeded).

use super::Query;
use super::queries::around;
use crate::scene::sample::{PLAN_STEPS, Pose};
use crate::util::Rng;

/// Poses around each trajectory pose.
pub const POSES_PER_POSE: usize = 9;
/// Support trajectories drawn per mode.
pub const SUPPORTS_PER_MODE: usize = 2;

/// Encoder queries per step with `modes` behaviour modes (skeleton + supports, 9 poses each).
pub const fn queries_per_step(modes: usize) -> usize {
    modes * (1 + SUPPORTS_PER_MODE) * POSES_PER_POSE
}

/// The paper's count: 8 modes, 216 queries per step.
pub const QUERIES_PER_STEP: usize = queries_per_step(8);

/// One sample's queries: per plan step (1..=8), the encoder's poses and the expert's 9.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldQueries {
    /// [8][n] encoder poses (skeletons, then supports; 9 per trajectory pose).
    pub encoder: Vec<Vec<Pose>>,
    /// [8][9] decoder-only poses around the expert.
    pub expert: Vec<[Pose; POSES_PER_POSE]>,
}

/// The queries of `skeletons` and `supports` (any number of each) and of the expert plan.
pub fn construct(
    skeletons: &[[Pose; PLAN_STEPS]],
    supports: &[[Pose; PLAN_STEPS]],
    expert: &[Pose; PLAN_STEPS],
) -> FieldQueries {
    let encoder =
        (0..PLAN_STEPS).map(|k| skeletons.iter().chain(supports).flat_map(|tr| around(tr[k])).collect()).collect();
    let expert = (0..PLAN_STEPS).map(|k| around(expert[k])).collect();
    FieldQueries { encoder, expert }
}

impl FieldQueries {
    /// Keeps `n` encoder poses per step (all when there are fewer), drawn without replacement,
    /// in their original order.
    pub fn subsample(&mut self, n: usize, rng: &mut Rng) {
        for step in &mut self.encoder {
            if step.len() <= n {
                continue;
            }
            let mut idx: Vec<usize> = (0..step.len()).collect();
            for k in 0..n {
                let j = k + rng.below(idx.len() - k);
                idx.swap(k, j);
            }
            let mut keep = idx[..n].to_vec();
            keep.sort_unstable();
            *step = keep.iter().map(|&i| step[i]).collect();
        }
    }

    /// Every pose as a label query of `scene` (the step of its slice: 1..=8), encoder poses
    /// first, step by step, then the expert's.
    pub fn label_queries(&self, scene: u32) -> Vec<Query> {
        let q = |step: usize, p: &Pose| Query {
            scene,
            step: step as u8,
            x: p.x as f32,
            y: p.y as f32,
            heading: p.heading as f32,
        };
        let mut out: Vec<Query> = Vec::new();
        for (k, poses) in self.encoder.iter().enumerate() {
            out.extend(poses.iter().map(|p| q(k + 1, p)));
        }
        for (k, poses) in self.expert.iter().enumerate() {
            out.extend(poses.iter().map(|p| q(k + 1, p)));
        }
        out
    }
}

/// Labels every sample's queries on the GPU (or the CPU reference): the classes in
/// `label_queries` order, one vector per sample.
pub fn label_all(
    labeler: &mut super::labeler::Labeler<'_>,
    samples: &[&crate::scene::Sample],
    queries: &[FieldQueries],
) -> Result<Vec<Vec<u8>>, crate::gpu::GpuError> {
    let lists: Vec<Vec<Query>> = queries.iter().map(|q| q.label_queries(0)).collect();
    let total: usize = lists.iter().map(Vec::len).sum();
    let mut out = vec![0f32; total];
    let mut slot = 0;
    for (s, list) in samples.iter().zip(&lists) {
        let first = slot;
        slot += list.len();
        labeler.push(s, list.iter().enumerate().map(|(i, q)| (first + i, *q)), &mut out)?;
    }
    labeler.flush(&mut out)?;
    let mut res = Vec::with_capacity(lists.len());
    let mut at = 0;
    for list in &lists {
        res.push(out[at..at + list.len()].iter().map(|&d| super::class_of(d)).collect());
        at += list.len();
    }
    Ok(res)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(y: f64) -> [Pose; PLAN_STEPS] {
        std::array::from_fn(|k| Pose::new(2.0 * (k + 1) as f64, y, 0.0))
    }

    #[test]
    fn queries_follow_the_trajectories_and_keep_the_expert_out_of_the_encoder() {
        let expert = line(0.3);
        let q = construct(&[line(0.0), line(3.0)], &[line(1.0), line(-1.0), line(2.0), line(4.0)], &expert);
        assert_eq!(q.encoder.len(), PLAN_STEPS);
        assert!(q.encoder.iter().all(|s| s.len() == 6 * POSES_PER_POSE));
        assert_eq!(queries_per_step(2), 6 * POSES_PER_POSE);
        assert_eq!(QUERIES_PER_STEP, 216);
        // Step 3 (index 2) of the first skeleton, unperturbed, then its lateral +0.5 m.
        assert_eq!(q.encoder[2][0], Pose::new(6.0, 0.0, 0.0));
        assert_eq!(q.encoder[2][1], Pose::new(6.0, 0.5, 0.0));
        assert!(!q.encoder.iter().flatten().any(|p| *p == expert[0]), "the expert's own poses are decoder-only");
        assert_eq!(q.expert[7][0], expert[7]);
        let n = q.label_queries(4);
        assert_eq!(n.len(), PLAN_STEPS * (6 + 1) * POSES_PER_POSE);
        assert!(n.iter().all(|x| x.scene == 4 && (1..=8).contains(&x.step)));
        let mut sub = q.clone();
        sub.subsample(10, &mut Rng::new(3));
        assert!(sub.encoder.iter().all(|s| s.len() == 10));
        assert!(sub.encoder[0].iter().all(|p| q.encoder[0].contains(p)));
        let mut again = q.clone();
        again.subsample(10, &mut Rng::new(3));
        assert_eq!(sub, again, "seeded");
    }
}
