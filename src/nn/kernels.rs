//! The engine's context: the GPU context, the linear layer's kernel variant (chosen per adapter,
//! nn::ops::linear::LinearConfig) and every op family's kernel set, built once
//! (nn::ops::build_kernels); an op reads its own with [`Nn::kernels`].

use std::any::{Any, TypeId};
use std::collections::HashMap;

use super::executor::Executor;
use super::ops::{self, linear::LinearConfig};
use crate::gpu::GpuContext;

/// Kernel sets by type: each family's `Kernels`.
#[derive(Default)]
pub struct KernelSets(HashMap<TypeId, Box<dyn Any + Send + Sync>>);

impl KernelSets {
    pub fn insert<K: Any + Send + Sync>(&mut self, kernels: K) {
        self.0.insert(TypeId::of::<K>(), Box::new(kernels));
    }

    pub fn get<K: Any>(&self) -> Option<&K> {
        self.0.get(&TypeId::of::<K>()).and_then(|k| k.downcast_ref())
    }
}

pub struct Nn {
    pub ctx: GpuContext,
    /// Where the networks' tapes run (stores made with `ParamStore::new` follow it).
    pub executor: Executor,
    /// Which linear kernels `record_linear_*` use.
    pub linear: LinearConfig,
    kernels: KernelSets,
    /// Bound where a kernel's optional input is unused.
    pub dummy: wgpu::Buffer,
}

impl Nn {
    /// The engine on `ctx` with the linear kernels its adapter should use
    /// ([`LinearConfig::for_context`]; `FEASIBLEFLOW_NN_KERNELS` overrides the variant).
    pub fn new(ctx: GpuContext) -> Self {
        let linear = LinearConfig::for_context(&ctx);
        Self::with_linear(ctx, linear)
    }

    /// The engine with the given linear kernels (tests and benches compare variants).
    pub fn with_linear(ctx: GpuContext, linear: LinearConfig) -> Self {
        let kernels = ops::build_kernels(&ctx, &linear);
        let dummy = ctx.storage_buffer::<f32>("nn.dummy", &[0.0; 4], false);
        Self { ctx, executor: Executor::Wgpu, linear, kernels, dummy }
    }

    /// The engine whose networks run on `executor`: the wgpu kernels are built only for wgpu
    /// (the context stays for labels, rendering and scoring).
    pub fn with_executor(ctx: GpuContext, executor: Executor) -> Self {
        match executor {
            Executor::Wgpu => Self::new(ctx),
            Executor::Native => {
                let linear = LinearConfig::for_context(&ctx);
                let dummy = ctx.storage_buffer::<f32>("nn.dummy", &[0.0; 4], false);
                Self { ctx, executor, linear, kernels: KernelSets::default(), dummy }
            }
        }
    }

    /// One line naming the executor and what it runs on (the adapter, or the CPU).
    pub fn describe(&self) -> String {
        super::executor::describe(self.executor, &self.ctx)
    }

    /// The kernel set `K` of an op family (every family listed in nn::ops has one).
    pub fn kernels<K: Any>(&self) -> &K {
        self.kernels.get().unwrap_or_else(|| {
            panic!(
                "{} is not built: not listed in nn::ops, or a wgpu kernel on a native engine",
                std::any::type_name::<K>()
            )
        })
    }

    /// A uniform buffer for one recorded dispatch.
    pub fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        self.ctx.uniform_buffer(label, value)
    }
}
