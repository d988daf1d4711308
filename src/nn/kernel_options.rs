//! The engine's kernel options, chosen once per adapter and handed to every op family when its
//! kernels are built ([`KernelOptions`]): the linear products' variant and blockings
//! ([`LinearConfig`]) and how far a reduction over rows is split ([`row_splits`]). Families that
//! need none of it ignore it.

use super::ops::linear_blocked::{self, Blocking, ForwardSpec, LANES};
use crate::gpu::GpuContext;

/// What the op families' kernels are built with.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelOptions {
    pub linear: LinearConfig,
}

impl KernelOptions {
    /// The options an adapter should get ([`LinearConfig::for_context`]).
    pub fn for_context(ctx: &GpuContext) -> Self {
        Self { linear: LinearConfig::for_context(ctx) }
    }

    /// Workgroups a reduction over rows should launch before it is split over them.
    pub fn split_groups(&self) -> usize {
        self.linear.split_groups()
    }
}

/// The kernel family of the linear products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinearKernels {
    /// linear4.wgsl and matmul4.wgsl: 4 x 4 blocks per invocation.
    Vec4,
    /// Generated register blocks, every lane loading its own rows (CPU adapters without
    /// 8-lane subgroups).
    Blocked,
    /// Generated register blocks whose row loads are shared through `subgroupBroadcast` (CPU
    /// adapters with 8-lane subgroups: lavapipe on 256-bit SIMD).
    Subgroup,
    /// Workgroup tiles staged in workgroup memory (hardware GPUs).
    Tiled,
}

impl LinearKernels {
    pub const ALL: [LinearKernels; 4] =
        [LinearKernels::Vec4, LinearKernels::Blocked, LinearKernels::Subgroup, LinearKernels::Tiled];

    /// The variant an adapter should get: CPU adapters register blocks (with subgroups when
    /// their subgroups have 8 lanes), anything else workgroup tiles.
    pub fn for_context(ctx: &GpuContext) -> Self {
        if ctx.adapter.device_type != wgpu::DeviceType::Cpu {
            LinearKernels::Tiled
        } else if ctx.subgroup_size == Some(LANES as u32) {
            LinearKernels::Subgroup
        } else {
            LinearKernels::Blocked
        }
    }

    /// Whether `ctx` can run this variant.
    pub fn runs_on(self, ctx: &GpuContext) -> bool {
        self != LinearKernels::Subgroup || ctx.subgroup_size == Some(LANES as u32)
    }

    pub fn name(self) -> &'static str {
        match self {
            LinearKernels::Vec4 => "vec4",
            LinearKernels::Blocked => "blocked",
            LinearKernels::Subgroup => "subgroup",
            LinearKernels::Tiled => "tiled",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// The linear kernels of an engine: the variant and, for the generated ones, their blockings.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearConfig {
    pub kernels: LinearKernels,
    /// Forward blockings, largest first: a forward takes the first that still gives every core
    /// several workgroups ([`MIN_GROUPS`]), else the last.
    pub forward: Vec<Blocking>,
    pub dx: Blocking,
    pub dw: Blocking,
}

/// Workgroups a forward should have before it takes a larger blocking (a few per core).
pub const MIN_GROUPS: usize = 8;

/// Fewest rows one split of a split reduction sums: below that the partials' traffic is not
/// worth the parallelism.
pub const SPLIT_MIN_ROWS: usize = 64;

/// Work (in multiply-adds) below which a reduction is not split: a few MFLOP. Under it, the
/// partials and the second dispatch (about 0.1 ms each on lavapipe) cost more than a short
/// starved dispatch does.
pub const SPLIT_MIN_WORK: usize = 1 << 20;

/// (rows per split, splits) of a reduction of `work` over `rows` whose grid has `groups`
/// workgroups unsplit: one split when the work is small ([`SPLIT_MIN_WORK`]) or the grid already
/// reaches `target`, else enough splits to reach it, none of fewer than `min_rows` rows. The
/// splits depend only on the sizes, so reruns give the same bytes.
pub fn row_splits(work: usize, rows: usize, groups: usize, target: usize, min_rows: usize) -> (usize, usize) {
    let most = rows / min_rows.max(1);
    if work < SPLIT_MIN_WORK || groups >= target || most < 2 {
        return (rows, 1);
    }
    let want = target.div_ceil(groups.max(1)).min(most);
    let per = rows.div_ceil(want);
    (per, rows.div_ceil(per))
}

impl LinearConfig {
    /// The measured blockings of `kernels` (docs/BENCHMARKS.md, nn section).
    pub fn new(kernels: LinearKernels) -> Self {
        let b = |rows, quads, subgroup| Blocking { rows, quads, subgroup, wg: 32 };
        match kernels {
            LinearKernels::Subgroup => {
                Self { kernels, forward: vec![b(32, 2, true), b(16, 1, true)], dx: b(16, 2, true), dw: b(16, 2, true) }
            }
            _ => {
                Self { kernels, forward: vec![b(16, 2, false), b(8, 1, false)], dx: b(8, 4, false), dw: b(8, 4, false) }
            }
        }
    }

    /// [`LinearKernels::for_context`], unless `FEASIBLEFLOW_NN_KERNELS` names a variant the
    /// adapter runs (vec4, blocked, subgroup, tiled).
    pub fn for_context(ctx: &GpuContext) -> Self {
        let wanted = std::env::var("FEASIBLEFLOW_NN_KERNELS").ok().and_then(|s| LinearKernels::parse(s.trim()));
        Self::new(wanted.filter(|k| k.runs_on(ctx)).unwrap_or_else(|| LinearKernels::for_context(ctx)))
    }

    /// Workgroups a reduction over rows should launch before it is split over them: a few per
    /// core of a CPU adapter; two per SM of a large GPU (132 SMs) for the tiled kernels.
    pub fn split_groups(&self) -> usize {
        if self.kernels == LinearKernels::Tiled { 264 } else { 16 }
    }

    /// The dW blocking with one group of 8 lanes per workgroup (weights with few rows).
    pub fn dw_narrow(&self) -> Blocking {
        Blocking { wg: LANES, ..self.dw }
    }

    /// Every generated WGSL source of this configuration, named, for naga validation.
    pub fn generated_sources(&self) -> Vec<(String, String)> {
        use linear_blocked::{dw, dx, forward};
        let mut v: Vec<(String, String)> = self
            .forward
            .iter()
            .flat_map(|b| {
                ForwardSpec::all().map(move |f| (format!("linear_blocked forward {b:?} {f:?}"), forward(b, f)))
            })
            .collect();
        v.push((format!("linear_blocked dx {:?}", self.dx), dx(&self.dx)));
        v.push((format!("linear_blocked dw {:?}", self.dw), dw(&self.dw)));
        v.push((format!("linear_blocked dw {:?}", self.dw_narrow()), dw(&self.dw_narrow())));
        v
    }
}
