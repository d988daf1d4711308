//! The batched clearance kernel (`shaders/clearance.wgsl`) and its host side. CPU reference:
//! `feasibility::cpu`.

use bytemuck::{Pod, Zeroable};

use super::Query;
use super::grid::{PACKED_CAP, PackedScenes};
use crate::gpu::{Binding, GpuContext, GpuError, Kernel, Reusable, grid_2d, read_back, shaders};
use crate::scene::sample::ego;

/// Threads per workgroup; `WG` in the shader.
pub const WG: u32 = 64;

/// Twin of `Params` in the shader, same field order.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Params {
    pub num_queries: u32,
    pub cap: f32,
    pub half_length: f32,
    pub half_width: f32,
    pub center_offset: f32,
    pub _pad1: u32,
    pub resolution: u32,
    pub window_x0: f32,
    pub window_y0: f32,
    pub pixel_size: f32,
    pub lane_heading: u32,
    pub _pad0: u32,
}

impl Params {
    fn new(num_queries: u32, cap: f32) -> Self {
        // The cells' lists reach only this far (a caller's bug, not bad input).
        assert!(cap <= PACKED_CAP, "clearance cap {cap} m exceeds the {PACKED_CAP} m the scenes were packed for");
        let (hl, hw) = (ego::LENGTH / 2.0, ego::WIDTH / 2.0);
        Self {
            num_queries,
            cap,
            half_length: hl as f32,
            half_width: hw as f32,
            center_offset: ego::CENTER_OFFSET as f32,
            ..Self::default()
        }
    }
}

/// Twin of `Query` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct GpuQuery {
    pub x: f32,
    pub y: f32,
    pub heading: f32,
    pub scene_step: u32,
}

impl From<&Query> for GpuQuery {
    fn from(q: &Query) -> Self {
        Self { x: q.x, y: q.y, heading: q.heading, scene_step: q.scene << 4 | q.step as u32 }
    }
}

/// A field-image window: `resolution`² pixels of `pixel_size` metres from (x0, y0) up and right.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    pub resolution: u32,
    pub x0: f32,
    pub y0: f32,
    pub pixel_size: f32,
}

/// Both entry points, built once per process.
pub struct ClearanceKernel {
    queries: Kernel,
    field: Kernel,
    buffers: Buffers,
}

const BINDINGS: [Binding; 9] = [
    Binding::Uniform,
    Binding::Read,
    Binding::Read,
    Binding::Read,
    Binding::Read,
    Binding::Read,
    Binding::Read,
    Binding::ReadWrite,
    Binding::Read,
];

/// Binding index of the clearance output.
const OUTPUT: usize = 7;

/// The kernel's buffers, reused from call to call.
struct Buffers {
    slots: [Reusable; 9],
    staging: Reusable,
}

impl Buffers {
    fn new() -> Self {
        let storage = Reusable::storage;
        Self {
            slots: [
                Reusable::new("params", wgpu::BufferUsages::UNIFORM),
                storage("scenes"),
                storage("box_tables"),
                storage("boxes"),
                storage("cells"),
                storage("entries"),
                storage("queries"),
                Reusable::new("clearance", wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC),
                storage("pixel_headings"),
            ],
            staging: Reusable::new("clearance readback", wgpu::BufferUsages::MAP_READ),
        }
    }

    /// Every storage binding within the adapter's limit, or which one is not.
    fn check(
        ctx: &GpuContext,
        packed: &PackedScenes,
        queries: usize,
        outputs: usize,
        headings: usize,
    ) -> Result<(), GpuError> {
        let limit = ctx.limits.max_storage_buffer_binding_size as u64;
        let per_call = [
            ("queries", (queries * size_of::<GpuQuery>()) as u64),
            ("clearance output", (outputs * size_of::<f32>()) as u64),
            ("pixel headings", (headings * size_of::<f32>()) as u64),
        ];
        match packed.buffer_bytes().into_iter().chain(per_call).find(|&(_, bytes)| bytes > limit) {
            Some((what, bytes)) => Err(GpuError::TooLarge { what, bytes, limit }),
            None => Ok(()),
        }
    }

    fn upload(
        &self,
        ctx: &GpuContext,
        packed: &PackedScenes,
        params: &Params,
        queries: &[GpuQuery],
        headings: &[f32],
        out_len: usize,
    ) -> Vec<wgpu::Buffer> {
        let s = &self.slots;
        vec![
            s[0].upload(ctx, std::slice::from_ref(params)),
            s[1].upload(ctx, &packed.scenes),
            s[2].upload(ctx, &packed.box_tables),
            s[3].upload(ctx, &packed.boxes),
            s[4].upload(ctx, &packed.cells),
            s[5].upload(ctx, &packed.entries),
            s[6].upload(ctx, queries),
            s[7].get(ctx, (out_len * size_of::<f32>()) as u64),
            s[8].upload(ctx, headings),
        ]
    }
}

impl ClearanceKernel {
    pub fn new(ctx: &GpuContext) -> Self {
        Self {
            queries: Kernel::new(ctx, "clearance", shaders::CLEARANCE, "clearance", &BINDINGS),
            field: Kernel::new(ctx, "field", shaders::CLEARANCE, "field", &BINDINGS),
            buffers: Buffers::new(),
        }
    }

    fn run(
        &self,
        ctx: &GpuContext,
        kernel: &Kernel,
        bufs: &[wgpu::Buffer],
        threads: usize,
    ) -> Result<Vec<f32>, GpuError> {
        let refs: Vec<&wgpu::Buffer> = bufs.iter().collect();
        let bind = kernel.bind(ctx, &refs);
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(kernel.label) });
        kernel.dispatch(&mut enc, &bind, grid_2d((threads as u32).div_ceil(WG)));
        ctx.queue.submit([enc.finish()]);
        read_back::<f32>(ctx, &bufs[OUTPUT], threads, &self.buffers.staging)
    }

    /// Clearance of every query (scene indices into `packed`), saturating at `cap`.
    pub fn clearances(
        &self,
        ctx: &GpuContext,
        packed: &PackedScenes,
        queries: &[Query],
        cap: f32,
    ) -> Result<Vec<f32>, GpuError> {
        if queries.is_empty() {
            return Ok(Vec::new());
        }
        let gq: Vec<GpuQuery> = queries.iter().map(GpuQuery::from).collect();
        let params = Params::new(gq.len() as u32, cap);
        Buffers::check(ctx, packed, gq.len(), gq.len(), 0)?;
        let bufs = self.buffers.upload(ctx, packed, &params, &gq, &[0.0], gq.len());
        self.run(ctx, &self.queries, &bufs, gq.len())
    }

    /// Clearance fields: for each (scene, step) of `images`, `resolution`² pixels in row-major
    /// order, row 0 at the top (+y). `headings`, when given, holds one heading per pixel per
    /// scene of `packed`; otherwise every query heads along +x.
    pub fn fields(
        &self,
        ctx: &GpuContext,
        packed: &PackedScenes,
        images: &[(u32, u8)],
        window: Window,
        headings: Option<&[f32]>,
        cap: f32,
    ) -> Result<Vec<f32>, GpuError> {
        let per_image = (window.resolution * window.resolution) as usize;
        let threads = images.len() * per_image;
        if threads == 0 {
            return Ok(Vec::new());
        }
        let gq: Vec<GpuQuery> = images
            .iter()
            .map(|&(scene, step)| GpuQuery { scene_step: scene << 4 | step as u32, ..Default::default() })
            .collect();
        let mut params = Params::new(threads as u32, cap);
        params.resolution = window.resolution;
        params.window_x0 = window.x0;
        params.window_y0 = window.y0;
        params.pixel_size = window.pixel_size;
        params.lane_heading = headings.is_some() as u32;
        Buffers::check(ctx, packed, gq.len(), threads, headings.map_or(0, <[f32]>::len))?;
        let bufs = self.buffers.upload(ctx, packed, &params, &gq, headings.unwrap_or(&[0.0]), threads);
        self.run(ctx, &self.field, &bufs, threads)
    }
}
