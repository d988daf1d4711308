//! Small shared pieces: seeded randomness, atomic file output, CSV helpers.

pub mod atomic;
pub mod csv;
pub mod rng;

pub use atomic::AtomicFile;
pub use rng::Rng;
