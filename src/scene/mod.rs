//! Scenes: the sample model, scene-set files (MCAP), the synthetic generator and importers.

pub mod foxglove;
pub mod io;
pub mod model;
pub mod synth;

pub use io::{SceneIoError, SceneReader, SceneWriter};
pub use model::*;
