//! The ops, one file per family, each the twin of its shaders under shaders/nn/: the shaders'
//! sources, their kernels (built once with the engine, [`Nn::kernels`](crate::nn::Nn::kernels)),
//! the uniform structs' Pod twins, a `record_*` per kernel that checks shapes and appends the
//! dispatch to a Program, and the f64 CPU reference (`reference`).
//!
//! A family with kernels is listed once, in [`with_kernels!`] below: that line declares its
//! module, builds its `Kernels` (`Kernels::new(&GpuContext, &KernelOptions)`) into the engine and
//! adds its `SHADERS` to the list naga validates.

use crate::gpu::GpuContext;
use crate::nn::kernel_options::{KernelOptions, LinearConfig};
use crate::nn::kernels::{KernelSets, Shader};
use crate::nn::{Executor, Nn, shared};

/// Declares each family's module, and builds and lists its kernels and shaders.
macro_rules! with_kernels {
    ($($family:ident),* $(,)?) => {
        $(pub mod $family;)*

        /// Every family's kernel set and the shared kernels, built on `ctx` (the engine does
        /// this once).
        fn build_kernels(ctx: &GpuContext, options: &KernelOptions) -> KernelSets {
            let mut sets = KernelSets::default();
            sets.insert(shared::Kernels::new(ctx, options));
            $(sets.insert($family::Kernels::new(ctx, options));)*
            sets
        }

        /// Every family's shaders and the shared ones.
        pub const SHADERS: &[&[Shader]] = &[shared::SHADERS, $($family::SHADERS),*];
    };
}

// The engine's constructors live here, beside the list of the families whose kernels they build
// (nn::kernels, below the ops, cannot name them).
impl Nn {
    /// The engine on `ctx` with the kernel options its adapter should get
    /// ([`KernelOptions::for_context`]; `FEASIBLEFLOW_NN_KERNELS` overrides the linear variant).
    pub fn new(ctx: GpuContext) -> Self {
        let options = KernelOptions::for_context(&ctx);
        Self::with_options(ctx, options)
    }

    /// The engine with the given kernel options (tests and benches compare variants).
    pub fn with_options(ctx: GpuContext, options: KernelOptions) -> Self {
        let kernels = build_kernels(&ctx, &options);
        Nn::assemble(ctx, Executor::Wgpu, options, kernels)
    }

    /// The engine with the given linear kernels.
    pub fn with_linear(ctx: GpuContext, linear: LinearConfig) -> Self {
        Self::with_options(ctx, KernelOptions { linear })
    }

    /// The engine whose networks run on `executor`: the wgpu kernels are built only for wgpu
    /// (the context stays for labels, rendering and scoring).
    pub fn with_executor(ctx: GpuContext, executor: Executor) -> Self {
        match executor {
            Executor::Wgpu => Self::new(ctx),
            Executor::Native => {
                let options = KernelOptions::for_context(&ctx);
                Nn::assemble(ctx, executor, options, KernelSets::default())
            }
        }
    }
}

impl crate::nn::executor::ExecutorArgs {
    /// The network engine on `ctx` with the chosen executor, saying on stderr what runs it.
    pub fn engine(&self, ctx: GpuContext) -> Result<Nn, crate::nn::executor::ExecutorError> {
        let executor = self.resolve(&ctx)?;
        let nn = Nn::with_executor(ctx, executor);
        eprintln!("networks: {}", nn.describe());
        Ok(nn)
    }
}

with_kernels!(classify, elementwise, embed, join, linear, loss, meanflow_loss, norm, policy, pool, rows);

pub mod linear_blocked;
pub mod view;
