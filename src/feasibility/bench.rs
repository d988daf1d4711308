//! `bench clearance`'s measurement (also `cargo bench --bench clearance`): the GPU path and the
//! single-thread CPU reference on the same queries around the expert, timed in the same run,
//! with their agreement.

use std::time::Instant;

use super::cpu::{self, CpuScene};
use super::gpu::ClearanceKernel;
use super::grid::PackedScenes;
use super::{CLEARANCE_CAP, Query, SceneGeometry, class_of, threshold_margin};
use crate::scene::{LABEL_STEPS, Sample};
use crate::util::Rng;

/// Classes are compared only where the CPU clearance is farther than this from a threshold.
pub const CLASS_MARGIN: f32 = 1e-3;

/// Queries where a planner's would be: around the expert pose of each step, within a few metres
/// laterally, several metres along, and a few tenths of a radian in heading.
pub fn queries_around_expert(samples: &[Sample], total: usize, seed: u64) -> Vec<Query> {
    let mut rng = Rng::new(seed);
    let per_step = (total as f64 / (samples.len() * (LABEL_STEPS - 1)) as f64).max(1.0);
    (0..total)
        .map(|i| {
            // Grouped by scene, then by step, as a trajectory's queries are built.
            let slot = (i as f64 / per_step) as usize;
            let scene = (slot / (LABEL_STEPS - 1)).min(samples.len() - 1);
            let step = 1 + slot % (LABEL_STEPS - 1);
            let p = samples[scene].expert_plan()[step - 1];
            let (lon, lat) = (rng.range(-6.0, 6.0), rng.range(-4.0, 4.0));
            let (s, c) = p.heading.sin_cos();
            Query {
                scene: scene as u32,
                step: step as u8,
                x: (p.x + c * lon - s * lat) as f32,
                y: (p.y + s * lon + c * lat) as f32,
                heading: (p.heading + rng.range(-0.3, 0.3)) as f32,
            }
        })
        .collect()
}

/// Consecutive scenes packed in batches: (index of the batch's first scene, its buffers),
/// reusing the memory of `old` batches as `label` reuses its one batch.
fn pack_batches(geoms: &[SceneGeometry], old: Vec<(usize, PackedScenes)>) -> Vec<(usize, PackedScenes)> {
    let mut spare: Vec<PackedScenes> = old.into_iter().map(|b| b.1).collect();
    let mut next = || {
        let mut p = spare.pop().unwrap_or_default();
        p.clear();
        p
    };
    let mut batches = Vec::new();
    let (mut first, mut packed) = (0, next());
    for (i, g) in geoms.iter().enumerate() {
        packed.push(g);
        // A large set is measured in a few dispatches rather than refused.
        if packed.over_budget() {
            batches.push((first, std::mem::replace(&mut packed, next())));
            first = i + 1;
        }
    }
    if !packed.is_empty() {
        batches.push((first, packed));
    }
    batches
}

/// The kernel over each batch in turn; `queries` are grouped by scene, in scene order.
fn gpu_clearances(
    ctx: &crate::gpu::GpuContext,
    kernel: &ClearanceKernel,
    batches: &[(usize, PackedScenes)],
    queries: &[Query],
) -> Result<Vec<f32>, crate::gpu::GpuError> {
    let mut out = Vec::with_capacity(queries.len());
    for (first, packed) in batches {
        let (lo, hi) = (*first as u32, (*first + packed.len()) as u32);
        let range = queries.partition_point(|q| q.scene < lo)..queries.partition_point(|q| q.scene < hi);
        let local: Vec<Query> = queries[range].iter().map(|q| Query { scene: q.scene - lo, ..*q }).collect();
        out.extend(kernel.clearances(ctx, packed, &local, CLEARANCE_CAP)?);
    }
    Ok(out)
}

/// The measurement on `samples`:
/// `total` queries around the expert, the GPU path on all of them and the reference on the
/// first `cpu_queries`; one JSON object. The largest difference goes to stderr.
pub fn measure(
    ctx: &crate::gpu::GpuContext,
    samples: &[Sample],
    total: usize,
    cpu_queries: usize,
    seed: u64,
) -> Result<serde_json::Value, crate::gpu::GpuError> {
    let queries = queries_around_expert(samples, total, seed);
    let kernel = ClearanceKernel::new(ctx);

    let geoms: Vec<SceneGeometry> = samples.iter().map(SceneGeometry::new).collect();
    // Warm-up: pipeline compilation and first-use allocation are not what is measured (the
    // kernel keeps its buffers, and the packer its memory, as from batch to batch in `label`).
    let warm = pack_batches(&geoms, Vec::new());
    gpu_clearances(ctx, &kernel, &warm, &queries)?;

    let cpu0 = crate::util::process::process_cpu_seconds();
    let t = Instant::now();
    let batches = pack_batches(&geoms, warm);
    let pack_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let gpu = gpu_clearances(ctx, &kernel, &batches, &queries)?;
    let kernel_s = t.elapsed().as_secs_f64();
    let gpu_s = pack_s + kernel_s;
    let cpu1 = crate::util::process::process_cpu_seconds();

    let n_cpu = cpu_queries.min(queries.len());
    let t = Instant::now();
    let scenes: Vec<CpuScene> = geoms.iter().cloned().map(CpuScene::new).collect();
    let cpu = cpu::clearances(&scenes, &queries[..n_cpu]);
    let cpu_s = t.elapsed().as_secs_f64();
    let cpu2 = crate::util::process::process_cpu_seconds();
    let busy = |a: Option<f64>, b: Option<f64>| a.zip(b).map(|(a, b)| b - a);

    let mut max_diff = 0.0f32;
    let mut mismatches = 0usize;
    let mut compared = 0usize;
    let mut worst = 0;
    for (i, (c, g)) in cpu.iter().zip(&gpu).enumerate() {
        if (c - g).abs() > max_diff {
            worst = i;
        }
        max_diff = max_diff.max((c - g).abs());
        if threshold_margin(*c) > CLASS_MARGIN {
            compared += 1;
            mismatches += (class_of(*c) != class_of(*g)) as usize;
        }
    }
    let pairs: f64 = queries
        .iter()
        .map(|q| {
            (geoms[q.scene as usize].region.num_segments() + geoms[q.scene as usize].boxes[q.step as usize].len())
                as f64
        })
        .sum();
    let gpu_qps = queries.len() as f64 / gpu_s;
    let cpu_qps = n_cpu as f64 / cpu_s;
    let line = serde_json::json!({
        "bench": "clearance",
        "adapter": ctx.adapter.name,
        "backend": format!("{:?}", ctx.adapter.backend),
        "scenes": samples.len(),
        "queries": queries.len(),
        "gpu_seconds": gpu_s,
        "gpu_pack_seconds": pack_s,
        "gpu_batches": batches.len(),
        "gpu_queries_per_s": gpu_qps,
        "gpu_kernel_queries_per_s": queries.len() as f64 / kernel_s,
        "cpu_queries": n_cpu,
        "cpu_seconds": cpu_s,
        "cpu_queries_per_s": cpu_qps,
        "speedup": gpu_qps / cpu_qps,
        "pair_tests_per_s": pairs / gpu_s,
        "gpu_path_cpu_seconds": busy(cpu0, cpu1),
        "cpu_path_cpu_seconds": busy(cpu1, cpu2),
        "max_abs_diff_m": max_diff,
        "class_compared": compared,
        "class_mismatches": mismatches,
    });
    if n_cpu > 0 {
        eprintln!("largest difference at query {worst}: {:?}: cpu {} gpu {}", queries[worst], cpu[worst], gpu[worst]);
    }
    Ok(line)
}
