//! AdamW with bias correction, global-norm clipping and per-group settings
//! (shaders/nn/adamw.wgsl, the norm by shaders/nn/reduce.wgsl), the parameter EMA
//! (shaders/nn/ema.wgsl), and the warm-up + cosine learning-rate schedule. CPU reference:
//! nn::ref_cpu::{adamw, ema}.
//!
//! Each group of the parameter store ([`ParamStore::group_runs`]) gets its own learning-rate
//! scale, can be frozen (no update at all: moments and values stay as loaded), and can keep an
//! EMA copy with its own decay. One dispatch per run and kind; bias corrections are computed in
//! f64 on the host. With `ema_warmup` the EMA's decay at update n (0-based) is
//! min(decay, (1 + n) / (10 + n)) ([`ema_decay`]), so a short run does not keep the
//! initialisation in its average.

use std::collections::HashMap;
use std::sync::{Arc, RwLock};

use rayon::prelude::*;

use super::native::sum_squares;
pub use super::ops::elementwise::AdamDims;
use super::ops::elementwise::{EmaDims, Kernels, groups};
use super::params::{host_read, host_write};
use super::shared::record_reduce;
use super::{Nn, NnError, ParamId, ParamStore, Program, Tensor};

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
    /// The uniform for update number `step` (1-based) at learning rate `lr` over `n` elements
    /// from `off`; the bias corrections 1 - beta^step are taken in f64.
    pub fn dims(&self, off: usize, n: usize, step: u64, lr: f32) -> AdamDims {
        let t = step.min(i32::MAX as u64) as i32;
        AdamDims {
            n: n as u32,
            clip_on: (self.clip > 0.0) as u32,
            off: off as u32,
            pad1: 0,
            lr,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            wd: self.weight_decay,
            bc1: (1.0 - (self.beta1 as f64).powi(t)) as f32,
            bc2: (1.0 - (self.beta2 as f64).powi(t)) as f32,
            clip: self.clip,
        }
    }
}

/// How the optimizer treats one parameter group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupSetting {
    /// The group's rate is `lr_scale` times the step's rate.
    pub lr_scale: f32,
    pub trainable: bool,
    /// EMA decay of the group's copy (0: no EMA update).
    pub ema_decay: f32,
}

impl Default for GroupSetting {
    fn default() -> Self {
        Self { lr_scale: 1.0, trainable: true, ema_decay: 0.0 }
    }
}

/// AdamW settings plus per-group overrides (groups not named get `GroupSetting::default()`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OptimConfig {
    pub adam: AdamWConfig,
    pub groups: HashMap<String, GroupSetting>,
    /// Warm the EMA decays up from 0.1 (see [`ema_decay`]) instead of using them from the start.
    pub ema_warmup: bool,
}

/// The EMA decay used at update `n` (0-based count of EMA updates before this one): `decay`, or
/// with `warmup` the standard min(decay, (1 + n) / (10 + n)) (TensorFlow's
/// ExponentialMovingAverage with num_updates): 0.1 at the first update, 0.5 at n = 8, 0.9 at
/// n = 80, 0.999 from n = 8991 on. Computed in f64, rounded once.
pub fn ema_decay(decay: f32, n: u64, warmup: bool) -> f32 {
    if !warmup {
        return decay;
    }
    let w = (1.0 + n as f64) / (10.0 + n as f64);
    (decay as f64).min(w) as f32
}

impl OptimConfig {
    pub fn new(adam: AdamWConfig) -> Self {
        Self { adam, groups: HashMap::new(), ema_warmup: false }
    }

    pub fn with_ema_warmup(mut self, on: bool) -> Self {
        self.ema_warmup = on;
        self
    }

    pub fn group(mut self, name: &str, setting: GroupSetting) -> Self {
        self.groups.insert(name.to_owned(), setting);
        self
    }

    pub fn setting(&self, group: &str) -> GroupSetting {
        self.groups.get(group).copied().unwrap_or_default()
    }

    /// Whether the parameter at `id` of `store` is updated.
    pub fn trainable(&self, store: &ParamStore, id: ParamId) -> bool {
        store.group_of(id).is_some_and(|g| self.setting(g).trainable)
    }

    /// Whether any group keeps an EMA.
    pub fn uses_ema(&self) -> bool {
        self.groups.values().any(|g| g.ema_decay > 0.0)
    }
}

/// One run of the flat vector the optimizer updates: where, and its group's setting.
#[derive(Clone, Copy, Debug)]
struct Run {
    off: usize,
    len: usize,
    /// AdamW: the group's rate scale; EMA: its decay.
    factor: f32,
}

/// The trainable runs (AdamW) and the runs with an EMA, after checking that every group the
/// config names exists and that a store with EMA groups has the copy.
fn plan(store: &ParamStore, cfg: &OptimConfig) -> Result<(Vec<Run>, Vec<Run>), NnError> {
    for name in cfg.groups.keys() {
        if !store.specs.iter().any(|s| &s.group == name) {
            return Err(NnError::Shape {
                what: "optimizer group".into(),
                expected: format!("one of {}", store.groups().join(", ")),
                got: name.clone(),
            });
        }
    }
    let all = store.group_runs();
    let adam = all
        .iter()
        .filter(|r| r.len > 0 && cfg.setting(&r.group).trainable)
        .map(|r| Run { off: r.offset, len: r.len, factor: cfg.setting(&r.group).lr_scale })
        .collect();
    let mut emas = Vec::new();
    for r in all.iter().filter(|r| r.len > 0) {
        let decay = cfg.setting(&r.group).ema_decay;
        if decay <= 0.0 {
            continue;
        }
        if store.ema.is_none() {
            return Err(NnError::Shape {
                what: format!("EMA of group {}", r.group),
                expected: "an EMA copy (ParamStore::enable_ema)".into(),
                got: "none".into(),
            });
        }
        emas.push(Run { off: r.offset, len: r.len, factor: decay });
    }
    Ok((adam, emas))
}

/// The recorded optimizer: squared gradient norm into `gnorm2`, then one AdamW dispatch per
/// trainable run, then the EMA of every run whose group has a decay.
pub struct Optimizer {
    pub cfg: OptimConfig,
    pub gnorm2: Tensor,
    runs: Vec<(Run, wgpu::Buffer)>,
    emas: Vec<(Run, wgpu::Buffer)>,
}

impl Optimizer {
    pub fn record(nn: &Nn, prog: &mut Program, store: &ParamStore, cfg: OptimConfig) -> Result<Self, NnError> {
        let (adam, ema_runs) = plan(store, &cfg)?;
        let gnorm2 = Tensor::zeros(&nn.ctx, "grad norm^2", 1, 1);
        let (params, m, v, grads) = (store.params.gpu(), store.m.gpu(), store.v.gpu(), store.grads.gpu());
        record_reduce(nn, prog, &gnorm2, grads, true, 0)?;
        let k = nn.kernels::<Kernels>();
        let mut runs = Vec::new();
        for r in adam {
            let dims = nn.uniform("adamw dims", &cfg.adam.dims(r.off, r.len, 1, 0.0));
            let bind = k.adamw.bind(&nn.ctx, &[&params.buf, &m.buf, &v.buf, &grads.buf, &gnorm2.buf, &dims]);
            prog.push(&k.adamw, bind, groups(r.len));
            runs.push((r, dims));
        }
        let mut emas = Vec::new();
        for r in ema_runs {
            let ema = store.ema.as_ref().expect("plan checks the EMA copy").gpu();
            let u = nn.uniform("ema dims", &EmaDims { n: r.len as u32, decay: r.factor, off: r.off as u32, pad1: 0 });
            let bind = k.ema.bind(&nn.ctx, &[&ema.buf, &params.buf, &u]);
            prog.push(&k.ema, bind, groups(r.len));
            emas.push((r, u));
        }
        Ok(Self { cfg, gnorm2, runs, emas })
    }

    /// Sets the update number (1-based) and base rate used by the next submit.
    pub fn set_step(&self, nn: &Nn, step: u64, lr: f32) {
        for (r, dims) in &self.runs {
            let d = self.cfg.adam.dims(r.off, r.len, step, lr * r.factor);
            nn.ctx.queue.write_buffer(dims, 0, bytemuck::bytes_of(&d));
        }
        // Update `step` is the EMA's update n = step - 1.
        for (r, dims) in &self.emas {
            let decay = ema_decay(r.factor, step.saturating_sub(1), self.cfg.ema_warmup);
            let d = EmaDims { n: r.len as u32, decay, off: r.off as u32, pad1: 0 };
            nn.ctx.queue.write_buffer(dims, 0, bytemuck::bytes_of(&d));
        }
    }
}

/// The same optimizer on the native executor's host store: the global norm (in f64, over fixed
/// blocks), AdamW per trainable run and the EMA, with adamw.wgsl's and ema.wgsl's formulas.
pub struct NativeOptimizer {
    pub cfg: OptimConfig,
    /// The last update's squared gradient norm.
    pub gnorm2: f32,
    runs: Vec<Run>,
    emas: Vec<Run>,
    params: Arc<RwLock<Vec<f32>>>,
    m: Arc<RwLock<Vec<f32>>>,
    v: Arc<RwLock<Vec<f32>>>,
    grads: Arc<RwLock<Vec<f32>>>,
    ema: Option<Arc<RwLock<Vec<f32>>>>,
}

impl NativeOptimizer {
    pub fn new(store: &ParamStore, cfg: OptimConfig) -> Result<Self, NnError> {
        let (runs, emas) = plan(store, &cfg)?;
        Ok(Self {
            cfg,
            gnorm2: 0.0,
            runs,
            emas,
            params: store.params.host().clone(),
            m: store.m.host().clone(),
            v: store.v.host().clone(),
            grads: store.grads.host().clone(),
            ema: store.ema.as_ref().map(|e| e.host().clone()),
        })
    }

    /// Update number `step` (1-based) at base rate `lr`, from the gradients the tape left.
    pub fn step(&mut self, step: u64, lr: f32) {
        let grads = host_read(&self.grads);
        let g2 = sum_squares(&grads);
        self.gnorm2 = g2 as f32;
        let a = self.cfg.adam;
        let scale = if a.clip > 0.0 { (a.clip / ((g2 as f32).sqrt() + 1e-6)).min(1.0) } else { 1.0 };
        let (mut p, mut m, mut v) = (host_write(&self.params), host_write(&self.m), host_write(&self.v));
        const BLOCK: usize = 1 << 14;
        for r in &self.runs {
            let d = a.dims(r.off, r.len, step, lr * r.factor);
            let span = r.off..r.off + r.len;
            p[span.clone()]
                .par_chunks_mut(BLOCK)
                .zip(m[span.clone()].par_chunks_mut(BLOCK))
                .zip(v[span.clone()].par_chunks_mut(BLOCK))
                .zip(grads[span].par_chunks(BLOCK))
                .for_each(|(((p, m), v), g)| {
                    for i in 0..p.len() {
                        let gi = g[i] * scale;
                        let mi = d.beta1 * m[i] + (1.0 - d.beta1) * gi;
                        let vi = d.beta2 * v[i] + (1.0 - d.beta2) * gi * gi;
                        m[i] = mi;
                        v[i] = vi;
                        let pv = p[i] * (1.0 - d.lr * d.wd);
                        p[i] = pv - d.lr * (mi / d.bc1) / ((vi / d.bc2).sqrt() + d.eps);
                    }
                });
        }
        if let Some(ema) = &self.ema {
            let mut e = host_write(ema);
            for r in &self.emas {
                let decay = ema_decay(r.factor, step.saturating_sub(1), self.cfg.ema_warmup);
                let span = r.off..r.off + r.len;
                e[span.clone()].par_chunks_mut(BLOCK).zip(p[span].par_chunks(BLOCK)).for_each(|(e, p)| {
                    e.iter_mut().zip(p).for_each(|(e, &p)| *e = decay * *e + (1.0 - decay) * p);
                });
            }
        }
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
