//! What the planner library reports: its configuration, its data, the engine and the device.

use super::config::ConfigError;
use crate::eval::scene::SceneError;
use crate::gpu::GpuError;
use crate::nn::NnError;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// A scene the exact evaluator refuses (the oracle selector scores every candidate).
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("the action mixture needs at least {need} training trajectories, got {got}")]
    TooFewTrajectories { need: usize, got: usize },
    #[error("the action mixture needs finite actions of one width")]
    BadActions,
    #[error("variant {0} has no field")]
    NoField(&'static str),
    /// ARR asked of a model without the outcome ranker; `what` says who asked.
    #[error("{what}: variant {variant} has no outcome ranker (train with --variant m2)")]
    NoOutcomeRanker { what: String, variant: &'static str },
}
