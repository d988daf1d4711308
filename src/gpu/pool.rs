//! Buffers kept between calls and grown on demand. A fresh allocation costs page faults on
//! software adapters (about 40 ms per million clearance queries, a fifth of the work), and a
//! kernel called once per batch would pay them every batch.

use std::cell::RefCell;

use super::{GpuContext, GpuError};

/// One reusable buffer slot of a fixed usage.
pub struct Reusable {
    label: &'static str,
    usage: wgpu::BufferUsages,
    buffer: RefCell<Option<wgpu::Buffer>>,
}

impl Reusable {
    pub fn new(label: &'static str, usage: wgpu::BufferUsages) -> Self {
        Self { label, usage: usage | wgpu::BufferUsages::COPY_DST, buffer: RefCell::new(None) }
    }

    /// A read-only storage slot.
    pub fn storage(label: &'static str) -> Self {
        Self::new(label, wgpu::BufferUsages::STORAGE)
    }

    /// A buffer of at least `size` bytes (at least 64: bindings may not be empty).
    pub fn get(&self, ctx: &GpuContext, size: u64) -> wgpu::Buffer {
        let size = size.max(64).next_multiple_of(16);
        let mut slot = self.buffer.borrow_mut();
        if let Some(b) = slot.as_ref().filter(|b| b.size() >= size) {
            return b.clone();
        }
        // Grow by half again so a slowly growing workload reallocates rarely.
        let grown = slot.as_ref().map_or(size, |b| size.max(b.size() + b.size() / 2)).next_multiple_of(16);
        let b = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(self.label),
            size: grown,
            usage: self.usage,
            mapped_at_creation: false,
        });
        *slot = Some(b.clone());
        b
    }

    /// The slot's buffer holding `data` at offset 0.
    pub fn upload<T: bytemuck::Pod>(&self, ctx: &GpuContext, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let b = self.get(ctx, bytes.len() as u64);
        if !bytes.is_empty() {
            ctx.queue.write_buffer(&b, 0, bytes);
        }
        b
    }
}

/// Copies the first `len` elements of `src` to the host through the reusable `staging` slot
/// (usage MAP_READ | COPY_DST).
pub fn read_back<T: bytemuck::Pod>(
    ctx: &GpuContext,
    src: &wgpu::Buffer,
    len: usize,
    staging: &Reusable,
) -> Result<Vec<T>, GpuError> {
    let size = (len * size_of::<T>()) as u64;
    if size == 0 {
        return Ok(Vec::new());
    }
    let st = staging.get(ctx, size);
    let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("read back") });
    enc.copy_buffer_to_buffer(src, 0, &st, 0, size);
    ctx.queue.submit([enc.finish()]);
    ctx.map_and_read(&st, size, len)
}
