//! Labels a stream of scenes: queries grouped by scene, scenes packed in batches, one GPU
//! dispatch (or the CPU reference) per batch.

use super::cpu::{self, CpuScene};
use super::gpu::ClearanceKernel;
use super::grid::PackedScenes;
use super::{CLEARANCE_CAP, Query, SceneGeometry};
use crate::gpu::{GpuContext, GpuError};
use crate::scene::Sample;
use crate::scene::io::{SceneIoError, SceneReader};
use crate::util::csv::PoseRow;

/// A failure of `Labeler::label_rows`.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    #[error(transparent)]
    Read(#[from] SceneIoError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("{}: ended before scene {scene}", path.display())]
    Ended { path: std::path::PathBuf, scene: usize },
}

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

    /// Labels the query table `rows` (each a set index into `reader`'s set, a step and a pose),
    /// streaming the set once: rows are taken scene by scene in scene order, and scenes without
    /// rows pass undecoded. The clearance of each row, in row order, and the scenes read;
    /// `on_progress(n)` after each scene, n rows done.
    pub fn label_rows(
        &mut self,
        reader: &mut SceneReader,
        rows: &[PoseRow],
        mut on_progress: impl FnMut(usize),
    ) -> Result<(Vec<f32>, usize), LabelError> {
        let mut order: Vec<usize> = (0..rows.len()).collect();
        order.sort_by_key(|&i| rows[i].scene);
        let mut out = vec![0.0f32; rows.len()];
        let (mut next, mut read, mut scenes) = (0, 0usize, 0usize);
        while next < order.len() {
            let scene = rows[order[next]].scene as usize;
            reader.skip_samples(scene - read)?;
            let Some(sample) = reader.next() else {
                return Err(LabelError::Ended { path: reader.path().to_path_buf(), scene });
            };
            let sample = sample?;
            read = scene + 1;
            scenes += 1;
            let start = next;
            while next < order.len() && rows[order[next]].scene as usize == scene {
                next += 1;
            }
            let qs = order[start..next].iter().map(|&i| {
                let r = &rows[i];
                (i, Query { scene: 0, step: r.step, x: r.x as f32, y: r.y as f32, heading: r.heading as f32 })
            });
            self.push(&sample, qs, &mut out)?;
            on_progress(next);
        }
        self.flush(&mut out)?;
        Ok((out, scenes))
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
