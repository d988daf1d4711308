//! The predicted feasibility field over many poses (an image's pixels): the field decoder of
//! `plan::FieldDecoder` run on slices of a scene's one-step field endpoint, in chunks of poses
//! that bound the device memory, whatever the image size.

use super::plan::FieldDecoder;
use super::runtime::Model;
use crate::nn::{Nn, NnError};
use crate::scene::sample::{PLAN_STEPS, Pose};

/// Poses decoded per submission (all steps together): ~64 MB per hidden activation at a
/// decoder width of 64.
pub const POSES_PER_CHUNK: usize = 1 << 18;

/// The decoder compiled for `steps` field slices of `poses` poses each, in chunks.
pub struct FieldGrid {
    decoder: FieldDecoder,
    d: usize,
    steps: usize,
    poses: usize,
    per: usize,
}

impl FieldGrid {
    /// For `steps` (1..=8) slices at a time of `poses` poses each, for a model with a field
    /// (not variant m0).
    pub fn new(nn: &Nn, model: &Model, steps: usize, poses: usize) -> Result<Self, NnError> {
        assert!((1..=PLAN_STEPS).contains(&steps) && poses > 0, "1..=8 steps of at least one pose");
        assert!(model.cfg().variant.has_field(), "a variant with a field");
        let per = poses.min((POSES_PER_CHUNK / steps).max(1));
        Ok(Self { decoder: FieldDecoder::new(nn, model, steps, per)?, d: model.planner.d(), steps, poses, per })
    }

    /// Class probabilities of the slices of `field` ([8 D], a `Candidates::field`) for the plan
    /// `steps` (1..=8, as many as built for) at `poses` (the same poses at every step):
    /// [steps.len()][poses.len()], step-major.
    pub fn decode(&self, nn: &Nn, field: &[f32], steps: &[u8], poses: &[Pose]) -> Result<Vec<[f32; 5]>, NnError> {
        let d = self.d;
        assert_eq!(field.len(), PLAN_STEPS * d, "an [8 D] field");
        assert!(
            steps.len() == self.steps && steps.iter().all(|s| (1..=PLAN_STEPS as u8).contains(s)),
            "plan steps 1..=8"
        );
        assert_eq!(poses.len(), self.poses, "the poses built for");
        let f: Vec<f32> =
            steps.iter().flat_map(|&s| field[(s as usize - 1) * d..s as usize * d].iter().copied()).collect();
        let n = poses.len();
        let mut out = vec![[0f32; 5]; steps.len() * n];
        let mut chunk = Vec::with_capacity(self.steps * self.per);
        for start in (0..n).step_by(self.per) {
            let end = (start + self.per).min(n);
            chunk.clear();
            for _ in 0..self.steps {
                chunk.extend_from_slice(&poses[start..end]);
                // A short last chunk repeats its last pose; those rows are dropped.
                chunk.extend(std::iter::repeat_n(poses[end - 1], self.per - (end - start)));
            }
            let p = self.decoder.probabilities(nn, &f, &chunk)?;
            for j in 0..self.steps {
                out[j * n + start..j * n + end].copy_from_slice(&p[j * self.per..j * self.per + end - start]);
            }
        }
        Ok(out)
    }
}
