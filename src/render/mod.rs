//! Bulk rendering of exact feasibility fields: GPU batches of (scene, step) images, PNG encoding
//! on a second thread so the two overlap.

pub mod bulk;
pub mod canvas;
pub mod field;
pub mod planned;
pub mod plot;

pub use canvas::Canvas;
pub use field::View;
