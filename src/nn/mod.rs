//! The neural-network engine on wgpu: device tensors, a flat named parameter store with groups
//! and an EMA copy, WGSL kernels (each with a plain-Rust f64 reference in `ref_cpu`), the tape
//! (a network written once as its forward; JVP tangents, backward and the f64 twin follow),
//! modules on it, AdamW, and safetensors checkpoints.
//!
//! Shape letters: B rows (batch), I layer input width, O layer output width. Matrices are
//! row-major; a weight is [I, O] so that `y = x W + b`. Gradients carry a `d` prefix, tangents a
//! `t` prefix. Work is recorded into a [`Program`] (one compute pass) and submitted once; nothing
//! is read back unless asked.

pub mod act;
pub mod bench;
pub mod checkpoint;
pub mod kernels;
pub mod module;
pub mod ops;
pub mod optim;
pub mod params;
pub mod program;
pub mod ref_cpu;
pub mod set_encoder;
pub mod tape;
pub mod tensor;
pub mod train;

pub use act::Activation;
pub use kernels::Nn;
pub use module::{LinearLayer, Mlp, MlpOptions};
pub use optim::{AdamWConfig, GroupSetting, OptimConfig, Optimizer, lr_schedule};
pub use params::{ParamId, ParamLayout, ParamSpec, ParamStore};
pub use program::Program;
pub use set_encoder::SetEncoder;
pub use tape::{Tape, Var, Weights};
pub use tensor::Tensor;
pub use train::Trainer;

/// Every WGSL source of the engine: its op families' and the FMA benchmark's.
pub fn shaders() -> impl Iterator<Item = &'static ops::Shader> {
    ops::SHADERS.iter().flat_map(|s| s.iter()).chain(bench::SHADERS)
}

/// Why an engine call failed; every variant prints as one line.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape { what: String, expected: String, got: String },
    #[error("non-finite {what} at step {step}")]
    NonFinite { what: String, step: u64 },
    #[error("checkpoint {path}: {msg}")]
    Checkpoint { path: String, msg: String },
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
}

/// Shape check helper: `Err(Shape)` unless `got == expected`.
pub fn expect_shape(what: &str, expected: (usize, usize), got: (usize, usize)) -> Result<(), NnError> {
    if expected == got {
        Ok(())
    } else {
        Err(NnError::Shape {
            what: what.to_owned(),
            expected: format!("{}x{}", expected.0, expected.1),
            got: format!("{}x{}", got.0, got.1),
        })
    }
}
