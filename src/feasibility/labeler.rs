//! Labels a stream of scenes: queries grouped by scene, scenes packed in batches, one GPU
//! dispatch (or the CPU reference) per batch.

use super::cpu::{self, CpuScene};
use super::gpu::ClearanceKernel;
use super::grid::PackedScenes;
use super::{CLEARANCE_CAP, Query, SceneGeometry};
use crate::gpu::{GpuContext, GpuError};
use crate::scene::Sample;

/// Scenes per GPU batch at most (fewer when their buffers pass `grid::BATCH_BYTES`): large
/// enough to amortise a submit, small enough to bound memory.
pub const SCENES_PER_BATCH: usize = 64;

pub enum Backend<'a> {
    Gpu { ctx: &'a GpuContext, kernel: ClearanceKernel },
    Cpu,
}

/// Accumulates scenes and their queries, and labels them batch by batch.
pub struct Labeler<'a> {
    backend: Backend<'a>,
    packed: PackedScenes,
    cpu_scenes: Vec<CpuScene>,
    /// (index into the caller's output, query with batch-local scene index)
    pending: Vec<(usize, Query)>,
}

impl<'a> Labeler<'a> {
    pub fn new(backend: Backend<'a>) -> Self {
        Self { backend, packed: PackedScenes::default(), cpu_scenes: Vec::new(), pending: Vec::new() }
    }

    pub fn gpu(ctx: &'a GpuContext) -> Self {
        Self::new(Backend::Gpu { ctx, kernel: ClearanceKernel::new(ctx) })
    }

    /// Adds one scene and its queries (`Query::scene` is ignored); `slots[i]` is where the
    /// clearance of `queries[i]` goes in `out` when the batch runs.
    pub fn push(
        &mut self,
        sample: &Sample,
        queries: impl IntoIterator<Item = (usize, Query)>,
        out: &mut [f32],
    ) -> Result<(), GpuError> {
        let geom = SceneGeometry::new(sample);
        let local = match self.backend {
            Backend::Gpu { .. } => self.packed.push(&geom),
            Backend::Cpu => {
                self.cpu_scenes.push(CpuScene::new(geom));
                self.cpu_scenes.len() as u32 - 1
            }
        };
        self.pending.extend(queries.into_iter().map(|(slot, q)| (slot, Query { scene: local, ..q })));
        if self.packed.len().max(self.cpu_scenes.len()) >= SCENES_PER_BATCH || self.packed.over_budget() {
            self.flush(out)?;
        }
        Ok(())
    }

    /// The paper's nine query poses around every expert pose (plan steps 1..8) of every scene
    /// of `samples`, labelled: (query with its index in `samples`, clearance), scene by scene,
    /// step by step.
    pub fn expert_neighbourhoods(&mut self, samples: &[Sample]) -> Result<Vec<(Query, f32)>, GpuError> {
        let mut rows: Vec<Query> = Vec::new();
        let mut out = Vec::new();
        for (k, s) in samples.iter().enumerate() {
            let base = rows.len();
            let qs: Vec<(usize, Query)> = s
                .expert_plan()
                .iter()
                .enumerate()
                .flat_map(|(i, p)| super::queries::around(*p).map(move |q| (i + 1, q)))
                .enumerate()
                .map(|(j, (step, q))| {
                    let (x, y, heading) = (q.x as f32, q.y as f32, q.heading as f32);
                    (base + j, Query { scene: k as u32, step: step as u8, x, y, heading })
                })
                .collect();
            out.resize(base + qs.len(), 0.0);
            rows.extend(qs.iter().map(|q| q.1));
            self.push(s, qs, &mut out)?;
        }
        self.flush(&mut out)?;
        Ok(rows.into_iter().zip(out).collect())
    }

    /// Labels everything pending into `out`.
    pub fn flush(&mut self, out: &mut [f32]) -> Result<(), GpuError> {
        let queries: Vec<Query> = self.pending.iter().map(|p| p.1).collect();
        let d = match &self.backend {
            Backend::Gpu { ctx, kernel } => kernel.clearances(ctx, &self.packed, &queries, CLEARANCE_CAP)?,
            Backend::Cpu => cpu::clearances(&self.cpu_scenes, &queries),
        };
        for ((slot, _), d) in self.pending.iter().zip(d) {
            out[*slot] = d;
        }
        self.pending.clear();
        self.packed.clear();
        self.cpu_scenes.clear();
        Ok(())
    }
}
