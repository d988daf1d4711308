//! One file per kernel family, each twin of a shader under shaders/nn/: the uniform struct's Pod
//! twin, a `record_*` that checks shapes and appends the dispatch to a Program.

pub mod elementwise;
pub mod linear;
pub mod loss;
