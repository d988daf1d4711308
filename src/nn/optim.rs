//! AdamW with bias correction and global-norm clipping (shaders/nn/adamw.wgsl, the norm by
//! shaders/nn/reduce.wgsl), and the warm-up + cosine learning-rate schedule. CPU reference:
//! nn::ref_cpu::adamw.

use super::ops::elementwise::groups;
use super::ops::loss::record_reduce;
use super::{Nn, NnError, ParamStore, Program, Tensor};

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AdamDims {
    pub n: u32,
    pub clip_on: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub wd: f32,
    pub bc1: f32,
    pub bc2: f32,
    pub clip: f32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWConfig {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    /// Global gradient-norm limit; 0 disables clipping.
    pub clip: f32,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0, clip: 0.0 }
    }
}

impl AdamWConfig {
    /// The uniform for update number `step` (1-based) at learning rate `lr`.
    pub fn dims(&self, n: usize, step: u64, lr: f32) -> AdamDims {
        let t = step as i32;
        AdamDims {
            n: n as u32,
            clip_on: (self.clip > 0.0) as u32,
            pad0: 0,
            pad1: 0,
            lr,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            wd: self.weight_decay,
            bc1: 1.0 - self.beta1.powi(t),
            bc2: 1.0 - self.beta2.powi(t),
            clip: self.clip,
        }
    }
}

/// The recorded optimizer: squared gradient norm into `gnorm2`, then the update.
pub struct AdamW {
    pub cfg: AdamWConfig,
    pub gnorm2: Tensor,
    dims: wgpu::Buffer,
    n: usize,
}

impl AdamW {
    pub fn record(nn: &Nn, prog: &mut Program, store: &ParamStore, cfg: AdamWConfig) -> Result<Self, NnError> {
        let n = store.len();
        let gnorm2 = Tensor::zeros(&nn.ctx, "grad norm^2", 1, 1);
        record_reduce(nn, prog, &gnorm2, &store.grads, true, 0)?;
        let dims = nn.uniform("adamw dims", &cfg.dims(n, 1, 0.0));
        let bind = nn
            .adamw
            .bind(&nn.ctx, &[&store.params.buf, &store.m.buf, &store.v.buf, &store.grads.buf, &gnorm2.buf, &dims]);
        prog.push(&nn.adamw, bind, groups(n));
        Ok(Self { cfg, gnorm2, dims, n })
    }

    /// Sets the step number and rate used by the next submit.
    pub fn set_step(&self, nn: &Nn, step: u64, lr: f32) {
        nn.ctx.queue.write_buffer(&self.dims, 0, bytemuck::bytes_of(&self.cfg.dims(self.n, step, lr)));
    }
}

/// Linear warm-up over `warmup` steps to `peak`, then cosine decay to `floor` at `total`.
pub fn lr_schedule(step: u64, warmup: u64, total: u64, peak: f64, floor: f64) -> f64 {
    if step < warmup {
        return peak * (step + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1);
    let p = ((step - warmup) as f64 / span as f64).min(1.0);
    floor + 0.5 * (peak - floor) * (1.0 + (std::f64::consts::PI * p).cos())
}
