//! The exact evaluator: NAVSIM v1.1's PDM score and NAVSIM v2's extended score (EPDMS) on this
//! crate's scene model.
//!
//! A plan (8 ego-frame poses, 2 Hz) → `interpolate` to 10 Hz → `tracker` (LQR on a kinematic
//! bicycle, from the logged initial state) → 41 simulated states → `metrics` against the
//! `observation` (NC, DAC, TTC, comfort, progress; v2's DDC, TLC, LK, history comfort) →
//! `score` (PDMS, CIS, TIS) or `epdms`, with EP normalised by the `pdm_closed` reference.
//! `scene` holds what is built once per sample; `batch` scores many plans per scene and many
//! scenes; `csv` reads plans and writes per-scene rows. Behavioural reference: NAVSIM's
//! `pdm_scorer`, `pdm_comfort_metrics`, `batch_lqr`, `batch_kinematic_bicycle`, `pdm_score`
//! and PDM-Closed; re-implemented, not translated.

#[cfg(test)]
mod acceptance;
#[cfg(test)]
mod acceptance_epdms;
#[cfg(test)]
mod acceptance_navsim;
pub mod batch;
pub mod bench;
pub mod centerline;
pub mod csv;
pub mod epdms;
pub mod fixtures;
pub mod interpolate;
pub mod metrics;
#[cfg(test)]
pub(crate) mod navsim_ref;
pub mod observation;
pub mod path;
pub mod pdm_closed;
pub mod profile;
pub mod scene;
pub mod score;
pub mod set;
pub mod slate;
pub mod table;
pub mod tracker;

use crate::scene::sample::FUTURE_FRAMES;

/// Simulation step (the log rate).
pub const DT: f64 = 0.1;
/// Simulated states: t = 0 ..= 4 s at 10 Hz.
pub const NUM_STATES: usize = FUTURE_FRAMES + 1;
/// The scored horizon in seconds (CIS and TIS divide by it).
pub const HORIZON_S: f64 = DT * FUTURE_FRAMES as f64;

pub use batch::SceneScorer;
pub use epdms::{EpdmsScore, score_plan_epdms};
pub use pdm_closed::score_plan;
pub use pdm_closed::{Metric, Reference};
pub use scene::EvalScene;
pub use score::PlanScore;
