//! The batched clearance kernel (`shaders/clearance.wgsl`) and its host side. CPU reference:
//! `feasibility::cpu`.

use bytemuck::{Pod, Zeroable};

use super::Query;
use super::grid::PackedScenes;
use crate::gpu::{Binding, GpuContext, GpuError, Kernel, grid_2d, shaders};
use crate::scene::model::ego;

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
    pub radius: f32,
    pub resolution: u32,
    pub window_x0: f32,
    pub window_y0: f32,
    pub pixel_size: f32,
    pub lane_heading: u32,
    pub _pad0: u32,
}

impl Params {
    fn new(num_queries: u32, cap: f32) -> Self {
        let (hl, hw) = (ego::LENGTH / 2.0, ego::WIDTH / 2.0);
        Self {
            num_queries,
            cap,
            half_length: hl as f32,
            half_width: hw as f32,
            center_offset: ego::CENTER_OFFSET as f32,
            // Rounded up so the f32 culling test never drops a segment the exact test keeps.
            radius: (hl.hypot(hw) + 1e-4) as f32,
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

struct Uploaded {
    buffers: Vec<wgpu::Buffer>,
}

impl Uploaded {
    fn new(
        ctx: &GpuContext,
        packed: &PackedScenes,
        params: &Params,
        queries: &[GpuQuery],
        headings: &[f32],
        out_len: usize,
    ) -> Self {
        let buffers = vec![
            ctx.uniform_buffer("params", params),
            ctx.storage_buffer("scenes", &packed.scenes, false),
            ctx.storage_buffer("step_boxes", &packed.step_boxes, false),
            ctx.storage_buffer("boxes", &packed.boxes, false),
            ctx.storage_buffer("cells", &packed.cells, false),
            ctx.storage_buffer("cell_segments", &packed.cell_segments, false),
            ctx.storage_buffer("queries", queries, false),
            ctx.output_buffer::<f32>("clearance", out_len),
            ctx.storage_buffer("pixel_headings", headings, false),
        ];
        Self { buffers }
    }

    fn refs(&self) -> Vec<&wgpu::Buffer> {
        self.buffers.iter().collect()
    }
}

impl ClearanceKernel {
    pub fn new(ctx: &GpuContext) -> Self {
        Self {
            queries: Kernel::new(ctx, "clearance", shaders::CLEARANCE, "clearance", &BINDINGS),
            field: Kernel::new(ctx, "field", shaders::CLEARANCE, "field", &BINDINGS),
        }
    }

    fn run(&self, ctx: &GpuContext, kernel: &Kernel, up: &Uploaded, threads: usize) -> Result<Vec<f32>, GpuError> {
        let bind = kernel.bind(ctx, &up.refs());
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(kernel.label) });
        kernel.dispatch(&mut enc, &bind, grid_2d((threads as u32).div_ceil(WG)));
        ctx.queue.submit([enc.finish()]);
        ctx.read_buffer::<f32>(&up.buffers[OUTPUT], threads)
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
        let up = Uploaded::new(ctx, packed, &params, &gq, &[0.0], gq.len());
        self.run(ctx, &self.queries, &up, gq.len())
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
        let up = Uploaded::new(ctx, packed, &params, &gq, headings.unwrap_or(&[0.0]), threads);
        self.run(ctx, &self.field, &up, threads)
    }
}
