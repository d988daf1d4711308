//! The FeasibleFlow planner on the nn engine: configuration, the action representation and its
//! mixture source, the vectorized observation, the networks and their tapes, and the planning
//! loop (one-step generation of K candidates, selection), the predicted field over an image's
//! poses; `arr` is the anchor-relative ranker, `proxy` the Gaussian proxy policy of post-training.

pub mod action;
pub mod arr;
pub mod config;
pub mod error;
pub mod field_eval;
pub mod field_grid;
pub mod gmm;
pub mod memory;
pub mod net;
pub mod obs;
pub mod plan;
pub mod proxy;
pub mod runtime;
pub mod select;
pub mod shipped;
pub mod tails;

pub use config::{Config, Variant};
pub use error::ModelError;
pub use net::Planner;
pub use runtime::Model;
