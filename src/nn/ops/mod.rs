//! The ops, one file per family, each the twin of its shaders under shaders/nn/: the shaders'
//! sources, their kernels (built once with the engine, [`Nn::kernels`](crate::nn::Nn::kernels)),
//! the uniform structs' Pod twins, a `record_*` per kernel that checks shapes and appends the
//! dispatch to a Program, and the f64 CPU reference (`reference`).
//!
//! A family with kernels is listed once, in [`with_kernels!`] below: that line declares its
//! module, builds its `Kernels` (`Kernels::new(&GpuContext, &LinearConfig)`) into the engine and
//! adds its `SHADERS` to the list naga validates.

use crate::gpu::GpuContext;
use crate::nn::kernels::KernelSets;
use linear::LinearConfig;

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

/// Declares each family's module, and builds and lists its kernels and shaders.
macro_rules! with_kernels {
    ($($family:ident),* $(,)?) => {
        $(pub mod $family;)*

        /// Every family's kernel set, built on `ctx` (the engine does this once).
        pub(crate) fn build_kernels(ctx: &GpuContext, linear: &LinearConfig) -> KernelSets {
            let mut sets = KernelSets::default();
            $(sets.insert($family::Kernels::new(ctx, linear));)*
            sets
        }

        /// Every family's shaders.
        pub const SHADERS: &[&[Shader]] = &[$($family::SHADERS),*];
    };
}

with_kernels!(classify, elementwise, embed, join, linear, loss, meanflow_loss, norm, policy, pool, rows);

pub mod leaf;
pub mod linear_blocked;
pub mod view;
