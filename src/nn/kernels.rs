//! The engine's context: the GPU context, the executor, the kernel options (chosen per adapter,
//! nn::kernel_options) and every kernel set, built once by the constructors in nn::ops (which
//! list the families); an op reads its own with [`Nn::kernels`]. Also the [`Shader`] descriptor
//! every family lists its WGSL sources with.

use std::any::{Any, TypeId};
use std::collections::HashMap;

use super::executor::Executor;
use super::kernel_options::KernelOptions;
use crate::gpu::GpuContext;

/// One WGSL source of a family and the uniform struct it declares, with the byte size of that
/// struct's Rust twin (a test compares the two).
#[derive(Clone, Copy, Debug)]
pub struct Shader {
    /// The file under `shaders/`.
    pub file: &'static str,
    pub source: &'static str,
    pub uniform: &'static str,
    pub uniform_size: usize,
}

impl Shader {
    pub const fn new(file: &'static str, source: &'static str, uniform: &'static str, uniform_size: usize) -> Self {
        Self { file, source, uniform, uniform_size }
    }
}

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
    /// What the kernels were built with (the linear variant `record_linear_*` use).
    pub options: KernelOptions,
    kernels: KernelSets,
    /// Bound where a kernel's optional input is unused.
    pub dummy: wgpu::Buffer,
}

impl Nn {
    /// The engine from its parts (nn::ops holds the constructors that build the kernel sets).
    pub(crate) fn assemble(ctx: GpuContext, executor: Executor, options: KernelOptions, kernels: KernelSets) -> Self {
        let dummy = ctx.storage_buffer::<f32>("nn.dummy", &[0.0; 4], false);
        Self { ctx, executor, options, kernels, dummy }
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
