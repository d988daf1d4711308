//! A device f32 matrix [rows, cols] (row-major); host copies only through `write` and `read`.

use super::NnError;
use crate::gpu::GpuContext;

pub struct Tensor {
    pub buf: wgpu::Buffer,
    pub rows: usize,
    pub cols: usize,
}

impl Tensor {
    /// A zero-filled tensor (wgpu zero-initialises buffers).
    pub fn zeros(ctx: &GpuContext, label: &str, rows: usize, cols: usize) -> Self {
        Self { buf: ctx.output_buffer::<f32>(label, rows * cols), rows, cols }
    }

    pub fn from_host(ctx: &GpuContext, label: &str, rows: usize, cols: usize, data: &[f32]) -> Result<Self, NnError> {
        if data.len() != rows * cols {
            return Err(NnError::Shape {
                what: label.to_owned(),
                expected: format!("{} values", rows * cols),
                got: format!("{}", data.len()),
            });
        }
        let t = Self::zeros(ctx, label, rows, cols);
        t.write(ctx, data)?;
        Ok(t)
    }

    /// The same buffer seen as [rows, cols] (a view: no copy).
    pub fn view(&self, rows: usize, cols: usize) -> Tensor {
        Tensor { buf: self.buf.clone(), rows, cols }
    }

    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Queues a host-to-device copy (ordered before the next submit).
    pub fn write(&self, ctx: &GpuContext, data: &[f32]) -> Result<(), NnError> {
        if data.len() != self.len() {
            return Err(NnError::Shape {
                what: "tensor write".into(),
                expected: format!("{} values ({}x{})", self.len(), self.rows, self.cols),
                got: format!("{}", data.len()),
            });
        }
        if !data.is_empty() {
            ctx.queue.write_buffer(&self.buf, 0, bytemuck::cast_slice(data));
        }
        Ok(())
    }

    /// Copies the tensor back (waits for all submitted work).
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<f32>, NnError> {
        Ok(ctx.read_buffer::<f32>(&self.buf, self.len())?)
    }
}
