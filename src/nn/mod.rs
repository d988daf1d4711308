//! The neural-network engine on wgpu: device tensors, a flat named parameter store with groups
//! and an EMA copy, the ops (`ops`: one file per family with its WGSL kernels, their plain-Rust
//! f64 reference, gathered in `ref_cpu`, and its rule on the tape), the tape (a network written
//! once as its forward; JVP tangents, backward and the f64 twin follow), modules on it, AdamW
//! and the training step (`trainer`), and safetensors checkpoints.
//!
//! Shape letters: B rows (batch), I layer input width, O layer output width. Matrices are
//! row-major; a weight is [I, O] so that `y = x W + b`. Gradients carry a `d` prefix, tangents a
//! `t` prefix. Work is recorded into a [`Program`] (one compute pass) and submitted once; nothing
//! is read back unless asked.

pub mod act;
pub mod bench;
pub mod check;
pub mod checkpoint;
pub mod error;
pub mod executor;
pub mod kernel_options;
pub mod kernels;
pub mod module;
pub mod native;
pub mod ops;
pub mod optim;
pub mod params;
pub mod program;
pub mod ref_cpu;
pub mod set_encoder;
pub mod shared;
pub mod tape;
pub mod tensor;
pub mod trainer;

pub use act::Activation;
pub use error::{NnError, expect_shape};
pub use executor::{Executor, ExecutorChoice};
pub use kernels::Nn;
pub use module::{LinearLayer, Mlp, MlpOptions};
pub use optim::{AdamWConfig, GroupSetting, OptimConfig, Optimizer, ema_decay, lr_schedule};
pub use params::{Flat, ParamId, ParamLayout, ParamSpec, ParamStore};
pub use program::Program;
pub use set_encoder::SetEncoder;
pub use tape::{Tape, Var, Weights};
pub use tensor::Tensor;
pub use trainer::Trainer;

/// Every WGSL source of the engine: its op families' and the FMA benchmark's.
pub fn shaders() -> impl Iterator<Item = &'static kernels::Shader> {
    ops::SHADERS.iter().flat_map(|s| s.iter()).chain(bench::SHADERS)
}
