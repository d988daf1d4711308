//! The engine's error and its shape check.

/// Why an engine call failed; every variant prints as one line.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape { what: String, expected: String, got: String },
    #[error("non-finite {what} at step {step}")]
    NonFinite { what: String, step: u64 },
    #[error("checkpoint {path}: {msg}")]
    Checkpoint { path: String, msg: String },
    /// A configuration whose model or batch this machine cannot hold (the sizes and the bytes).
    #[error("config: {0}")]
    TooLarge(String),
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
