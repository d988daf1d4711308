//! FeasibleFlow on wgpu.
//!
//! The crate map, in data-flow order: a module may import the ones above it, never one below
//! (tests/architecture.rs reads this list and every `crate::` path of src/ to hold it so).
//!
//! 1. `util` — seeded randomness, pose tables, output guards, shards, atomic files.
//! 2. `geometry` — points, poses, polygons and the ego's size; boxes, the ego footprint, the
//!    drivable region as boundary rings.
//! 3. `gpu` — the device context, buffers, pipelines, the shader list.
//! 4. `nn` — the network engine: tensors, recorded tapes of WGSL kernels with forward,
//!    tangent and backward passes, AdamW, EMA, checkpoints.
//! 5. `scene` — samples, MCAP scene sets, the synthetic generator, CommonRoad import.
//! 6. `feasibility` — query poses and their exact clearance labels (GPU kernel, CPU reference).
//! 7. `eval` — the PDM score and PDM-Closed on the same scenes.
//! 8. `model` — the planner: configuration, networks and their tapes, planning and selection.
//! 9. `render` — field images: the exact field, and a planner's predicted one beside it; charts.
//! 10. `train` — the training loop and its two steps (supervised, Pareto-ReinFlow), run
//!     directories.
//! 11. `study` — what is measured with trained planners: the ablation (its jobs, shards, run
//!     identities and tables from small outputs), the demo's planner part, the planner bench.
//! 12. `cli` — one module per subcommand: arguments in, library calls, one-line errors.
//!
//! docs/ARCHITECTURE.md walks the whole.

pub mod cli;
pub mod eval;
pub mod feasibility;
pub mod geometry;
pub mod gpu;
pub mod model;
pub mod nn;
pub mod render;
pub mod scene;
pub mod study;
pub mod train;
pub mod util;
