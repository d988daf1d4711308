//! Scenes: the sample model, scene-set files (MCAP), the synthetic generator and importers.

pub mod commonroad;
pub mod foxglove;
pub mod io;
pub mod overlay;
pub mod sample;
pub mod synth;

pub use io::{SceneIoError, SceneReader, SceneWriter};
pub use sample::*;
