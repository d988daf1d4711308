//! The named parameter store: every parameter lives in one flat f32 buffer (so AdamW, clipping
//! and EMA are one dispatch per parameter group), with gradients, AdamW moments and an optional
//! EMA copy alongside. Kernels receive a tensor's offset in their uniforms.
//!
//! Parameters belong to named groups (`ParamLayout::set_group`): the optimizer gives each group
//! its own learning-rate scale, freezing and EMA decay (post-training updates only the action
//! head and an exploration scale). Names follow PyTorch (`enc.0.weight`, `enc.0.bias`); linear
//! weights are stored [in, out] on the device and exported [out, in] as `torch.nn.Linear` holds
//! them (nn::checkpoint).

use std::sync::{Arc, RwLock};

use super::{Executor, Nn, NnError, Tensor};
use crate::gpu::GpuContext;
use crate::util::Rng;

/// Where one named tensor lives in the flat vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamId {
    pub offset: usize,
    pub len: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    /// The device shape ([in, out] for a linear weight).
    pub shape: Vec<usize>,
    pub id: ParamId,
    pub group: String,
    /// A linear weight: exported transposed, as [out, in].
    pub linear_weight: bool,
}

impl ParamSpec {
    /// The shape in an exported (PyTorch-layout) file.
    pub fn export_shape(&self) -> Vec<usize> {
        if self.linear_weight { self.shape.iter().rev().copied().collect() } else { self.shape.clone() }
    }
}

/// The group parameters join until `set_group` names another.
pub const DEFAULT_GROUP: &str = "main";

/// Host-side layout and initial values, before upload.
#[derive(Clone, Debug)]
pub struct ParamLayout {
    pub specs: Vec<ParamSpec>,
    pub values: Vec<f32>,
    group: String,
}

impl Default for ParamLayout {
    fn default() -> Self {
        Self { specs: Vec::new(), values: Vec::new(), group: DEFAULT_GROUP.to_owned() }
    }
}

impl ParamLayout {
    pub fn new() -> Self {
        Self::default()
    }

    /// Parameters added from now on join `group`; returns the previous group's name.
    pub fn set_group(&mut self, group: &str) -> String {
        std::mem::replace(&mut self.group, group.to_owned())
    }

    /// Adds a tensor with the given initial values (`values.len()` = product of `shape`).
    pub fn add(&mut self, name: &str, shape: &[usize], values: Vec<f32>) -> ParamId {
        self.push(name, shape, values, false)
    }

    /// Adds a linear weight [in, out] (exported as [out, in]).
    pub fn add_linear_weight(&mut self, name: &str, shape: [usize; 2], values: Vec<f32>) -> ParamId {
        self.push(name, &shape, values, true)
    }

    fn push(&mut self, name: &str, shape: &[usize], values: Vec<f32>, linear_weight: bool) -> ParamId {
        assert_eq!(values.len(), shape.iter().product::<usize>(), "initial values of {name} match its shape");
        assert!(self.specs.iter().all(|s| s.name != name), "parameter name {name} is unique");
        // Offsets are multiples of 4 so the vec4 kernels can read any tensor; the gaps stay zero.
        self.values.resize(self.values.len().next_multiple_of(4), 0.0);
        let id = ParamId { offset: self.values.len(), len: values.len() };
        self.values.extend(values);
        self.specs.push(ParamSpec {
            name: name.to_owned(),
            shape: shape.to_vec(),
            id,
            group: self.group.clone(),
            linear_weight,
        });
        id
    }

    /// N(0, std^2) initial values.
    pub fn add_normal(&mut self, name: &str, shape: &[usize], std: f64, rng: &mut Rng) -> ParamId {
        let n = shape.iter().product();
        let v = (0..n).map(|_| (rng.normal() * std) as f32).collect();
        self.add(name, shape, v)
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// A run of consecutive parameters of one group: the unit the optimizer dispatches over.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupRun {
    pub group: String,
    pub offset: usize,
    pub len: usize,
}

/// One flat f32 vector of the store: a device tensor (the wgpu executor) or a host vector (the
/// native executor). Both are shared handles, as a wgpu buffer is: a compiled tape keeps one and
/// sees every later write.
pub enum Flat {
    Device(Tensor),
    Host(Arc<RwLock<Vec<f32>>>),
}

impl Flat {
    fn zeros(ctx: Option<&GpuContext>, label: &str, n: usize) -> Self {
        match ctx {
            Some(ctx) => Flat::Device(Tensor::zeros(ctx, label, 1, n)),
            None => Flat::Host(Arc::new(RwLock::new(vec![0.0; n]))),
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Flat::Device(t) => t.len(),
            Flat::Host(h) => host_read(h).len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The device tensor (the wgpu executor compiles only against a device store).
    pub fn gpu(&self) -> &Tensor {
        match self {
            Flat::Device(t) => t,
            Flat::Host(_) => panic!("a wgpu kernel bound to host parameters (compile checks the store's executor)"),
        }
    }

    /// The host vector (the native executor compiles only against a host store).
    pub fn host(&self) -> &Arc<RwLock<Vec<f32>>> {
        match self {
            Flat::Host(h) => h,
            Flat::Device(_) => panic!("the native executor bound to device parameters (compile checks the store)"),
        }
    }

    /// A copy of the values (a device tensor waits for the work submitted before).
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<f32>, NnError> {
        match self {
            Flat::Device(t) => t.read(ctx),
            Flat::Host(h) => Ok(host_read(h).clone()),
        }
    }

    /// Replaces the values (`data.len()` must be the length).
    pub fn write(&self, ctx: &GpuContext, data: &[f32]) -> Result<(), NnError> {
        match self {
            Flat::Device(t) => t.write(ctx, data),
            Flat::Host(h) => {
                let mut v = host_write(h);
                if v.len() != data.len() {
                    return Err(NnError::Shape {
                        what: "parameter vector write".into(),
                        expected: format!("{} values", v.len()),
                        got: data.len().to_string(),
                    });
                }
                v.copy_from_slice(data);
                Ok(())
            }
        }
    }
}

/// A host vector for reading (a poisoned lock only means a panic elsewhere; the data is whole).
pub fn host_read(h: &RwLock<Vec<f32>>) -> std::sync::RwLockReadGuard<'_, Vec<f32>> {
    h.read().unwrap_or_else(|e| e.into_inner())
}

/// A host vector for writing.
pub fn host_write(h: &RwLock<Vec<f32>>) -> std::sync::RwLockWriteGuard<'_, Vec<f32>> {
    h.write().unwrap_or_else(|e| e.into_inner())
}

/// Parameters, gradients and AdamW moments, each a flat vector on the device or on the host (the
/// executor's choice: [`ParamStore::upload`] or [`ParamStore::host`]), and the EMA copy once
/// `enable_ema` made it.
pub struct ParamStore {
    pub specs: Vec<ParamSpec>,
    pub params: Flat,
    pub grads: Flat,
    pub m: Flat,
    pub v: Flat,
    pub ema: Option<Flat>,
    len: usize,
}

impl ParamStore {
    /// The store on the device (the wgpu executor).
    pub fn upload(ctx: &GpuContext, layout: &ParamLayout) -> Result<Self, NnError> {
        let n = layout.len();
        Ok(Self {
            specs: layout.specs.clone(),
            params: Flat::Device(Tensor::from_host(ctx, "params", 1, n, &layout.values)?),
            grads: Flat::zeros(Some(ctx), "grads", n),
            m: Flat::zeros(Some(ctx), "adam.m", n),
            v: Flat::zeros(Some(ctx), "adam.v", n),
            ema: None,
            len: n,
        })
    }

    /// The store in host memory (the native executor).
    pub fn host(layout: &ParamLayout) -> Self {
        let n = layout.len();
        Self {
            specs: layout.specs.clone(),
            params: Flat::Host(Arc::new(RwLock::new(layout.values.clone()))),
            grads: Flat::zeros(None, "grads", n),
            m: Flat::zeros(None, "adam.m", n),
            v: Flat::zeros(None, "adam.v", n),
            ema: None,
            len: n,
        }
    }

    /// The store where `nn`'s executor runs networks.
    pub fn new(nn: &Nn, layout: &ParamLayout) -> Result<Self, NnError> {
        match nn.executor {
            Executor::Wgpu => Self::upload(&nn.ctx, layout),
            Executor::Native => Ok(Self::host(layout)),
        }
    }

    /// The executor whose tapes can run on this store.
    pub fn executor(&self) -> Executor {
        match self.params {
            Flat::Device(_) => Executor::Wgpu,
            Flat::Host(_) => Executor::Native,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn find(&self, name: &str) -> Option<&ParamSpec> {
        self.specs.iter().find(|s| s.name == name)
    }

    /// The group of the parameter at `id`.
    pub fn group_of(&self, id: ParamId) -> Option<&str> {
        self.specs.iter().find(|s| s.id.offset == id.offset).map(|s| s.group.as_str())
    }

    /// Group names in order of first appearance.
    pub fn groups(&self) -> Vec<String> {
        let mut g: Vec<String> = Vec::new();
        for s in &self.specs {
            if !g.contains(&s.group) {
                g.push(s.group.clone());
            }
        }
        g
    }

    /// Maximal runs of consecutive parameters sharing a group (gaps of alignment padding
    /// included, so runs tile the whole vector).
    pub fn group_runs(&self) -> Vec<GroupRun> {
        let mut runs: Vec<GroupRun> = Vec::new();
        for (i, s) in self.specs.iter().enumerate() {
            let end = self.specs.get(i + 1).map_or(self.len(), |n| n.id.offset);
            match runs.last_mut() {
                Some(r) if r.group == s.group => r.len = end - r.offset,
                _ => runs.push(GroupRun { group: s.group.clone(), offset: s.id.offset, len: end - s.id.offset }),
            }
        }
        runs
    }

    /// Makes the EMA copy equal to the current parameters (allocating it the first time); call
    /// after loading weights so the average starts from them.
    pub fn enable_ema(&mut self, ctx: &GpuContext) {
        match &self.params {
            Flat::Device(params) => {
                let n = self.len;
                let e = self.ema.get_or_insert_with(|| Flat::zeros(Some(ctx), "ema", n));
                let mut enc =
                    ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("ema init") });
                if n > 0 {
                    enc.copy_buffer_to_buffer(&params.buf, 0, &e.gpu().buf, 0, (n * 4) as u64);
                }
                ctx.queue.submit([enc.finish()]);
            }
            Flat::Host(params) => {
                let copy = host_read(params).clone();
                match &self.ema {
                    Some(e) => host_write(e.host()).copy_from_slice(&copy),
                    None => self.ema = Some(Flat::Host(Arc::new(RwLock::new(copy)))),
                }
            }
        }
    }
}
